"""The five single-task Franka Kitchen problems of the R3M protocol, as data.

Each task names the object joint that must reach a goal, the site on the object the robot
interacts with, and its goal value (R3M / RoboHive `kitchen_<task>-v3` goals). All other
object joints must stay near their initial value for the task to count as solved.
"""

from __future__ import annotations

from dataclasses import dataclass

from crobo.errors import ConfigError


@dataclass(frozen=True)
class KitchenTask:
    """One task: drive `joint` (an object joint of the kitchen model) to `goal`.

    Args:
        name: registry name (R3M's `kitchen_<name>-v3`).
        joint: object joint in gymnasium-robotics' kitchen model.
        goal: target joint value (rad for hinges, m for slides).
        site: the object's interaction site (handle, knob, switch).
        description: one line for humans.
    """

    name: str
    joint: str
    goal: float
    site: str
    description: str


# The nine manipulable object joints of the model, in R3M's order (RoboHive names in comments).
# The burners and the light block are slaved to the knobs and the switch by equality
# constraints, so they are not separate degrees of freedom a task could ask for; the kettle
# (a free joint without range) is left out of the solved test, see docs/kitchen.md.
OBJECT_JOINTS: tuple[str, ...] = (
    "knob_Joint_1",  # knob1_joint
    "knob_Joint_2",  # knob2_joint
    "knob_Joint_3",  # knob3_joint
    "knob_Joint_4",  # knob4_joint
    "light_switch",  # lightswitch_joint
    "slide_cabinet",  # slidedoor_joint
    "left_hinge_cabinet",  # leftdoorhinge
    "right_hinge_cabinet",  # rightdoorhinge
    "microwave",  # micro0joint
)

TASKS: dict[str, KitchenTask] = {
    t.name: t
    for t in (
        KitchenTask(
            "knob1_on", "knob_Joint_1", -1.57, "knob1_site", "turn the bottom-right stove knob"
        ),
        KitchenTask("light_on", "light_switch", -0.7, "light_site", "flick the light switch"),
        KitchenTask(
            "sdoor_open", "slide_cabinet", 0.44, "slide_site", "slide the cabinet door open"
        ),
        KitchenTask(
            "ldoor_open",
            "left_hinge_cabinet",
            -1.25,
            "hinge_site1",
            "swing the left hinge door open",
        ),
        KitchenTask(
            "micro_open", "microwave", -1.25, "microhandle_site", "open the microwave door"
        ),
    )
}


def get_task(name: str) -> KitchenTask:
    """The task called `name`; an unknown name raises ConfigError listing the valid ones."""
    try:
        return TASKS[name]
    except KeyError:
        raise ConfigError(
            f"unknown Franka Kitchen task '{name}'. Valid tasks: {', '.join(TASKS)}"
        ) from None
