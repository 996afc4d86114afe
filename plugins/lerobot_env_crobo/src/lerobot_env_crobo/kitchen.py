"""Franka Kitchen as a gymnasium env for LeRobot: crobo's `KitchenEnv` (R3M's protocol) with the
observations LeRobot reads.

    env = gym.make("lerobot_env_crobo/CroboKitchen-v0", task="sdoor_open", max_episode_steps=50)
    obs, info = env.reset(seed=100_000)  # obs["pixels"]["left_cap2"] (256, 256, 3) uint8,
                                         # obs["agent_pos"] (9,) joint positions
    obs, reward, terminated, truncated, info = env.step(action)  # action (9,) in [-1, 1]

Everything an episode is made of (the start from model key 1 with joint noise, the desk redraw,
the clipped velocity actions, the 50-step horizon, the solved test and the "solved on more than
5 steps" success) is `crobo.envs.kitchen.KitchenEnv`'s, called the way
`crobo.evaluation.bc.kitchen.KitchenSuite.run_episode` calls it: `reset(seed=s)`, then one
render and one `step` per decision. The reward is 1 on a step where the task is solved, so
`sum_rewards` in LeRobot's eval_info.json counts the solved steps; `is_success` is crobo's
episode success so far (it can only turn True), in the info of every reset and step.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from crobo.envs.kitchen import get_task, make

from .configs import KITCHEN_FPS, N_JOINTS

SEED_RANGE = 2**31 - 1  # episode seeds drawn for autoresets, KitchenEnv's own range


class CroboKitchenEnv(gym.Env):
    """One R3M kitchen task; see the module docstring.

    Args:
        task: one of crobo.envs.kitchen.TASKS.
        cameras: the views rendered into obs["pixels"], one key each (left_cap2, right_cap2).
        image_size: side of the square frames in pixels.
        render_mode: only "rgb_array" (the first camera's latest frame, for LeRobot's videos).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": KITCHEN_FPS}

    def __init__(
        self,
        task: str,
        cameras: Sequence[str] = ("left_cap2",),
        image_size: int = 256,
        render_mode: str = "rgb_array",
    ) -> None:
        if render_mode != "rgb_array":
            raise ValueError(f"render_mode={render_mode!r}: only 'rgb_array' is supported")
        if not cameras:
            raise ValueError("cameras: name at least one (left_cap2, right_cap2)")
        self.render_mode = render_mode
        self.metadata = dict(self.metadata)  # the vector env writes into its env's dict
        self.cameras = tuple(cameras)
        self.task = task
        self.task_description = get_task(task).description
        self._sim = make(task, camera=self.cameras[0], size=image_size)
        side = int(image_size)
        frame = spaces.Box(0, 255, (side, side, 3), np.uint8)
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Dict({cam: frame for cam in self.cameras}),
                "agent_pos": spaces.Box(-np.inf, np.inf, (N_JOINTS,), np.float64),
            }
        )
        # float64, KitchenEnv's own precision: a vector env casts actions to this dtype, and a
        # float32 space would round an expert's float64 actions (the policy's are float32).
        self.action_space = spaces.Box(-1.0, 1.0, (N_JOINTS,), np.float64)
        self._frame: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """An episode seeded `seed` starts exactly as crobo's rollout seeded `seed` does; an
        unseeded one (the vector env's autoreset) takes its seed from the env's np_random."""
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(SEED_RANGE)) if seed is None else int(seed)
        proprio = self._sim.reset(seed=episode_seed)  # (9,)
        info = {"is_success": False, "solved": False, "episode_seed": episode_seed}
        return self._observation(proprio), info

    def step(self, action: np.ndarray):
        result = self._sim.step(action)  # clipped to [-1, 1] inside
        info = {"is_success": self._sim.success, "solved": result.solved}
        # Never terminated: R3M's episodes run all 50 steps, success or not.
        return self._observation(result.proprio), float(result.solved), False, result.done, info

    def _observation(self, proprio: np.ndarray) -> dict:
        pixels = {cam: self._sim.render(cam) for cam in self.cameras}  # (S, S, 3) uint8 each
        self._frame = pixels[self.cameras[0]]
        return {"pixels": pixels, "agent_pos": proprio}

    def render(self) -> np.ndarray:
        """(S, S, 3) uint8: the first camera's frame of the latest observation (not drawn
        again: rendering is most of a step's time on a CPU)."""
        if self._frame is None:
            raise RuntimeError("render() before reset()")
        return self._frame

    def close(self) -> None:
        self._sim.close()
