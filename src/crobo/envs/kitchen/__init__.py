"""Franka Kitchen single-task environments (R3M protocol) on gymnasium-robotics' model.

from crobo.envs.kitchen import make, TASKS
env = make("light_on", seed=0, camera="right_cap2")
"""

from __future__ import annotations

from crobo.envs.kitchen.env import HORIZON, KitchenEnv, StepResult
from crobo.envs.kitchen.model import CAMERAS
from crobo.envs.kitchen.tasks import OBJECT_JOINTS, TASKS, KitchenTask, get_task


def make(
    task: str, seed: int | None = None, camera: str = "left_cap2", size: int = 256
) -> KitchenEnv:
    """The environment for `task` (one of `TASKS`); unknown names raise ConfigError listing them."""
    return KitchenEnv(get_task(task), seed=seed, camera=camera, size=size)


__all__ = [
    "make",
    "KitchenEnv",
    "StepResult",
    "KitchenTask",
    "TASKS",
    "CAMERAS",
    "OBJECT_JOINTS",
    "HORIZON",
    "get_task",
]
