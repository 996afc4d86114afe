"""`--env.type=crobo_kitchen` and `--env.type=crobo_dmc`: LeRobot env configs for crobo's suites.

    lerobot-eval --policy.path=OUT/checkpoints/last/pretrained_model \
        --env.type=crobo_kitchen --env.task=sdoor_open --env.camera=left_cap2
    lerobot-eval --policy.path=... --env.type=crobo_dmc --env.task=reacher/easy

Each config names one gymnasium id of this package (registered by its `__init__`) and the
keyword arguments that make one episode of crobo's protocol; the simulation, the reset
randomisation, the horizon and the success rule are crobo's own (`crobo.envs.kitchen`,
`crobo.envs.dmc`), so nothing about the protocol is restated here. Observation keys follow
LeRobot's `preprocess_observation`: `pixels` (a dict per camera -> observation.images.<camera>,
or one array -> observation.image) and `agent_pos` (-> observation.state).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_IMAGES, OBS_STATE

from crobo.envs import dmc as crobo_dmc
from crobo.envs import kitchen as crobo_kitchen
from crobo.envs.kitchen.model import check_camera
from crobo.errors import ConfigError

PACKAGE = "lerobot_env_crobo"
KITCHEN_ID = f"{PACKAGE}/CroboKitchen-v0"
DMC_ID = f"{PACKAGE}/CroboDMC-v0"
# R3M's control step is 40 x 2 ms = 0.08 s (12.5 Hz); LeRobot's fps is an integer.
KITCHEN_FPS = 12
N_JOINTS = 9  # the Franka's 7 arm joints and 2 fingers: agent_pos and the action


def require(modules: tuple[str, ...], what: str) -> None:
    """One line naming the extra to install when a simulator package is missing."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise ModuleNotFoundError(
            f"{what} needs {', '.join(missing)}: pip install 'crobo[sim]' "
            "(or bash scripts/setup_lerobot_env.sh)"
        )


def check_size(image_size: int) -> int:
    if int(image_size) < 8:
        raise ValueError(f"--env.image_size={image_size}: frames must be at least 8 pixels")
    return int(image_size)


@EnvConfig.register_subclass("crobo_kitchen")
@dataclass
class CroboKitchenEnvConfig(EnvConfig):
    """Franka Kitchen, one of R3M's five tasks, as `crobo eval bc --suite kitchen` rolls it out:
    50 steps of 9 joint-velocity actions in [-1, 1], a start from model key 1 with joint noise
    and a redrawn desk, a success when the task is solved on more than 5 steps.

    Args:
        task: knob1_on, light_on, sdoor_open, ldoor_open or micro_open.
        camera: left_cap2 (the default view) or right_cap2; several, comma-separated
            (left_cap2,right_cap2), give one observation.images.<camera> each.
        image_size: side of the rendered square frames in pixels (crobo's default 256).
    """

    task: str | None = "sdoor_open"
    fps: int = KITCHEN_FPS
    camera: str = "left_cap2"
    image_size: int = 256

    def __post_init__(self) -> None:
        try:
            crobo_kitchen.get_task(self.task)
        except ConfigError as err:
            raise ValueError(f"--env.task: {err}") from None
        try:
            for cam in self.cameras:
                check_camera(cam)
        except ConfigError as err:
            raise ValueError(f"--env.camera: {err}") from None
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"--env.camera={self.camera} names a camera twice")
        check_size(self.image_size)
        require(("mujoco", "gymnasium_robotics"), "crobo_kitchen (Franka Kitchen on MuJoCo)")
        side = self.image_size
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(N_JOINTS,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(N_JOINTS,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        for cam in self.cameras:
            self.features[f"pixels/{cam}"] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(side, side, 3)
            )
            self.features_map[f"pixels/{cam}"] = f"{OBS_IMAGES}.{cam}"

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(c.strip() for c in self.camera.split(","))

    @property
    def package_name(self) -> str:
        return PACKAGE

    @property
    def gym_id(self) -> str:
        return KITCHEN_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "cameras": list(self.cameras),
            "image_size": self.image_size,
            "max_episode_steps": crobo_kitchen.HORIZON,
        }


@EnvConfig.register_subclass("crobo_dmc")
@dataclass
class CroboDMCEnvConfig(EnvConfig):
    """A DeepMind Control Suite task as crobo's DMC suite (CortexBench's protocol) rolls it out:
    1,000 control steps at action repeat 2 (500 decisions), frames from camera 0 and no state,
    the reward summed over each repeat. DMC has no success: `is_success` is always False and the
    score is the return (`avg_sum_reward` in eval_info.json).

    Args:
        task: walker/stand, walker/walk, reacher/easy, finger/spin (the paper's four) or
            cheetah/run.
        image_size: side of the rendered square frames in pixels (crobo's default 256).
        action_repeat: control steps per decision (CortexBench's 2).

    `fps` keeps LeRobot's default: lerobot-eval does not read it, and its videos take each
    env's `metadata["render_fps"]`, 1 / (control timestep x action repeat), e.g. 25 for reacher.
    """

    task: str | None = "reacher/easy"
    image_size: int = 256
    action_repeat: int = crobo_dmc.DEFAULT_ACTION_REPEAT

    def __post_init__(self) -> None:
        try:
            crobo_dmc.get_task(self.task)
        except ConfigError as err:
            raise ValueError(f"--env.task: {err}") from None
        if self.action_repeat < 1:
            raise ValueError(f"--env.action_repeat={self.action_repeat}: must be >= 1")
        check_size(self.image_size)
        require(("mujoco", "dm_control"), "crobo_dmc (the DeepMind Control Suite)")
        from crobo.evaluation.bc.dmc import DMCSuite  # loads the task once for its action size

        side = self.image_size
        self.features = {
            ACTION: PolicyFeature(
                type=FeatureType.ACTION, shape=(DMCSuite().action_dim(self.task),)
            ),
            "pixels": PolicyFeature(type=FeatureType.VISUAL, shape=(side, side, 3)),
        }
        self.features_map = {ACTION: ACTION, "pixels": OBS_IMAGE}

    @property
    def episode_length(self) -> int:
        """Decisions per episode, as crobo.envs.dmc.DMCEnv.max_steps counts them."""
        return -(-crobo_dmc.get_task(self.task).episode_steps // self.action_repeat)

    @property
    def package_name(self) -> str:
        return PACKAGE

    @property
    def gym_id(self) -> str:
        return DMC_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "image_size": self.image_size,
            "action_repeat": self.action_repeat,
            "max_episode_steps": self.episode_length,
        }
