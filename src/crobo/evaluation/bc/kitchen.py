"""The Franka Kitchen BC suite: R3M's protocol (facebookresearch/r3m, eval branch,
`evaluation/r3meval/core/train_loop.py`, `utils/behavior_cloning.py`, `core/config/BC_config.yaml`;
see docs/kitchen.md).

Input: the frozen encoder's embedding of the current frame ++ the 9 robot joint positions.
Policy: BatchNorm1d -> Linear 256 -> tanh -> Linear 256 -> tanh -> Linear 9, last layer x 1e-2
at init, no output squashing (the environment clips). Training: MSE, Adam 1e-3, batches of
32 drawn with replacement, 20,000 steps, 25 demonstrations. Evaluation: every 1,000 steps,
50 rollouts seeded `seed + eval_index + episode` (offset by EVAL_SEED_BASE, away from the
demo seeds); an episode scores 100 if the task is solved on more than 5 of its 50 steps.
The two cameras are variants: 5 seeds x 2 cameras = 10 runs pooled in the reported mean.

Demonstrations of a task and camera are found under `--demos ROOT` as
`ROOT/<task>_<camera>/` (recorded by `crobo demos kitchen`), or R3M's release layout
`ROOT/final_paths_multiview_rb_200/<camera>/kitchen_<task>-v3.pickle`; ROOT may also be one
task's crobo folder itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from crobo.envs.kitchen import CAMERAS, TASKS, get_task
from crobo.envs.kitchen.env import ENV_VERSION
from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.core import Budget, DemoSet, Schedule, pick_budget
from crobo.evaluation.bc.demos import INDEX, Episode, file_digest, open_folder, read_index
from crobo.evaluation.bc.kitchen_files import R3M_FOLDER, r3m_pickle_path, read_r3m_pickle
from crobo.evaluation.bc.policy import PolicySpec

BUDGETS = {
    "paper": Budget(
        "paper",
        demos=25,
        schedule=Schedule("step", 20_000, 1_000, 32),
        rollouts=50,
        seeds=tuple(range(5)),
    ),
    # Same code path, smaller numbers: for a CPU or a first look.
    "quick": Budget(
        "quick", demos=5, schedule=Schedule("step", 1_000, 500, 32), rollouts=4, seeds=(0,)
    ),
}
EVAL_SEED_BASE = 100_000  # rollout seeds; demos are recorded from seed 0 upward
N_PROPRIO = 9


def task_folder(task: str, camera: str) -> str:
    """Default folder of a task's demos from one camera under a --demos root."""
    return f"{task}_{camera}"


@dataclass
class R3MDemo:
    """One path of an R3M demo pickle (the pickle is read once for all its paths)."""

    episodes: list[Episode]  # the whole pickle's paths, shared
    position: int
    key: str
    source: str

    def load(self) -> Episode:
        return self.episodes[self.position]

    def read(self, *names: str) -> dict[str, np.ndarray]:
        arrays = self.load().arrays()
        missing = [n for n in names if n not in arrays]
        if missing:
            raise DataError(
                f"{self.source} has no {missing} (R3M paths hold images, actions, observations)"
            )
        return {k: arrays[k] for k in (names or arrays)}


@dataclass
class KitchenSuite:
    """The five R3M kitchen tasks for the BC core."""

    name: str = "kitchen"
    tasks: tuple[str, ...] = tuple(TASKS)
    score_name: str = "success %"
    report_name: str = "success %"

    def budget(self, name: str) -> Budget:
        return pick_budget(BUDGETS, name)

    def variants(self, task: str) -> tuple[str, ...]:
        return tuple(CAMERAS)

    def open_demos(self, task: str, root: Path | None, count: int, variant: str = "") -> DemoSet:
        get_task(task)
        camera = variant or "left_cap2"
        if camera not in CAMERAS:
            raise ConfigError(
                f"unknown kitchen camera '{camera}'. Valid cameras: {', '.join(CAMERAS)}"
            )
        if root is None:
            raise DataError(
                f"no demonstrations given for {task}: record them with `crobo demos kitchen {task} "
                f"--camera {camera} --out demos/{task_folder(task, camera)}` and pass --demos demos"
            )
        root = Path(root)
        folder = root if (root / INDEX).is_file() else root / task_folder(task, camera)
        if folder.is_dir():
            index = read_index(folder)
            if (index.get("task"), index.get("camera")) != (task, camera):
                raise DataError(
                    f"{folder} holds demos of {index.get('task')} from {index.get('camera')}, "
                    f"not {task} from {camera}"
                )
            recorded = index["settings"].get("env")
            if recorded != ENV_VERSION:
                raise DataError(
                    f"{folder} was recorded in kitchen {recorded or 'before versions were kept'}, "
                    f"not the current {ENV_VERSION} (action scale, start pose or success rule "
                    f"differ); record it again with `crobo demos kitchen {task} --camera {camera}`"
                )
            refs = open_folder(folder, count)[1]
            env = {"size": int(index["settings"]["size"]), "camera": camera, "env": ENV_VERSION}
            return DemoSet(refs, str(folder), env, None)
        pickled = root if root.is_file() else r3m_pickle_path(root, task, camera)
        if pickled.is_file():
            paths = read_r3m_pickle(pickled, count)
            digest = file_digest(pickled)
            refs = [R3MDemo(paths, i, f"{digest}-{i}", f"{pickled}[{i}]") for i in range(count)]
            # R3M's actions are in R3M's scale (2 pi rad/s per unit), the env's own.
            env = {"size": int(paths[0].frames.shape[1]), "camera": camera, "env": ENV_VERSION}
            return DemoSet(refs, str(pickled), env, None)
        raise DataError(
            f"no demonstrations of {task} from {camera}: looked for {folder} and "
            f"{root / R3M_FOLDER / camera}"
        )

    def action_dim(self, task: str) -> int:
        return 9

    def policy_inputs(self, feats: np.ndarray, demo) -> np.ndarray:
        proprio = demo.read("proprio")["proprio"].astype(np.float32)  # (T, 9)
        if len(proprio) != len(feats):
            raise DataError(
                f"{demo.source}: {len(feats)} features but {len(proprio)} proprioception rows"
            )
        return np.concatenate([feats, proprio], axis=1)  # (T, D) ++ (T, 9) -> (T, D + 9)

    def policy_spec(self, in_dim: int, act_dim: int) -> PolicySpec:
        return PolicySpec(
            in_dim, act_dim, hidden=(256, 256), activation="tanh", last_layer_scale=1e-2
        )

    def eval_seeds(self, run_seed: int, eval_index: int, count: int) -> list[int]:
        return [EVAL_SEED_BASE + run_seed + eval_index + k for k in range(count)]  # R3M's seeding

    @torch.no_grad()
    def run_episode(self, task: str, seed: int, featurizer, policy: nn.Module, env: dict) -> float:
        """One rollout; 100 if the episode succeeds (solved on more than 5 of 50 steps), else 0."""
        from crobo.envs.kitchen import make

        with make(task, seed=seed, camera=env["camera"], size=int(env["size"])) as sim:
            proprio = sim.reset(seed=seed)
            for _ in range(sim.horizon):
                frame = sim.render() if featurizer.uses_frames else None
                feat = featurizer.step(frame, sim.state())  # (D,)
                x = np.concatenate([feat, proprio]).astype(np.float32)  # (D + 9,)
                action = policy(torch.from_numpy(x)[None])[0].numpy()  # (9,)
                proprio = sim.step(action).proprio
            return 100.0 if sim.success else 0.0

    def aggregate(self, episode_scores: list[float]) -> float:
        return float(np.mean(episode_scores))

    def normalize(self, score: float) -> float:
        return score
