"""Franka Kitchen figures: rendered frames/s per camera, simulation steps/s, the experts' success
rate per task (scripted with its first plan, scripted rehearsed, the task's own expert, which
plans for the doors) with episodes/s, and which desk shifts the redraw rule keeps.

    MUJOCO_GL=egl PYTHONPATH=src python benchmarks/kitchen_env.py --episodes 50
    MUJOCO_GL=egl PYTHONPATH=src python benchmarks/kitchen_env.py \
        --episodes 5 --tasks light_on,micro_open
    MUJOCO_GL=egl PYTHONPATH=src python benchmarks/kitchen_env.py \
        --episodes 50 --first-seed 50 --tasks micro_open
    MUJOCO_GL=egl PYTHONPATH=src python benchmarks/kitchen_env.py --desk-draws 1000
    MUJOCO_GL=egl PYTHONPATH=src python benchmarks/kitchen_env.py --ceiling ldoor_open \
        --episodes 20 --factor 10 --plan-cache runs/plans

`crobo demos kitchen TASK --score --seeds A-B` scores one expert (with a plan cache, resumable).

Episode seeds are first-seed .. first-seed + episodes - 1 (the reset randomisation: robot joint
noise + desk shift); seeds the experts' plans were not chosen on give an unbiased rate.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def render_rate(camera: str, size: int, frames: int) -> float:
    from crobo.envs.kitchen import make

    with make("micro_open", seed=0, camera=camera, size=size) as env:
        env.render()  # the GL context is made on the first call
        start = time.perf_counter()
        for i in range(frames):
            if i % 10 == 0:
                env.step(np.zeros(9))
            env.render()
        return frames / (time.perf_counter() - start)


def step_rate(steps: int) -> float:
    from crobo.envs.kitchen import make

    env = make("light_on", seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        if env.t >= env.horizon:
            env.reset()
        env.step(np.zeros(9))
    return steps / (time.perf_counter() - start)


def desk_draws(draws: int, seed: int = 0) -> None:
    """Which desk shifts R3M's redraw rule (`while ncon > 4`) accepts: `draws` shifts from
    U(-0.1, 0.1)^3 with robot joint noise, the start scene's contact count for each; prints the
    acceptance and the accepted shifts per axis."""
    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.env import DESK_SHIFT, N_ROBOT, ROBOT_NOISE
    from crobo.envs.kitchen.r3m import MAX_START_CONTACTS

    env = make("light_on", seed=0, size=16)
    rng = np.random.default_rng(seed)
    shifts = rng.uniform(-DESK_SHIFT, DESK_SHIFT, size=(draws, 3))
    contacts = np.array(
        [env.place(s, ROBOT_NOISE * (rng.random(N_ROBOT) - 0.5) * env.robot_span) for s in shifts]
    )
    kept = contacts <= MAX_START_CONTACTS
    print(
        f"desk redraw rule over {draws} draws (seed {seed}): {kept.sum()} accepted "
        f"({100 * kept.mean():.1f}%); contact counts {np.bincount(contacts).tolist()}"
    )
    for axis, name in enumerate("xyz"):
        acc = shifts[kept, axis]
        print(
            f"  accepted {name}: mean {acc.mean():+.3f}, min {acc.min():+.3f}, max "
            f"{acc.max():+.3f} (drawn mean {shifts[:, axis].mean():+.3f})"
        )
    edges = np.linspace(-DESK_SHIFT, DESK_SHIFT, 11)
    rates = [
        f"{kept[(shifts[:, 2] >= a) & (shifts[:, 2] < b)].mean():.2f}"
        for a, b in zip(edges[:-1], edges[1:])
    ]
    print(f"  acceptance by z in 10 bins from -0.1 to 0.1: {' '.join(rates)}")


def ceiling(task: str, seeds: range, factor: int, cache_root: str | None) -> None:
    """The share of episodes (desk shifts) on which the planner finds any solution with `factor`
    x its normal budget (passes), beside its rate with the normal budget. The first passes of the
    longer run repeat the normal run exactly (same seeded noise), so both are read off one run
    per seed; plans are kept in the plan cache (resumable)."""
    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.plan_cache import PlanCache
    from crobo.envs.kitchen.planner import PlannerConfig, plan_episode, scripted_actions

    normal = PlannerConfig()
    config = normal.times(factor)
    cache = PlanCache(cache_root) if cache_root else None
    env = make(task, seed=0, size=16)
    found = within_normal = 0
    start = time.time()
    for done, seed in enumerate(seeds, 1):
        result = cache.load(task, seed, normal) if cache else None
        if result is None or not result.success:
            result = cache.load(task, seed, config) if cache else None
            if result is None:
                result = plan_episode(env, seed, config, scripted_actions(env, seed))
                if cache:
                    cache.save(task, seed, config, result)
        within_normal += result.success and result.passes <= normal.passes
        found += result.success
        print(
            f"{task} seed {seed}: {'found' if result.success else 'none'} after {result.passes} "
            f"passes ({found}/{done} found, {within_normal} within {normal.passes}; "
            f"{(time.time() - start) / done:.0f} s/seed)",
            flush=True,
        )
    print(
        f"{task} ceiling, seeds {seeds[0]}-{seeds[-1]}: any solution with {factor}x the budget "
        f"({config.passes} passes, {config.budget():,} simulated steps) on {found}/{len(seeds)}; "
        f"with the normal budget ({normal.passes} passes) {within_normal}/{len(seeds)}"
    )


def expert_rate(task: str, episodes: int, kind: str, first_seed: int = 0) -> tuple[int, float]:
    """(successes, episodes/s) of an expert on seeds first_seed...: kind "first plan" (scripted,
    no rehearsal), "rehearsed" (scripted) or "expert" (the task's own: planned for the doors;
    planned every episode, no cache)."""
    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.experts import make_expert, run_episode
    from crobo.envs.kitchen.scripted import ScriptedExpert

    env = make(task, seed=0, size=16)
    expert = None
    wins = 0
    start = time.perf_counter()
    for seed in range(first_seed, first_seed + episodes):
        env.reset(seed=seed)
        if expert is None:
            if kind == "expert":
                expert = make_expert(env)
            else:
                expert = ScriptedExpert(env, rehearse=kind == "rehearsed")
        wins += run_episode(env, seed, expert)
    return wins, episodes / (time.perf_counter() - start)


def main() -> None:
    from crobo.envs.kitchen import CAMERAS, TASKS

    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument(
        "--kinds",
        default="first plan,rehearsed,expert",
        help="experts to measure: 'first plan', 'rehearsed' (scripted), 'expert' (the task's)",
    )
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--frames", type=int, default=200)
    p.add_argument(
        "--desk-draws", type=int, default=0, help="only measure the desk redraw rule (N draws)"
    )
    p.add_argument("--ceiling", default=None, help="only measure the planner's ceiling on TASK")
    p.add_argument("--factor", type=int, default=10, help="--ceiling: budget multiple")
    p.add_argument("--plan-cache", default=None, help="--ceiling: plan cache folder")
    args = p.parse_args()
    if args.desk_draws:
        desk_draws(args.desk_draws)
        return
    if args.ceiling:
        seeds = range(args.first_seed, args.first_seed + args.episodes)
        ceiling(args.ceiling, seeds, args.factor, args.plan_cache)
        return
    import os

    # Shared machines: the load says how much of the CPU this run had.
    print(
        f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; expert seeds "
        f"{args.first_seed}-{args.first_seed + args.episodes - 1}",
        flush=True,
    )
    for camera in CAMERAS:
        print(
            f"render {camera} {args.size}x{args.size}: "
            f"{render_rate(camera, args.size, args.frames):.1f} frames/s",
            flush=True,
        )
    print(
        f"simulation (frame skip 40, no render): {step_rate(500):.0f} control steps/s", flush=True
    )
    for task in args.tasks.split(","):
        for label in args.kinds.split(","):
            wins, rate = expert_rate(task, args.episodes, label, args.first_seed)
            print(
                f"expert {task:<11} {label:<10}: {wins}/{args.episodes} = "
                f"{100 * wins / args.episodes:.0f}% "
                f"success, {rate:.2f} episodes/s",
                flush=True,
            )


if __name__ == "__main__":
    main()
