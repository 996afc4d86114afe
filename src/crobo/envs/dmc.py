"""DeepMind Control Suite tasks of the CortexBench protocol, on dm_control 1.0.44 / MuJoCo 3.11.

    env = make_env("walker/stand", size=256, action_repeat=1, seed=0)
    # Step(state (S,), frame (H, W, 3) uint8, reward 0, last False)
    step = env.reset()
    step = env.step(np.zeros(env.action_dim))
    env.close()

Episodes are 1,000 control steps of dm_control (walker 25 s / 0.025 s, reacher and finger
20 s / 0.02 s, cheetah 10 s / 0.01 s); with action repeat k an agent sees 1,000 / k decisions
and the reward summed over the k physics steps, so returns stay on the 0-1,000 scale for any k.
Frames come from camera 0 and are rendered headless (MUJOCO_GL defaults to egl when the first
env is made).

The registry holds the five tasks of the official CroBo DMC evaluation (KoreanChirs/CroBo at
0874316, eval-DMC/eval_run.sh), in that script's order. The paper reports four of them
(`paper=True`, PAPER_TASKS); cheetah/run is the official script's fifth, run only when asked
for by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crobo.envs.gl import use_headless_gl
from crobo.errors import ConfigError

# CortexBench's DMC demonstrations act every 2nd control step: its pickles hold ~500 frames per
# 1,000-step episode (~9.2 GiB for 100 demos of 256 x 256 x 3 frames); see docs/bc_dmc.md.
DEFAULT_ACTION_REPEAT = 2


@dataclass(frozen=True)
class DMCTask:
    """One task of the registry: the dm_control (domain, task) pair, its episode length, and
    whether the paper reports it."""

    domain: str
    task: str
    episode_steps: int = 1000  # control steps at action repeat 1 (dm_control's time limit)
    paper: bool = True  # among the paper's nine BC tasks (its DMC four)


TASKS: dict[str, DMCTask] = {  # in eval_run.sh's order
    "walker/stand": DMCTask("walker", "stand"),
    "walker/walk": DMCTask("walker", "walk"),
    "reacher/easy": DMCTask("reacher", "easy"),
    "cheetah/run": DMCTask("cheetah", "run", paper=False),  # run by eval_run.sh, not reported
    "finger/spin": DMCTask("finger", "spin"),
}
# The paper's four, in its table's order (the registry's, less cheetah/run).
PAPER_TASKS: tuple[str, ...] = tuple(name for name, spec in TASKS.items() if spec.paper)
# eval_run.sh's `env=dmc_{walker_stand, walker_walk, reacher_easy, cheetah_run, finger_spin}-v1`.
OFFICIAL_TASKS: tuple[str, ...] = (
    "walker/stand",
    "walker/walk",
    "reacher/easy",
    "cheetah/run",
    "finger/spin",
)


def get_task(name: str) -> DMCTask:
    """Look a task up by 'domain/task'; unknown names fail with the list of valid names."""
    if name not in TASKS:
        raise ConfigError(f"unknown DMC task '{name}'. Valid: {', '.join(TASKS)}")
    return TASKS[name]


@dataclass
class Step:
    """What an agent sees after reset or step."""

    state: np.ndarray  # (S,) float32, the flattened dm_control observation dict
    frame: np.ndarray | None  # (H, W, 3) uint8 from camera 0, None when rendering is off
    reward: float  # summed over the action repeat; 0.0 after reset
    last: bool  # True on the final step of the episode


def flatten_observation(obs: dict) -> np.ndarray:
    """dm_control's ordered observation dict -> (S,) float32 in the dict's order."""
    return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in obs.values()])


class DMCEnv:
    """A dm_control task with rendering from camera 0, an action repeat, and seedable resets.

    Args:
        name: 'domain/task', one of TASKS.
        size: rendered frame height and width in pixels.
        action_repeat: physics control steps per agent action (rewards are summed).
        seed: seed of the task's random state (initial poses, targets).
        render: False skips rendering (experts on state, RL training).
        camera: camera id of the rendered view.
    """

    def __init__(
        self,
        name: str,
        size: int = 256,
        action_repeat: int = 1,
        seed: int = 0,
        render: bool = True,
        camera: int = 0,
    ) -> None:
        if action_repeat < 1:
            raise ConfigError(f"action_repeat must be >= 1, got {action_repeat}")
        if size < 8:
            raise ConfigError(f"render size must be >= 8 pixels, got {size}")
        use_headless_gl()  # dm_control picks its GL back-end when first imported
        from dm_control import suite  # heavy import, only when an env is made

        self.name = name
        self.spec = get_task(name)
        self.size = size
        self.action_repeat = action_repeat
        self.render_frames = render
        self.camera = camera
        self._env = suite.load(self.spec.domain, self.spec.task, task_kwargs={"random": seed})
        aspec = self._env.action_spec()
        self.action_low = np.asarray(aspec.minimum, dtype=np.float32)  # (A,)
        self.action_high = np.asarray(aspec.maximum, dtype=np.float32)  # (A,)
        self.action_dim = int(aspec.shape[0])
        self.state_dim = int(
            sum(int(np.prod(s.shape)) for s in self._env.observation_spec().values())
        )
        self.max_steps = -(-self.spec.episode_steps // action_repeat)  # agent decisions per episode
        self._closed = False

    @property
    def physics(self):
        """The dm_control Physics (privileged access for scripted experts and state capture)."""
        return self._env.physics

    @property
    def decision_seconds(self) -> float:
        """Simulated seconds per agent decision: dm_control's control timestep x action repeat
        (0.04 s for reacher/easy at repeat 2); its inverse is the frame rate of a rollout."""
        return float(self._env.control_timestep()) * self.action_repeat

    def observation_spec(self) -> dict:
        """dm_control's observation spec (name -> ArraySpec)."""
        return self._env.observation_spec()

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 frame from the camera at the configured size."""
        frame = self._env.physics.render(height=self.size, width=self.size, camera_id=self.camera)
        return np.ascontiguousarray(frame, dtype=np.uint8)

    def physics_state(self) -> np.ndarray:
        """(Q,) float64 full physics state (qpos, qvel, act), enough to restore the scene."""
        return np.asarray(self._env.physics.get_state(), dtype=np.float64).copy()

    def reset(self, seed: int | None = None) -> Step:
        """Start an episode; a given seed re-seeds the task's random state first."""
        if seed is not None:
            self._env.task.random.seed(seed)
        ts = self._env.reset()
        return Step(
            flatten_observation(ts.observation),
            self.render() if self.render_frames else None,
            0.0,
            False,
        )

    def step(self, action: np.ndarray) -> Step:
        """Apply a clipped (A,) action for `action_repeat` physics control steps."""
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        if action.shape[0] != self.action_dim:
            raise ConfigError(
                f"{self.name}: action has {action.shape[0]} values, the task takes "
                f"{self.action_dim}"
            )
        action = np.clip(action, self.action_low, self.action_high)
        reward = 0.0
        for _ in range(self.action_repeat):
            ts = self._env.step(action)
            reward += float(ts.reward or 0.0)
            if ts.last():
                break
        frame = self.render() if self.render_frames else None
        return Step(flatten_observation(ts.observation), frame, reward, bool(ts.last()))

    def close(self) -> None:
        """Free the renderer context (safe to call twice)."""
        if not self._closed:
            self._closed = True
            self._env.close()

    def __enter__(self) -> DMCEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_env(
    name: str, size: int = 256, action_repeat: int = 1, seed: int = 0, render: bool = True
) -> DMCEnv:
    """Build a DMCEnv (see its Args)."""
    return DMCEnv(name, size=size, action_repeat=action_repeat, seed=seed, render=render)
