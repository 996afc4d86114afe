"""What the loader's worker start method costs: fork against forkserver and spawn.

Builds the training loop's dataset and batch sampler for a preset (default `crobo_cpu`) on a
data folder, then for each start method, in rounds so the methods alternate on one machine:
  start   seconds from creating the DataLoader to its first batch (worker start-up included)
  steady  batches per second over the next --batches batches
A run starts its workers once (persistent_workers=False, one epoch per run), so `start` is
paid once per `crobo pretrain`. crobo's loop spawns (data.worker_start, default spawn): a forked
worker inherits the parent's held locks, a forkserver's workers outlive a killed run.

    PYTHONPATH=src python benchmarks/loader_start.py --data data/clevr_pre/videos \
        [--config crobo_cpu] [--workers 1] [--batches 40] [--rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch.utils.data import DataLoader

from crobo.config import load_config
from crobo.data.sampler import MicroBatchSampler
from crobo.data.sources import build_source
from crobo.training.loop import pretrain_dataset
from crobo.training.plan import make_plan

METHODS = ("fork", "forkserver", "spawn")


def measure(dataset, plan, workers: int, method: str, batches: int) -> tuple[float, float]:
    """(seconds to the first batch, batches/s after it) for one fresh loader."""
    sampler = MicroBatchSampler(plan.batch, 0, 0, 0, plan.total_steps)
    start = time.perf_counter()
    loader = DataLoader(
        dataset,
        batch_sampler=sampler,
        num_workers=workers,
        prefetch_factor=4,
        multiprocessing_context=method,
    )
    it = iter(loader)
    next(it)
    first = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(batches):
        next(it)
    rate = batches / (time.perf_counter() - start)
    del it, loader
    return first, rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a video folder (e.g. crobo data clevr --out)")
    ap.add_argument("--config", default="crobo_cpu")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--batches", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()

    torch.set_num_threads(1)
    cfg = load_config(args.config, [f"data.path={args.data}"])
    dataset = pretrain_dataset(cfg, build_source(cfg.data))
    plan = make_plan(cfg, len(dataset), 1)
    print(
        f"{args.config} on {args.data}: {len(dataset)} clips, "
        f"{plan.batch.clips_per_micro} clips per batch, {args.workers} worker(s), "
        f"{args.batches} batches after the first, {args.rounds} rounds"
    )
    results: dict[str, list[tuple[float, float]]] = {m: [] for m in METHODS}
    for r in range(args.rounds):
        for method in METHODS:
            first, rate = measure(dataset, plan, args.workers, method, args.batches)
            results[method].append((first, rate))
            print(f"  round {r + 1} {method:<10} start {first:6.2f} s  steady {rate:6.2f} batch/s")
    print(f"\n{'method':<10} | {'start s (median)':>16} | {'batch/s (median)':>16} | vs fork")
    fork_rate = statistics.median(x[1] for x in results["fork"])
    for method in METHODS:
        first = statistics.median(x[0] for x in results[method])
        rate = statistics.median(x[1] for x in results[method])
        print(f"{method:<10} | {first:16.2f} | {rate:16.2f} | {rate / fork_rate:6.2f}x")


if __name__ == "__main__":
    main()
