"""Suite-agnostic behavior cloning with a frozen encoder: data, train loop, online evaluation.

One run, top to bottom (`run_bc`):
  1. features of every demo frame, once, from the on-disk cache (features.py);
  2. the suite turns them into policy inputs (DMC: flare history; Kitchen: ++ proprio);
  3. a BN-MLP policy is trained with MSE and Adam on the suite's schedule (epochs of shuffled
     batches, or steps of batches drawn with replacement);
  4. every `eval_every` units (and at the last) the policy is rolled out online in parallel
     processes (spawn) on the suite's fixed seeds; the curve's peak is the run's score.

A suite (DMC, Franka Kitchen) is data plus a few functions; see `Suite`. Budgets ("paper",
"quick") only change numbers, never the code path.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import nn

from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.demos import DemoRef
from crobo.evaluation.bc.features import demo_features, load_featurizer
from crobo.evaluation.bc.policy import PolicySpec, build_policy
from crobo.evaluation.bc.stats import peak


@dataclass(frozen=True)
class Schedule:
    """How long and how a policy trains. unit 'epoch': shuffled batches covering the data;
    unit 'step': one batch drawn with replacement per step. Evaluations follow every
    `eval_every` units from `eval_every + eval_offset` on, and the last: CortexBench counts
    epochs from 0 and evaluates after epoch index 5, 10, ..., i.e. after 6, 11, ... epochs
    (offset 1)."""

    unit: str
    total: int
    eval_every: int
    batch_size: int
    lr: float = 1e-3
    eval_offset: int = 0

    def __post_init__(self) -> None:
        if self.unit not in ("epoch", "step"):
            raise ConfigError(f"schedule unit must be 'epoch' or 'step', got '{self.unit}'")
        if min(self.total, self.eval_every, self.batch_size) < 1 or self.eval_offset < 0:
            raise ConfigError(f"schedule numbers must be >= 1 (eval_offset >= 0): {self}")

    def eval_points(self) -> list[int]:
        """Units after which to evaluate: every eval_every (from eval_every + eval_offset), and
        the last."""
        first = self.eval_every + self.eval_offset
        points = list(range(first, self.total + 1, self.eval_every))
        return points if points and points[-1] == self.total else points + [self.total]


@dataclass(frozen=True)
class Budget:
    """Everything a budget changes: demo count, schedule, rollouts per evaluation, run seeds."""

    name: str
    demos: int
    schedule: Schedule
    rollouts: int
    seeds: tuple[int, ...]


def pick_budget(budgets: dict[str, Budget], name: str) -> Budget:
    """A suite's budget by name; an unknown name fails with the valid ones."""
    if name not in budgets:
        raise ConfigError(f"unknown budget '{name}'. Valid: {', '.join(budgets)}")
    return budgets[name]


@dataclass
class DemoSet:
    """The demos of one task and the environment settings they were recorded with."""

    refs: list[DemoRef]
    source: str
    env: dict  # size, action_repeat, max_steps, ... (rollouts use the same)
    expert_return: float | None = None


class Suite(Protocol):
    """What a BC suite provides to the core (implemented by bc/dmc.py and bc/kitchen.py).

    A variant is a setting that multiplies the runs and is pooled with the seeds in the
    reported mean (Franka Kitchen: the two cameras, 5 seeds x 2 cameras = 10 runs); DMC has
    none. The DemoSet's `env` dict carries whatever run_episode needs (render size, camera).
    """

    name: str
    tasks: tuple[str, ...]
    score_name: str  # what one evaluation returns, e.g. "mean return" or "success %"
    report_name: str  # what normalize() gives, e.g. "normalized score"

    def budget(self, name: str) -> Budget: ...
    def variants(
        self, task: str
    ) -> tuple[str, ...]: ...  # runs per seed, pooled in the score ("" = one)
    def open_demos(
        self, task: str, root: Path | None, count: int, variant: str = ""
    ) -> DemoSet: ...
    def action_dim(self, task: str) -> int: ...
    def policy_inputs(self, feats: np.ndarray, demo: DemoRef) -> np.ndarray: ...  # (T, D) -> (T, I)
    def policy_spec(self, in_dim: int, act_dim: int) -> PolicySpec: ...
    def eval_seeds(self, run_seed: int, eval_index: int, count: int) -> list[int]: ...
    def run_episode(
        self, task: str, seed: int, featurizer, policy: nn.Module, env: dict
    ) -> float: ...
    def aggregate(self, episode_scores: list[float]) -> float: ...  # one evaluation's score
    def normalize(self, score: float) -> float: ...  # the reported number (DMC: /1000 x 100)


@dataclass
class RunResult:
    """One BC run (one task, one encoder, one seed)."""

    suite: str
    task: str
    encoder: str
    seed: int
    budget: str
    curve: list[tuple[int, float]]  # (epoch or step, score)
    peak: float
    normalized_peak: float
    seconds: float
    feature_frames_encoded: int
    rollout_frames_encoded: int
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def training_data(
    suite: Suite, task: str, featurizer, demos: DemoSet, cache: Path | None
) -> tuple[np.ndarray, np.ndarray]:
    """Policy inputs (N, I) and target actions (N, A) of all demos, features from the cache."""
    act_dim = suite.action_dim(task)
    actions = []
    for ref in demos.refs:  # checked before any encoding, so a wrong folder fails in seconds
        a = ref.read("actions")["actions"].astype(np.float32)  # (T, A)
        if a.ndim != 2 or a.shape[1] != act_dim:
            raise DataError(
                f"{ref.source}: actions have shape {a.shape}, {task} takes {act_dim} values per "
                "step; these demos belong to another task"
            )
        actions.append(a)
    feats = demo_features(featurizer, demos.refs, cache)
    xs = []
    for f, a, ref in zip(feats, actions, demos.refs):
        if len(a) != len(f):
            raise DataError(
                f"{ref.source}: {len(f)} features but {len(a)} actions; delete its cache entry"
            )
        xs.append(suite.policy_inputs(f, ref))
    return np.concatenate(xs), np.concatenate(actions)


_WORKER: dict = {}


def _init_worker(spec: str, threads: int) -> None:
    torch.set_num_threads(threads)
    _WORKER["featurizer"] = load_featurizer(spec)


def _episode_job(job: tuple) -> tuple[float, int]:
    """Worker: one rollout with a rebuilt policy; returns (score, frames encoded)."""
    suite, task, seed, policy_spec, state, env = job
    featurizer = _WORKER["featurizer"]
    policy = build_policy(policy_spec)
    policy.load_state_dict(state)
    before = featurizer.frames_encoded
    score = suite.run_episode(task, seed, featurizer, policy.eval(), env)
    return score, featurizer.frames_encoded - before


class Evaluator:
    """Online evaluation for one encoder; rollouts in `workers` spawned processes (0 = here).

    The pool starts at the first evaluation and lives as long as the Evaluator, so workers load
    the encoder once for all the tasks and seeds of a command.
    """

    def __init__(self, suite: Suite, featurizer, workers: int) -> None:
        self.suite, self.featurizer, self.workers = suite, featurizer, workers
        self.pool = None
        self.frames_encoded = 0  # online frames through the encoder, all evaluations

    def evaluate(
        self, task: str, env: dict, policy: nn.Module, spec: PolicySpec, seeds: list[int]
    ) -> list[float]:
        """One score per seed (episode return or success)."""
        state = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
        jobs = [(self.suite, task, s, spec, state, env) for s in seeds]
        if self.workers <= 0:
            _WORKER["featurizer"] = self.featurizer
            results = [_episode_job(j) for j in jobs]
        else:
            if self.pool is None:
                self.pool = mp.get_context("spawn").Pool(
                    self.workers, _init_worker, (self.featurizer.spec, 1)
                )
            results = self.pool.map(_episode_job, jobs)
        self.frames_encoded += sum(n for _, n in results)
        return [s for s, _ in results]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def train_and_evaluate(
    x: np.ndarray,
    y: np.ndarray,
    spec: PolicySpec,
    schedule: Schedule,
    seed: int,
    evaluate,
    log=print,
) -> list[tuple[int, float]]:
    """Train a BN-MLP on (x (N, I), y (N, A)); call evaluate(policy) at the schedule's points."""
    if len(x) < 2:
        raise DataError(f"only {len(x)} training samples; BatchNorm needs at least 2")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = build_policy(spec)
    opt = torch.optim.Adam(policy.parameters(), lr=schedule.lr)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)  # (N, I), (N, A)
    points, curve = set(schedule.eval_points()), []
    t0 = time.time()
    for unit in range(1, schedule.total + 1):
        policy.train()
        if schedule.unit == "epoch":
            batches = torch.randperm(len(xt), generator=gen).split(schedule.batch_size)
            batches = [b for b in batches if len(b) > 1]  # BatchNorm cannot train on one sample
        else:
            batches = [torch.randint(len(xt), (schedule.batch_size,), generator=gen)]
        for idx in batches:
            loss = nn.functional.mse_loss(policy(xt[idx]), yt[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        if unit in points:
            policy.eval()
            score = evaluate(policy)
            curve.append((unit, score))
            rate = unit / (time.time() - t0)
            log(
                f"  {schedule.unit} {unit}/{schedule.total}  loss {loss.item():.4f}  score "
                f"{score:.1f}  "
                f"({rate:.2f} {schedule.unit}s/s incl. evaluation, ETA "
                f"{(schedule.total - unit) / rate / 60:.1f} min)"
            )
    return curve


def run_bc(
    suite: Suite,
    task: str,
    featurizer,
    demos: DemoSet,
    budget: Budget,
    seed: int,
    cache: Path | None,
    evaluator: Evaluator,
    log=print,
) -> RunResult:
    """One full BC run; see the module docstring. `evaluator` must hold the same featurizer."""
    t0 = time.time()
    online_before = evaluator.frames_encoded
    encoded_before = featurizer.frames_encoded
    x, y = training_data(suite, task, featurizer, demos, cache)
    feature_frames = featurizer.frames_encoded - encoded_before
    spec = suite.policy_spec(x.shape[1], y.shape[1])
    evals = iter(range(len(budget.schedule.eval_points())))

    def evaluate(policy: nn.Module) -> float:
        seeds = suite.eval_seeds(seed, next(evals), budget.rollouts)
        return suite.aggregate(evaluator.evaluate(task, demos.env, policy, spec, seeds))

    curve = train_and_evaluate(x, y, spec, budget.schedule, seed, evaluate, log)
    best = peak([s for _, s in curve])
    return RunResult(
        suite.name,
        task,
        featurizer.name,
        seed,
        budget.name,
        curve,
        best,
        suite.normalize(best),
        time.time() - t0,
        feature_frames,
        evaluator.frames_encoded - online_before,
        {
            "samples": int(len(x)),
            "input_dim": int(x.shape[1]),
            "demos": len(demos.refs),
            "demo_source": demos.source,
            "expert_return": demos.expert_return,
            "env": demos.env,
            "schedule": asdict(budget.schedule),
            "rollouts": budget.rollouts,
        },
    )


def run_once(
    suite: Suite,
    task: str,
    spec: str,
    demos: DemoSet,
    budget: Budget,
    seed: int,
    cache: Path | None,
    workers: int,
    log=print,
) -> RunResult:
    """One BC run with its own featurizer and rollout pool (benchmarks, scripts); `crobo eval bc`
    keeps one pool per encoder across runs instead."""
    featurizer = load_featurizer(spec)
    with Evaluator(suite, featurizer, workers) as evaluator:
        return run_bc(suite, task, featurizer, demos, budget, seed, cache, evaluator, log)
