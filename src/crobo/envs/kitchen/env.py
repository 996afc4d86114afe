"""A single-task Franka Kitchen environment on MuJoCo directly (R3M protocol).

    env = make("micro_open", seed=0, camera="left_cap2")
    proprio = env.reset(seed=3)              # (9,) robot joint positions
    frame = env.render()                     # (256, 256, 3) uint8
    result = env.step(np.zeros(9))           # StepResult(proprio, solved, done)
    env.success                              # solved on more than 5 of the 50 steps

Everything follows R3M's kitchen (mj_envs v0.0.5 `KitchenFrankaRandomDesk`; the numbers are in
`crobo.envs.kitchen.r3m`): actions are the 9 robot joint velocities (7 arm joints, 2 fingers)
normalised to [-1, 1]; an action is clipped to [-1, 1], scaled by 2 pi to rad/s (m/s for the
fingers), integrated over one control step (frame_skip 40 x 2 ms = 0.08 s) from the current
joint positions, clipped to the position limits, and handed to the model's position servos as
their target. So an action of 1 asks a joint to move 0.5 rad in the step (the servos' force
limits allow ~0.06-0.09). Episodes start from R3M's model key 1 (fingers open) with joint
noise; the desk moves, the kettle stays where it is in the world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crobo.envs.gl import load_mujoco
from crobo.envs.kitchen.model import build_model, check_camera, joint_ranges
from crobo.envs.kitchen.r3m import (
    ACTION_SCALE,
    KETTLE_SPAN,
    MAX_START_CONTACTS,
    POS_RANGE,
    START_QPOS,
    START_QVEL,
    quat_to_xyz_angles,
)
from crobo.envs.kitchen.tasks import OBJECT_JOINTS, KitchenTask, get_task
from crobo.errors import CroboError

# Bumped whenever the dynamics, start or success rule change, so stored plans and demos made
# for an older environment are not mistaken for this one's.
ENV_VERSION = "r3m-mj_envs-v0.0.5/1"
HORIZON = 50
FRAME_SKIP = 40
SOLVED_FRACTION = 0.15  # solved: every object joint within 0.15 x its range of its goal
SUCCESS_MIN_SOLVED_STEPS = 5  # success: solved on more than this many steps of an episode
ROBOT_NOISE = 0.05  # reset noise: 0.05 * (U[0,1) - 0.5) * joint range
DESK_POS = np.array([-0.1, 0.75, 0.0])
DESK_SHIFT = 0.1  # desk moved by U(-0.1, 0.1) per axis
MAX_RESET_DRAWS = 1000  # desk redraws before a reset gives up (the rule keeps 55% of draws)
N_ROBOT = 9
N_OBJECT = len(OBJECT_JOINTS) + len(KETTLE_SPAN)  # the 15 coordinates of the solved test


@dataclass
class StepResult:
    """What one control step returns."""

    proprio: np.ndarray  # (9,) joint positions after the step
    solved: bool  # the task's solved test on this step
    done: bool  # the 50-step horizon is reached


def apply_action(model, data, action: np.ndarray, dt: float) -> None:
    """R3M's velocity action on a simulator state, physics only: clip `action` (9,) to [-1, 1],
    velocity 2 pi x action, servo targets = joint positions + velocity x dt within R3M's
    position limits, then 40 physics steps. `KitchenEnv.step` and planners share it."""
    mujoco = load_mujoco()
    velocity = ACTION_SCALE * np.clip(action, -1.0, 1.0)
    target = data.qpos[:N_ROBOT] + velocity * dt
    data.ctrl[:] = np.clip(target, POS_RANGE[:, 0], POS_RANGE[:, 1])
    mujoco.mj_step(model, data, nstep=FRAME_SKIP)


class KitchenEnv:
    """One Franka Kitchen task with R3M's reset randomisation, success rule and cameras.

    Args:
        task: a task name (see `crobo.envs.kitchen.TASKS`).
        seed: seeds the episodes that `reset()` draws when it is given no seed.
        camera: the default camera of `render()` (`left_cap2` or `right_cap2`).
        size: rendered image side in pixels.
    """

    horizon = HORIZON
    action_dim = N_ROBOT

    def __init__(
        self,
        task: str | KitchenTask,
        seed: int | None = None,
        camera: str = "left_cap2",
        size: int = 256,
    ) -> None:
        self._mj = load_mujoco()
        self.task = task if isinstance(task, KitchenTask) else get_task(task)
        self.camera = check_camera(camera)
        self.size = int(size)
        self.model = build_model()
        self.data = self._mj.MjData(self.model)
        m = self.model
        self._desk = m.body("desk").id
        kettle = m.joint("kettle")
        self._kettle = slice(kettle.qposadr[0], kettle.qposadr[0] + 7)  # (x, y, z, quaternion)
        # The furniture and the kettle start where the model's key 0 has them (resting); the
        # robot starts in R3M's pose.
        self._init_qpos = m.key_qpos[0].copy()
        self._init_qpos[:N_ROBOT] = START_QPOS
        self._init_qvel = np.zeros(m.nv)
        self._init_qvel[:N_ROBOT] = START_QVEL
        self._robot_range = joint_ranges(m, tuple(m.joint(i).name for i in range(N_ROBOT)))
        self._obj_adr = np.array([m.joint(n).qposadr[0] for n in OBJECT_JOINTS])
        obj_range = joint_ranges(m, OBJECT_JOINTS)
        span = np.concatenate([obj_range[:, 1] - obj_range[:, 0], KETTLE_SPAN])  # (15,)
        self._obj_tol = SOLVED_FRACTION * span
        # R3M's goal for the objects a task does not name is their state when the env is built:
        # the furniture closed and off, the kettle resting on its burner (key 0 here; R3M's
        # model default has the same kettle pose).
        self._default_goal = self._objects(self._init_qpos)
        self._task_index = OBJECT_JOINTS.index(self.task.joint)
        self.dt = FRAME_SKIP * m.opt.timestep
        self._rng = np.random.default_rng(seed)
        self._renderer = None
        self.goal = self._default_goal.copy()
        self.goal[self._task_index] = self.task.goal
        self.start_draws = 0
        self.t = 0
        self.solved_steps = 0
        self.episode_seed: int | None = None
        self.reset()

    # ---- episode -------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start an episode (seeded if `seed` is given) and return the (9,) joint positions.

        Robot joints get 0.05 * (U[0,1) - 0.5) * range noise; the desk (the whole kitchen but
        the kettle) moves to [-0.1, 0.75, 0] + U(-0.1, 0.1)^3, redrawn while the start scene
        has more than 4 contacts (R3M's `while ncon > 4`). The kettle stays where it is in the
        world: a desk moved up would push the stove into it (many contacts, so redrawn), one
        moved down leaves it to drop onto the stove in the first steps.
        """
        if seed is None:
            seed = int(self._rng.integers(2**31 - 1))
        self.episode_seed = int(seed)
        rng = np.random.default_rng(self.episode_seed)
        noise = ROBOT_NOISE * (rng.random(N_ROBOT) - 0.5) * self.robot_span
        self.start_draws = 0  # desk shifts drawn for this start (1 when the first is kept)
        while self.start_draws < MAX_RESET_DRAWS:
            self.start_draws += 1
            shift = rng.uniform(-DESK_SHIFT, DESK_SHIFT, size=3)
            if self.place(shift, noise) <= MAX_START_CONTACTS:
                break
        else:
            raise CroboError(
                f"kitchen reset: every one of {MAX_RESET_DRAWS} desk shifts left the start scene "
                f"with more than {MAX_START_CONTACTS} contacts (seed {seed}); the model file may "
                "have changed"
            )
        self.t = 0
        self.solved_steps = 0
        return self.proprio

    @property
    def robot_span(self) -> np.ndarray:
        """(9,) the robot joints' ranges (upper - lower), which scale the reset noise."""
        return self._robot_range[:, 1] - self._robot_range[:, 0]

    def place(self, shift: np.ndarray, noise: np.ndarray) -> int:
        """Set the start state for a desk shift (3,) and robot joint noise (9,); return the
        start scene's contact count (what the redraw rule judges)."""
        m, d = self.model, self.data
        self._mj.mj_resetData(m, d)
        m.body_pos[self._desk] = DESK_POS + shift
        qpos = self._init_qpos.copy()
        qpos[:N_ROBOT] = np.clip(qpos[:N_ROBOT] + noise, POS_RANGE[:, 0], POS_RANGE[:, 1])
        d.qpos[:] = qpos
        d.qvel[:] = self._init_qvel
        d.ctrl[:] = qpos[:N_ROBOT]
        self._mj.mj_forward(m, d)
        return int(d.ncon)

    def step(self, action: np.ndarray) -> StepResult:
        """Apply a 9-d normalised joint-velocity action for one control step (40 physics steps)."""
        if self.t >= self.horizon:
            raise CroboError(f"kitchen episode is over ({self.horizon} steps); call reset()")
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (N_ROBOT,):
            raise CroboError(f"kitchen action must have {N_ROBOT} values, got shape {action.shape}")
        apply_action(self.model, self.data, action, self.dt)
        self.t += 1
        solved = self.is_solved()
        self.solved_steps += int(solved)
        return StepResult(self.proprio, solved, self.t >= self.horizon)

    # ---- state ---------------------------------------------------------------------------
    @property
    def proprio(self) -> np.ndarray:
        """(9,) robot joint positions (7 arm joints, 2 fingers)."""
        return self.data.qpos[:N_ROBOT].copy()

    @property
    def desk_shift(self) -> np.ndarray:
        """(3,) the desk's shift from its nominal place in this episode."""
        return self.model.body_pos[self._desk] - DESK_POS

    def state(self) -> np.ndarray:
        """(21,) a privileged state for BC ceilings: the 9 robot and the 9 object joint positions
        and the desk's shift (3,) from its nominal place; without the shift a policy on joints
        alone cannot know where the handles are."""
        return np.concatenate([self.proprio, self.object_qpos(), self.desk_shift])

    def object_qpos(self) -> np.ndarray:
        """(9,) object joint positions, in `OBJECT_JOINTS` order."""
        return self.data.qpos[self._obj_adr].copy()

    def _objects(self, qpos: np.ndarray) -> np.ndarray:
        """(15,) the solved test's coordinates: the 9 object joints, then the kettle's position
        and x-y-z angles (R3M's six kettle joints)."""
        kettle = qpos[self._kettle]
        return np.concatenate([qpos[self._obj_adr], kettle[:3], quat_to_xyz_angles(kettle[3:])])

    def object_values(self) -> np.ndarray:
        """(15,) what the solved test compares with the goal (see `_objects`)."""
        return self._objects(self.data.qpos)

    def set_object_qpos(self, values: np.ndarray) -> None:
        """Put the object joints at `values` (for tests and demonstrations of the rule)."""
        self.data.qpos[self._obj_adr] = values
        self._mj.mj_forward(self.model, self.data)

    def goal_error(self, qpos: np.ndarray | None = None) -> np.ndarray:
        """(15,) each object coordinate's distance from its goal in units of its tolerance
        (0.15 x range), for the simulator state `qpos` (default: the env's own); the task's
        joint is at `task_index`."""
        values = self.object_values() if qpos is None else self._objects(qpos)
        return np.abs(values - self.goal) / self._obj_tol

    def is_solved(self) -> bool:
        """All 15 object coordinates within 0.15 x their range of the goal: the task's joint
        at the task's goal, every other closed, off or resting as the model builds it."""
        return bool(np.all(self.goal_error() < 1.0))

    @property
    def task_index(self) -> int:
        """Where the task's joint sits in `OBJECT_JOINTS` and `goal_error()`."""
        return self._task_index

    def task_progress(self, qpos: np.ndarray | None = None) -> float:
        """The task joint's value now, or in the simulator state `qpos` (experts and logs)."""
        qpos = self.data.qpos if qpos is None else qpos
        return float(qpos[self._obj_adr[self._task_index]])

    @property
    def success(self) -> bool:
        """The episode counts as a success: solved on more than 5 of its steps."""
        return self.solved_steps > SUCCESS_MIN_SOLVED_STEPS

    # ---- images --------------------------------------------------------------------------
    def render(self, camera: str | None = None) -> np.ndarray:
        """(size, size, 3) uint8 RGB from `camera` (default: the env's camera); no shadows,
        reflections or multisampling."""
        cam = check_camera(camera) if camera is not None else self.camera
        if self._renderer is None:
            self._renderer = self._mj.Renderer(self.model, self.size, self.size)
            flags = self._renderer.scene.flags
            flags[self._mj.mjtRndFlag.mjRND_SHADOW] = 0
            flags[self._mj.mjtRndFlag.mjRND_REFLECTION] = 0
        self._renderer.update_scene(self.data, camera=cam)
        return self._renderer.render()

    def close(self) -> None:
        """Free the renderer's GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> KitchenEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
