"""Cost and bounds of one quick-budget BC run on reacher/easy.

    MUJOCO_GL=egl PYTHONPATH=src nice -n 19 python benchmarks/bc_dmc.py --encoder random:tiny \
        --episodes 10 --max-steps 200 --size 64

Prints:
  - wall time and encoder forward passes (frames) of one quick-budget run (first seed), split
    into demo frames (encoded once, cached) and online rollout frames;
  - the frames the reference harness would encode for the same run: it re-encodes the frames of
    every sample in every minibatch (epochs x samples x history frames), plus the same rollouts;
    the ratio of the two counts;
  - the expert's mean demo return beside BC from the expert's own state (ceiling, "state"
    encoder) and BC from the given encoder (a random ViT is the floor).
Demos are recorded into --work (kept between runs); nothing is timed in tests.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import torch

from crobo.envs.dmc import DEFAULT_ACTION_REPEAT
from crobo.evaluation.bc.core import run_once
from crobo.evaluation.bc.dmc import DMCSuite
from crobo.evaluation.bc.dmc_demos import record

TASK = "reacher/easy"


def quiet(line: str) -> None:
    """Drop the per-evaluation log lines."""


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--encoder",
        default="random:tiny",
        help="encoder spec for the measured run (floor: random:<size>)",
    )
    p.add_argument("--episodes", type=int, default=10, help="demos (the quick budget uses 10)")
    p.add_argument(
        "--max-steps", type=int, default=None, help="demo and rollout horizon (default: full 1,000)"
    )
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--action-repeat", type=int, default=DEFAULT_ACTION_REPEAT)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--work", type=Path, default=Path("runs/bench_bc_dmc"))
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    demo_dir = (
        args.work / f"demos_{args.size}px_{args.max_steps or 'full'}_repeat{args.action_repeat}"
    )
    t0 = time.time()
    index = record(
        TASK,
        args.episodes,
        demo_dir,
        size=args.size,
        action_repeat=args.action_repeat,
        max_steps=args.max_steps,
        workers=args.workers,
    )
    print(
        f"demos: {len(index['episodes'])} x {index['episodes'][0]['steps']} steps at {args.size} "
        "px "
        f"({time.time() - t0:.0f} s incl. any recording), expert mean return "
        f"{index['mean_return']:.1f}"
    )

    suite = DMCSuite()
    budget = dataclasses.replace(suite.budget("quick"), demos=args.episodes)
    demos = suite.open_demos(TASK, demo_dir, budget.demos)
    cache = args.work / "features"
    sched = budget.schedule
    print(
        f"quick budget: {budget.demos} demos, {sched.total} epochs (eval every "
        f"{sched.eval_every}), "
        f"{budget.rollouts} rollouts per evaluation, seed {budget.seeds[0]}, action repeat "
        f"{demos.env['action_repeat']}, "
        f"{args.workers} rollout workers"
    )

    result = run_once(
        suite, TASK, args.encoder, demos, budget, budget.seeds[0], cache, args.workers, log=quiet
    )
    seconds = result.seconds
    samples = result.extra["samples"]
    ours = result.feature_frames_encoded + result.rollout_frames_encoded
    reference = sched.total * samples * suite.history + result.rollout_frames_encoded
    print(
        f"{args.encoder}: {seconds:.0f} s wall, encoder frames {ours:,} "
        f"(demo {result.feature_frames_encoded:,} once + rollouts "
        f"{result.rollout_frames_encoded:,})"
    )
    print(
        f"reference harness (re-encodes {suite.history} frames per sample per minibatch): "
        f"{reference:,} frames "
        f"-> {reference / ours:.1f}x ours"
    )
    again = run_once(suite, TASK, args.encoder, demos, budget, 1, cache, args.workers, log=quiet)
    seconds_again = again.seconds
    print(
        f"second seed with a warm cache: {seconds_again:.0f} s wall, "
        f"{again.feature_frames_encoded} demo frames encoded"
    )

    ceiling = run_once(
        suite, TASK, "state", demos, budget, budget.seeds[0], cache, args.workers, log=quiet
    )
    print(f"\n{'policy':<28}{'mean return (peak)':>20}{'normalized':>12}")
    print(f"{'expert (demos)':<28}{index['mean_return']:>20.1f}{index['mean_return'] / 10:>12.1f}")
    print(f"{'BC from expert state':<28}{ceiling.peak:>20.1f}{ceiling.normalized_peak:>12.1f}")
    print(f"{'BC from ' + args.encoder:<28}{result.peak:>20.1f}{result.normalized_peak:>12.1f}")
    print(
        f"curves: state {[round(s, 1) for _, s in ceiling.curve]}, {args.encoder} "
        f"{[round(s, 1) for _, s in result.curve]}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
