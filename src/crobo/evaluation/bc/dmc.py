"""The DeepMind Control Suite BC suite (CortexBench protocol, facebookresearch/eai-vc
`cortexbench/mujoco_vc/visual_imitation/train_loop.py`; see docs/bc_dmc.md).

Input: "flare" history of 3 embeddings [e(t-1) - e(t-2), e(t) - e(t-1), e(t)], no proprioception.
Policy: BatchNorm1d -> 3 x (Linear 256 -> ReLU) -> Linear A, the last layer x 1e-2 at init
(mjrl's BatchNormMLP). Training: epochs of shuffled batches of 256, Adam 1e-3, MSE.
Evaluation: after epochs 6, 11, ..., 96 and 100 (the reference's 0-based epoch index 5, 10, ...,
95 and the last), 10 rollouts on the same 10 seeds each time, score = mean episode return;
normalized score = peak mean return / 10 (returns are at most 1,000). Rollouts use the demos'
render size, action repeat (2 by default, see docs/bc_dmc.md) and horizon.

Tasks: `DMCSuite()` runs the paper's four by default and cheetah/run only when named
(`optional_tasks`); `official_suite()` runs the five of the official eval-DMC/eval_run.sh.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from crobo.envs.dmc import DEFAULT_ACTION_REPEAT, OFFICIAL_TASKS, PAPER_TASKS, TASKS, get_task
from crobo.envs.gl import use_headless_gl
from crobo.errors import DataError
from crobo.evaluation.bc.core import Budget, DemoSet, Schedule, pick_budget
from crobo.evaluation.bc.demos import INDEX, read_index
from crobo.evaluation.bc.dmc_demos import cortexbench_name, load_demos
from crobo.evaluation.bc.features import flare_fuse
from crobo.evaluation.bc.policy import PolicySpec

BUDGETS = {
    "paper": Budget(
        "paper",
        demos=100,
        schedule=Schedule("epoch", 100, 5, 256, eval_offset=1),
        rollouts=10,
        seeds=tuple(range(10)),
    ),
    # Same code path, smaller numbers: for a CPU or a first look.
    "quick": Budget(
        "quick",
        demos=10,
        schedule=Schedule("epoch", 20, 10, 256, eval_offset=1),
        rollouts=3,
        seeds=(0, 1),
    ),
}
EVAL_SEED_BASE = 1_000  # rollout seeds 1000.. (demos use 0..99, expert scoring 10000..)


def task_folder(task: str) -> str:
    """Default folder name of a task's demos under a --demos root: walker/stand -> walker_stand."""
    return task.replace("/", "_")


@functools.cache
def _action_dim(task: str) -> int:
    use_headless_gl()  # dm_control picks its GL back-end when first imported
    from dm_control import suite

    spec = get_task(task)
    env = suite.load(spec.domain, spec.task)
    try:
        return int(env.action_spec().shape[0])
    finally:
        env.close()


@dataclass
class DMCSuite:
    """DMC tasks for the BC core. `pickle_action_repeat` is assumed for CortexBench pickles.
    `tasks` run when none are named; `optional_tasks` only when named (`--tasks cheetah/run`)."""

    history: int = 3
    pickle_action_repeat: int = DEFAULT_ACTION_REPEAT
    name: str = "dmc"
    tasks: tuple[str, ...] = PAPER_TASKS
    optional_tasks: tuple[str, ...] = tuple(t for t in TASKS if t not in PAPER_TASKS)
    score_name: str = "mean return"
    report_name: str = "normalized score (mean return / 10)"

    def __post_init__(self) -> None:
        for task in self.tasks + self.optional_tasks:
            get_task(task)  # an unknown name fails with the registry's names

    def budget(self, name: str) -> Budget:
        return pick_budget(BUDGETS, name)

    def variants(self, task: str) -> tuple[str, ...]:
        return ("",)  # one camera, so one run per seed

    def open_demos(self, task: str, root: Path | None, count: int, variant: str = "") -> DemoSet:
        """Demos of `task` under root: <root>/<domain>_<task>/ (crobo),
        <root>/dmc_<domain>_<task>-v1.pickle
        (CortexBench), or root itself when it is that task's crobo folder or pickle."""
        get_task(task)
        if root is None:
            raise DataError(
                f"no demonstrations given for {task}: record them with "
                f"`crobo demos dmc {task} --out demos/{task_folder(task)}` and pass --demos demos"
            )
        root = Path(root)
        folder, pickled = root / task_folder(task), root / cortexbench_name(task)
        if (root / INDEX).is_file():
            folder = root  # root is itself one task's demo folder
        elif root.is_file():
            pickled = root
        if folder.is_dir():
            index = read_index(folder)
            if index.get("task") != task:
                raise DataError(f"{folder} holds demos of {index.get('task')}, not {task}")
            refs = load_demos(folder, count)
            return DemoSet(refs, str(folder), dict(index["settings"]), index.get("mean_return"))
        if pickled.is_file():
            refs = load_demos(pickled, count)
            first = refs[0].read("frames")["frames"]
            returns = [float(r.read("rewards")["rewards"].sum()) for r in refs]
            env = {
                "size": int(first.shape[1]),
                "action_repeat": self.pickle_action_repeat,
                "max_steps": None,
                "camera": 0,
            }
            return DemoSet(refs, str(pickled), env, float(np.mean(returns)))
        raise DataError(f"no demonstrations of {task} found: looked for {folder} and {pickled}")

    def action_dim(self, task: str) -> int:
        return _action_dim(task)

    def policy_inputs(self, feats: np.ndarray, demo) -> np.ndarray:
        return flare_fuse(feats, self.history)  # (T, D) -> (T, 3D)

    def policy_spec(self, in_dim: int, act_dim: int) -> PolicySpec:
        return PolicySpec(
            in_dim, act_dim, hidden=(256, 256, 256), activation="relu", last_layer_scale=1e-2
        )

    def eval_seeds(self, run_seed: int, eval_index: int, count: int) -> list[int]:
        return [EVAL_SEED_BASE + k for k in range(count)]  # the same seeds at every evaluation

    @torch.no_grad()
    def run_episode(self, task: str, seed: int, featurizer, policy: nn.Module, env: dict) -> float:
        """One rollout: embed each frame, fuse the last 3 embeddings, act; returns the episode
        return."""
        from crobo.envs.dmc import DMCEnv

        total = 0.0
        with DMCEnv(
            task,
            size=int(env["size"]),
            action_repeat=int(env["action_repeat"]),
            seed=seed,
            render=featurizer.uses_frames,
        ) as sim:
            step = sim.reset(seed=seed)
            horizon = (
                sim.max_steps
                if env.get("max_steps") is None
                else min(int(env["max_steps"]), sim.max_steps)
            )
            first = featurizer.step(step.frame, step.state)  # (D,)
            history = deque(
                [first] * self.history, maxlen=self.history
            )  # at reset: the first embedding
            for t in range(horizon):
                x = flare_fuse(np.stack(history), self.history)[-1]  # (3D,)
                action = policy(torch.from_numpy(x)[None])[0].numpy()  # (A,)
                step = sim.step(action)  # clipped to the action box inside
                total += step.reward
                if step.last or t == horizon - 1:
                    break  # no embedding of a frame nobody acts on
                history.append(featurizer.step(step.frame, step.state))
        return total

    def aggregate(self, episode_scores: list[float]) -> float:
        return float(np.mean(episode_scores))

    def normalize(self, score: float) -> float:
        return score / 10.0  # returns are at most 1,000: 100 = a perfect episode


def official_suite(pickle_action_repeat: int = DEFAULT_ACTION_REPEAT) -> DMCSuite:
    """The five tasks of the official CroBo DMC evaluation (KoreanChirs/CroBo at 0874316,
    eval-DMC/eval_run.sh), in its order: the paper's four and cheetah/run."""
    return DMCSuite(
        pickle_action_repeat=pickle_action_repeat,
        name="dmc_official",
        tasks=OFFICIAL_TASKS,
        optional_tasks=(),
    )
