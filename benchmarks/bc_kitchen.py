"""Cost and bounds of one quick-budget BC run in Franka Kitchen.

    MUJOCO_GL=egl PYTHONPATH=src nice -n 19 python benchmarks/bc_kitchen.py --task sdoor_open \
        --encoder random:tiny --rollouts 10
    # closer to the paper budget (25 demos, 20,000 steps)
    ... --demos 25 --steps 5000 --eval-every 1000

Prints:
  - rendered frames/s from the run's camera at the run's size (the simulation included);
  - demo recording: successful expert demos kept and seeds rejected (the expert's success rate
    while recording), and the time it took (skipped when --work already holds them);
  - wall time and encoder forward passes of one quick-budget run (first seed): demo frames
    (encoded once, cached) and online rollout frames;
  - success of the scripted expert on the very rollout seeds BC is evaluated on, beside BC from
    ground-truth state (the ceiling: robot + object joint positions) and BC from the given
    encoder (a random ViT is the floor), each as the peak over the run's evaluations.
Demos are recorded into --work and kept between runs; nothing here is timed in tests.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from crobo.evaluation.bc.core import run_once
from crobo.evaluation.bc.kitchen import KitchenSuite
from crobo.evaluation.bc.kitchen_demos import record


def quiet(line: str) -> None:
    """Drop the per-evaluation log lines."""


def render_rate(task: str, camera: str, size: int, frames: int) -> float:
    """Frames/s of step + render from one camera (the loop a rollout runs)."""
    from crobo.envs.kitchen import make

    with make(task, seed=0, camera=camera, size=size) as env:
        env.reset(seed=0)
        env.render()  # the GL context is made on the first call
        start = time.perf_counter()
        for _ in range(frames):
            if env.t >= env.horizon:
                env.reset()
            env.step(np.zeros(9))
            env.render()
        return frames / (time.perf_counter() - start)


def expert_success(task: str, seeds: list[int]) -> float:
    """The task expert's success (%) on the given episode seeds (planned experts plan each)."""
    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.experts import run_episode

    with make(task, seed=seeds[0], size=16) as env:
        return 100.0 * float(np.mean([run_episode(env, s) for s in seeds]))


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="sdoor_open")
    p.add_argument("--camera", default="left_cap2")
    p.add_argument(
        "--encoder",
        default="random:tiny",
        help="encoder spec for the measured run (floor: random:<size>)",
    )
    p.add_argument("--demos", type=int, default=None, help="demos (default: the quick budget's)")
    p.add_argument(
        "--rollouts",
        type=int,
        default=None,
        help="rollouts per evaluation (default: the quick budget's)",
    )
    p.add_argument(
        "--steps", type=int, default=None, help="training steps (default: the quick budget's)"
    )
    p.add_argument("--eval-every", type=int, default=None, help="steps between evaluations")
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--render-frames", type=int, default=200)
    p.add_argument("--work", type=Path, default=Path("runs/bench_bc_kitchen"))
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    suite = KitchenSuite()
    budget = suite.budget("quick")
    schedule = dataclasses.replace(
        budget.schedule,
        total=args.steps or budget.schedule.total,
        eval_every=args.eval_every or budget.schedule.eval_every,
    )
    budget = dataclasses.replace(
        budget,
        demos=args.demos or budget.demos,
        rollouts=args.rollouts or budget.rollouts,
        schedule=schedule,
    )
    sched = budget.schedule
    fps = render_rate(args.task, args.camera, args.size, args.render_frames)
    print(f"rendering: {fps:.1f} frames/s ({args.camera}, {args.size}x{args.size}, step + render)")

    demo_dir = args.work / f"{args.task}_{args.camera}_{args.size}px"
    t0 = time.time()
    index = record(args.task, args.camera, budget.demos, demo_dir, size=args.size, progress=False)
    kept, rejected = len(index["episodes"]), len(index["rejected_seeds"])
    print(
        f"demos: {kept} kept, {rejected} expert seeds rejected while recording "
        f"({100 * kept / (kept + rejected):.0f}% expert success), {time.time() - t0:.0f} s incl. "
        "any recording"
    )

    demos = suite.open_demos(args.task, demo_dir, budget.demos, args.camera)
    cache = args.work / "features"
    print(
        f"budget (quick, with the overrides given): {budget.demos} demos, {sched.total} steps of "
        f"batch {sched.batch_size} "
        f"(eval every {sched.eval_every}), {budget.rollouts} rollouts per evaluation, seed "
        f"{budget.seeds[0]}, "
        f"{args.workers} rollout workers"
    )

    result = run_once(
        suite,
        args.task,
        args.encoder,
        demos,
        budget,
        budget.seeds[0],
        cache,
        args.workers,
        log=quiet,
    )
    seconds = result.seconds
    print(
        f"{args.encoder}: {seconds:.0f} s wall, encoder frames {result.feature_frames_encoded:,} "
        "demo (once) + "
        f"{result.rollout_frames_encoded:,} rollout"
    )
    ceiling = run_once(
        suite, args.task, "state", demos, budget, budget.seeds[0], cache, args.workers, log=quiet
    )
    print(f"state: {ceiling.seconds:.0f} s wall")

    seeds = sorted(
        {
            s
            for i in range(len(sched.eval_points()))
            for s in suite.eval_seeds(budget.seeds[0], i, budget.rollouts)
        }
    )
    expert = expert_success(args.task, seeds)
    print(
        f"\n{args.task} from {args.camera}, success % (BC: peak over {len(sched.eval_points())} "
        "evaluations "
        f"of {budget.rollouts} rollouts)"
    )
    print(f"{'policy':<30}{'success %':>10}   curve")
    print(f"{'scripted expert (same seeds)':<30}{expert:>10.1f}   {len(seeds)} episodes")
    for name, r in (("BC from ground-truth state", ceiling), (f"BC from {args.encoder}", result)):
        print(f"{name:<30}{r.peak:>10.1f}   {[(step, round(s)) for step, s in r.curve]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
