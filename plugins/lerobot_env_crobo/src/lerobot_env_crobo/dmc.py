"""A DeepMind Control Suite task as a gymnasium env for LeRobot: crobo's `DMCEnv` (CortexBench's
protocol) with frames as the only observation.

    env = gym.make("lerobot_env_crobo/CroboDMC-v0", task="reacher/easy", max_episode_steps=500)
    obs, info = env.reset(seed=1000)     # obs["pixels"] (256, 256, 3) uint8 from camera 0
    obs, reward, terminated, truncated, info = env.step(action)  # reward over 2 control steps

The episode is `crobo.envs.dmc.DMCEnv`'s, called as `crobo.evaluation.bc.dmc.DMCSuite
.run_episode` calls it: `reset(seed=s)` re-seeds the task's random state, each step clips the
action to the task's box and repeats it `action_repeat` times, summing the reward, and the
episode ends when dm_control's 1,000-step time limit does (truncated, never terminated). DMC
has no success: `is_success` is False in every info, and the score is the return.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from crobo.envs.dmc import DEFAULT_ACTION_REPEAT, DMCEnv

SEED_RANGE = 2**31 - 1  # episode seeds drawn for autoresets


class CroboDMCEnv(gym.Env):
    """One DMC task; see the module docstring.

    Args:
        task: 'domain/task', one of crobo.envs.dmc.TASKS.
        image_size: side of the square frames in pixels.
        action_repeat: control steps per decision.
        render_mode: only "rgb_array" (the latest observed frame, for LeRobot's videos).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task: str,
        image_size: int = 256,
        action_repeat: int = DEFAULT_ACTION_REPEAT,
        render_mode: str = "rgb_array",
    ) -> None:
        if render_mode != "rgb_array":
            raise ValueError(f"render_mode={render_mode!r}: only 'rgb_array' is supported")
        self.render_mode = render_mode
        self.task = task
        self.task_description = task
        self._sim = DMCEnv(task, size=image_size, action_repeat=action_repeat, render=True)
        self.metadata = {**self.metadata, "render_fps": round(1 / self._sim.decision_seconds)}
        side = int(image_size)
        self.observation_space = spaces.Dict(
            {"pixels": spaces.Box(0, 255, (side, side, 3), np.uint8)}
        )
        self.action_space = spaces.Box(
            self._sim.action_low, self._sim.action_high, dtype=np.float32
        )
        self._frame: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """An episode seeded `seed` starts exactly as crobo's rollout seeded `seed` does; an
        unseeded one (the vector env's autoreset) takes its seed from the env's np_random."""
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(SEED_RANGE)) if seed is None else int(seed)
        step = self._sim.reset(seed=episode_seed)
        self._frame = step.frame  # (S, S, 3) uint8
        return {"pixels": step.frame}, {"is_success": False, "episode_seed": episode_seed}

    def step(self, action: np.ndarray):
        step = self._sim.step(action)
        self._frame = step.frame
        return {"pixels": step.frame}, step.reward, False, step.last, {"is_success": False}

    def render(self) -> np.ndarray:
        """(S, S, 3) uint8: the latest observed frame."""
        if self._frame is None:
            raise RuntimeError("render() before reset()")
        return self._frame

    def close(self) -> None:
        self._sim.close()
