"""`crobo demos kitchen`: record expert demonstrations in Franka Kitchen, or score the expert
(reading them: `kitchen_files`).

    crobo demos kitchen micro_open --camera left_cap2 --episodes 25 --out demos/micro_left
    crobo demos kitchen light_on --camera right_cap2 --episodes 2 --out /tmp/d --size 64
    crobo demos kitchen ldoor_open --score --seeds 1000-1049  # {"task", "episodes", "success"}

Each task's expert is `crobo.envs.kitchen.experts.make_expert` (scripted, or planned on the
simulator's state for the left door and the microwave). Planned episodes are kept in a plan
cache (`--plan-cache`, default ~/.cache/crobo/kitchen-plans), so the second camera, a resumed
call and a re-score replay them instead of planning again.

Only successful expert episodes are kept: seeds are tried in order from `--seed`, a failed
one is listed under `rejected_seeds` in the index and the next seed is drawn. A folder can
be extended or finished after a kill: finished episode files are kept (each is written to a
temp file and renamed, so no half file is left) and the index records the next seed to try.

Folder layout (the open format shared with `crobo demos dmc`):

    index.json           {"format": "crobo-demos", "version": 1, "suite": "kitchen",
                          "task", "camera", "settings": {...}, "crobo_version", "expert",
                          "kept", "episodes": [{"file": "episode_000003.npz", "seed": 3,
                          "success": true, "solved_steps": 12}],
                          "rejected_seeds": [...], "next_seed": 26}
    episode_<seed>.npz   frames (T, H, W, 3) uint8, the view before action t
                         proprio (T, 9) float32, the 9 robot joint positions before action t
                         actions (T, 9) float32, in [-1, 1]
                         solved (T,) bool, the task's solved test after action t
                         states (T, 21) float32, robot + object joint positions + desk
                         shift (privileged)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from crobo import __version__
from crobo.errors import ConfigError, CroboError, DataError
from crobo.evaluation.bc.demos import (
    FORMAT,
    INDEX,
    Episode,
    read_index,
    save_episode,
    write_index,
)

VERSION = 1
NO_SUCCESS_LIMIT = 20  # give up at once when this many seeds in a row fail before any success


# ---- recording --------------------------------------------------------------------------


def record_episode(env, expert, seed: int) -> Episode:
    """Run the expert for one episode from `seed`; frames[t] is the view before actions[t]."""
    env.reset(seed=seed)
    expert.reset()
    frames, proprio, actions, solved, states = [], [], [], [], []
    for _ in range(env.horizon):
        frames.append(env.render())
        proprio.append(env.proprio)
        states.append(env.state())
        action = expert.act()
        actions.append(action)
        solved.append(env.step(action).solved)
    return Episode(
        np.stack(frames),
        np.asarray(actions, np.float32),
        states=np.asarray(states, np.float32),
        proprio=np.asarray(proprio, np.float32),
        solved=np.asarray(solved, bool),
        source=f"seed {seed}",
        seed=seed,
        success=env.success,
    )


def record(
    task: str,
    camera: str,
    episodes: int,
    out: Path,
    seed: int = 0,
    size: int = 256,
    max_attempts: int | None = None,
    progress: bool = True,
    cache=None,
) -> dict:
    """Record `episodes` successful expert demonstrations into `out` (resumable); return the index.

    Raises:
        ConfigError: the folder holds demos recorded with other settings.
        CroboError: the expert failed too often (the index keeps what was recorded).
    """
    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.experts import expert_name, make_expert

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = kitchen_settings(size, seed)
    if (out / INDEX).exists():
        index = read_index(out)
        mine = {"suite": "kitchen", "task": task, "camera": camera, "settings": settings}
        theirs = {k: index.get(k) for k in mine}
        if theirs != mine:
            raise ConfigError(
                f"{out} holds demos recorded as {theirs}, not {mine}; "
                "use another --out folder or the same settings"
            )
        index["episodes"] = [e for e in index["episodes"] if (out / e["file"]).is_file()]
    else:
        index = {
            "format": FORMAT,
            "version": VERSION,
            "suite": "kitchen",
            "task": task,
            "camera": camera,
            "settings": settings,
            "crobo_version": __version__,
            "expert": None,
            "kept": "successful expert episodes only; failed seeds are in rejected_seeds",
            "episodes": [],
            "rejected_seeds": [],
            "next_seed": seed,
        }
    env = make(task, seed=seed, camera=camera, size=size)
    env.reset(seed=int(index["next_seed"]))
    expert = make_expert(env, cache)
    index["expert"] = expert_name(expert)
    needed = episodes - len(index["episodes"])
    budget = max_attempts if max_attempts is not None else 10 * max(needed, 0) + 10
    bar = tqdm(
        total=episodes,
        initial=min(len(index["episodes"]), episodes),
        unit="demo",
        desc=f"{task} {camera}",
        disable=not progress,
    )
    try:
        while len(index["episodes"]) < episodes:
            if budget <= 0:
                write_index(out, index)
                raise DataError(
                    f"the {task} expert failed too often: {len(index['episodes'])} of {episodes} "
                    "demos "
                    f"after {len(index['rejected_seeds'])} rejected seeds; what was recorded is "
                    f"kept in {out}"
                )
            if not index["episodes"] and len(index["rejected_seeds"]) >= NO_SUCCESS_LIMIT:
                write_index(out, index)
                raise DataError(
                    f"the {task} expert failed on all of the first {len(index['rejected_seeds'])} "
                    "seeds, so no "
                    "demonstrations can be recorded (docs/kitchen.md lists each expert's "
                    "measured success); "
                    f"the index in {out} keeps the rejected seeds"
                )
            budget -= 1
            s = int(index["next_seed"])
            episode = record_episode(env, expert, s)
            planned = getattr(expert, "result", None)  # a planned expert's own outcome
            if planned is not None and planned.success != episode.success:
                write_index(out, index)
                outcome = "succeeded" if planned.success else "failed"
                raise CroboError(
                    f"{task} seed {s}: the planned episode {outcome} but its replay here did not; "
                    "the simulation is not "
                    "deterministic on this machine (delete the seed's plan from the plan cache "
                    "and report it)"
                )
            index["next_seed"] = s + 1
            if episode.success:
                name = f"episode_{s:06d}.npz"
                save_episode(out / name, episode)
                index["episodes"].append(
                    {
                        "file": name,
                        "seed": s,
                        "success": True,
                        "solved_steps": int(episode.solved.sum()),
                        "steps": len(episode.actions),
                    }
                )
                bar.update(1)
            else:
                index["rejected_seeds"].append(s)
            bar.set_postfix(seed=s, rejected=len(index["rejected_seeds"]))
            write_index(out, index)
    finally:
        bar.close()
        env.close()
    write_index(out, index)
    return index


def kitchen_settings(size: int, seed: int) -> dict:
    """What a kitchen demo folder's frames and actions depend on (checked when resuming and when
    the BC suite opens the folder)."""
    from crobo.envs.kitchen.env import ENV_VERSION, FRAME_SKIP, HORIZON
    from crobo.envs.kitchen.r3m import ACTION_SCALE

    return {
        "size": size,
        "horizon": HORIZON,
        "frame_skip": FRAME_SKIP,
        "seed": seed,
        "action_scale": round(ACTION_SCALE, 6),
        "env": ENV_VERSION,
    }


def score(task: str, seeds: range, cache=None, log=None) -> dict:
    """Run the task's expert on `seeds` without rendering or writing demonstrations; returns
    {"task", "episodes", "success", ...}. `log` gets a progress line per episode."""
    import time

    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.experts import expert_name, make_expert

    env = make(task, seed=seeds[0], size=16)
    expert, wins, start = None, 0, time.time()
    for done, s in enumerate(seeds, 1):
        env.reset(seed=s)
        if expert is None:
            expert = make_expert(env, cache)  # prepares for this episode
        else:
            expert.reset()
        for _ in range(env.horizon):
            env.step(expert.act())
        wins += env.success
        if log is not None:
            per = (time.time() - start) / done
            log(
                f"{task} seed {s}: {'success' if env.success else 'failure'} "
                f"({wins}/{done}; {per:.1f} s/episode, "
                f"ETA {per * (len(seeds) - done) / 60:.1f} min)"
            )
    env.close()
    return {
        "task": task,
        "episodes": len(seeds),
        "success": wins,
        "seeds": f"{seeds[0]}-{seeds[-1]}",
        "expert": expert_name(expert),
    }


def parse_seeds(text: str) -> range:
    """'A-B' (inclusive) or 'A' -> a range of seeds; anything else is a ConfigError."""
    first, _, last = text.partition("-")
    try:
        lo, hi = int(first), int(last or first)
    except ValueError:
        raise ConfigError(
            f"--seeds must be A-B (e.g. 1000-1049) or one seed, got {text!r}"
        ) from None
    if lo < 0 or hi < lo:
        raise ConfigError(f"--seeds {text!r}: need 0 <= A <= B")
    return range(lo, hi + 1)


# ---- command ----------------------------------------------------------------------------


def main(argv: list[str]) -> int:
    from crobo.envs.kitchen import CAMERAS, TASKS, get_task
    from crobo.envs.kitchen.model import check_camera

    p = argparse.ArgumentParser(
        prog="crobo demos kitchen",
        description="Record expert demonstrations in Franka Kitchen, or score the expert.",
    )
    p.add_argument("task", help=", ".join(TASKS))
    p.add_argument("--camera", default="left_cap2", help=", ".join(CAMERAS))
    p.add_argument("--episodes", type=int, default=25)
    p.add_argument("--out", type=Path, default=None, help="demo folder (not with --score)")
    p.add_argument(
        "--seed", type=int, default=0, help="first seed to try; later seeds follow in order"
    )
    p.add_argument("--size", type=int, default=256, help="rendered frame size in pixels (square)")
    p.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        help="expert episodes to try in this call before giving up (default 10 per missing demo + "
        "10)",
    )
    p.add_argument(
        "--score",
        action="store_true",
        help="only run the expert on --seeds and print its success as JSON (writes no demos)",
    )
    p.add_argument("--seeds", default=None, help="with --score: seeds A-B (inclusive)")
    p.add_argument(
        "--plan-cache",
        type=Path,
        default=None,
        help="where planned episodes are kept (default ~/.cache/crobo/kitchen-plans)",
    )
    p.add_argument("--no-plan-cache", action="store_true", help="plan every episode afresh")
    args = p.parse_args(argv)
    get_task(args.task)
    check_camera(args.camera)
    cache = None
    if not args.no_plan_cache:
        from crobo.envs.kitchen.plan_cache import PlanCache, default_root

        cache = PlanCache(args.plan_cache or default_root())
    if args.score:
        if args.seeds is None or args.out is not None:
            raise ConfigError("--score takes --seeds A-B and no --out (it writes no demos)")
        result = score(args.task, parse_seeds(args.seeds), cache, log=_stderr)
        print(json.dumps(result))
        return 0
    if args.out is None or args.seeds is not None:
        raise ConfigError(
            "recording takes --out DIR (and --seed for the first seed); --seeds is for --score"
        )
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    if args.size < 8:
        raise ConfigError(f"--size must be >= 8 pixels, got {args.size}")
    index = record(
        args.task,
        args.camera,
        args.episodes,
        args.out,
        args.seed,
        args.size,
        args.max_attempts,
        cache=cache,
    )
    print(
        f"{len(index['episodes'])} successful {args.task} demos from {args.camera} in {args.out} "
        f"({len(index['rejected_seeds'])} failed expert seeds skipped)"
    )
    return 0


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


__all__ = ["record", "record_episode", "score", "kitchen_settings", "main"]
