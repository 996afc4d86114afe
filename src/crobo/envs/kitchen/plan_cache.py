"""Finished kitchen plans on disk, so an episode is planned once for every camera and re-score.

    cache = PlanCache(default_root())          # ~/.cache/crobo/kitchen-plans (XDG_CACHE_HOME)
    PlannedExpert(env, cache=cache)

One file per task and seed, `<root>/<task>/seed_<seed>.npz`, holding the plan's actions and
outcome with the planner settings and the environment's version (`ENV_VERSION`); an entry made
with other settings or an older environment is planned again (and replaced). Files are written
to a temp name and renamed, so a killed run leaves no half entry.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from crobo.envs.kitchen.env import ENV_VERSION
from crobo.envs.kitchen.planner import PlannerConfig, PlanResult
from crobo.errors import DataError


def default_root() -> Path:
    """The per-user cache folder for kitchen plans."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "crobo" / "kitchen-plans"


class PlanCache:
    """Plans stored under `root` (see the module docstring)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def path(self, task: str, seed: int) -> Path:
        return self.root / task / f"seed_{int(seed):06d}.npz"

    @staticmethod
    def key(config: PlannerConfig) -> str:
        return json.dumps({"env": ENV_VERSION, "planner": asdict(config)}, sort_keys=True)

    def load(self, task: str, seed: int, config: PlannerConfig) -> PlanResult | None:
        """The stored plan for (task, seed) made with `config`, else None."""
        path = self.path(task, seed)
        if not path.is_file():
            return None
        try:
            with np.load(path) as z:
                if str(z["key"]) != self.key(config):
                    return None
                return PlanResult(
                    z["actions"].astype(np.float64),
                    bool(z["success"]),
                    int(z["solved_steps"]),
                    int(z["passes"]),
                    int(z["sim_steps"]),
                    float(z["progress"]),
                )
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as err:
            raise DataError(
                f"cannot read the kitchen plan {path} ({err}); delete it and it is planned again"
            ) from err

    def save(self, task: str, seed: int, config: PlannerConfig, result: PlanResult) -> Path:
        path = self.path(task, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez(
                f,
                key=np.array(self.key(config)),
                actions=result.actions,
                success=result.success,
                solved_steps=result.solved_steps,
                passes=result.passes,
                sim_steps=result.sim_steps,
                progress=result.progress,
            )
        tmp.replace(path)
        return path
