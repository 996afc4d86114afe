"""`crobo demos dmc`: record expert demonstrations on a DMC task; read them (and CortexBench's).

    crobo demos dmc walker/stand --episodes 100 --out demos/walker_stand --workers 2
    crobo demos dmc reacher/easy --episodes 3 --out /tmp/d --size 64 --max-steps 50

Episode i is rolled out from seed `--seed + i`, so a folder can be extended or finished after a
kill: finished `episode_XXXX.npz` files are kept (each is written to a temp file and renamed),
and only missing ones are recorded. Settings (size, action repeat, horizon) and the expert (a
learned one is named with its weights' digest) must match the folder's index, so one folder
never mixes renders of different sizes or the demos of two experts. A task whose expert weights
are missing is refused before anything is written, with the command that trains its expert.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from crobo.envs.dmc import DEFAULT_ACTION_REPEAT, TASKS
from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.demos import (
    FORMAT,
    INDEX,
    DemoRef,
    Episode,
    NpzDemo,
    file_digest,
    open_folder,
    read_index,
    save_episode,
    write_index,
)
from crobo.evaluation.bc.pickles import load_paths


def record_episode(
    task: str, seed: int, size: int, action_repeat: int, max_steps: int | None
) -> tuple[Episode, float]:
    """Roll out the task's expert once; frames[t] is the view before actions[t]."""
    from crobo.envs.dmc import DMCEnv
    from crobo.envs.dmc_experts import load_expert

    expert = load_expert(task)
    frames, actions, rewards, states, physics = [], [], [], [], []
    with DMCEnv(task, size=size, action_repeat=action_repeat, seed=seed) as env:
        step = env.reset(seed=seed)
        horizon = env.max_steps if max_steps is None else min(max_steps, env.max_steps)
        for _ in range(horizon):
            action = expert.act(env, step.state)
            frames.append(step.frame)
            states.append(step.state)
            physics.append(env.physics_state())
            step = env.step(action)
            actions.append(action)
            rewards.append(step.reward)
            if step.last:
                break
    episode = Episode(
        np.stack(frames),
        np.stack(actions).astype(np.float32),
        np.asarray(rewards, np.float32),
        np.stack(states).astype(np.float32),
        np.stack(physics),
    )
    return episode, float(np.sum(rewards))


def _record_job(job: tuple) -> dict:
    """Worker: record one episode to its file and return its index entry."""
    task, index, seed, size, action_repeat, max_steps, out = job
    episode, total = record_episode(task, seed, size, action_repeat, max_steps)
    name = f"episode_{index:04d}.npz"
    save_episode(Path(out) / name, episode)
    return {"file": name, "seed": seed, "return": total, "steps": int(len(episode.actions))}


def record(
    task: str,
    episodes: int,
    out: Path,
    size: int = 256,
    action_repeat: int = DEFAULT_ACTION_REPEAT,
    seed: int = 0,
    workers: int = 1,
    max_steps: int | None = None,
) -> dict:
    """Record missing episodes into `out` (parallel processes) and write the index; returns it."""
    from crobo.envs.dmc import get_task
    from crobo.envs.dmc_experts import load_expert

    get_task(task)
    expert = load_expert(task).name  # weights missing: fail before any work
    settings = {
        "size": size,
        "action_repeat": action_repeat,
        "seed": seed,
        "max_steps": max_steps,
        "camera": 0,
    }
    out.mkdir(parents=True, exist_ok=True)
    done: dict[int, dict] = {}
    if (out / INDEX).is_file():
        old = read_index(out)
        if old.get("task") != task or old.get("settings") != settings:
            raise ConfigError(
                f"{out} already holds demos of {old.get('task')} with settings "
                f"{old.get('settings')}; "
                f"asked for {task} with {settings}. Use another --out folder."
            )
        if old["episodes"] and old.get("expert") != expert:
            raise ConfigError(
                f"{out} holds {len(old['episodes'])} demos of {task} recorded by expert "
                f"{old.get('expert')}, and the expert loaded now is {expert} (its weights "
                f"changed): adding to them would mix two experts' demos. Use another --out "
                f"folder; the demos there are kept."
            )
        done = {int(e["file"][8:12]): e for e in old["episodes"] if (out / e["file"]).is_file()}
    todo = [
        (task, i, seed + i, size, action_repeat, max_steps, str(out))
        for i in range(episodes)
        if i not in done
    ]
    bar = tqdm(total=episodes, initial=episodes - len(todo), desc=f"demos {task}", unit="ep")
    if workers <= 1:
        results = map(_record_job, todo)
    else:
        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_record_job, todo)
    try:
        for entry in results:
            done[int(entry["file"][8:12])] = entry
            # after every episode: a SIGTERM skips the `finally` below, and an episode file the
            # index does not list is recorded again on resume
            write_index(out, _index(task, settings, expert, done))
            bar.set_postfix(last_return=f"{entry['return']:.0f}")
            bar.update()
    finally:
        bar.close()
        if workers > 1:
            pool.terminate()
        index = _index(task, settings, expert, done)
        write_index(out, index)  # also after an exception or Ctrl-C: what finished is listed
    return index


def _index(task: str, settings: dict, expert: str, done: dict[int, dict]) -> dict:
    """The folder's index.json for the finished episodes `done` ({episode number: entry}),
    recorded by the expert named `expert`."""
    entries = [done[i] for i in sorted(done)]
    return {
        "format": FORMAT,
        "version": 1,
        "suite": "dmc",
        "task": task,
        "settings": settings,
        "expert": expert,
        "episodes": entries,
        "mean_return": float(np.mean([e["return"] for e in entries])) if entries else None,
    }


@dataclass
class PickleDemo:
    """One path of a CortexBench demo pickle (`dmc_<domain>_<task>-v1.pickle`)."""

    path: Path
    position: int
    key: str
    source: str
    _paths: list | None = None

    def _item(self) -> dict:
        paths = self._paths if self._paths is not None else read_pickle(self.path)
        return paths[self.position]

    def read(self, *names: str) -> dict[str, np.ndarray]:
        """Arrays under crobo's names: frames (images), actions, rewards, physics
        (internal_state)."""
        episode = self.load()
        arrays = episode.arrays()
        missing = [n for n in names if n not in arrays]
        if missing:
            raise DataError(
                f"{self.source} has no {missing} (CortexBench paths hold images, actions, rewards)"
            )
        return {k: arrays[k] for k in (names or arrays)}

    def load(self) -> Episode:
        item = self._item()
        try:
            frames = np.asarray(item["images"], dtype=np.uint8)
            actions = np.asarray(item["actions"], dtype=np.float32)
            rewards = np.asarray(item["rewards"], dtype=np.float32) if "rewards" in item else None
            physics = item.get("env_infos", {}).get("internal_state")
        except (KeyError, TypeError, AttributeError) as err:
            raise DataError(f"{self.source}: a path needs 'images' and 'actions' ({err})") from err
        return Episode(
            frames,
            actions,
            rewards,
            physics=None if physics is None else np.asarray(physics),
            source=self.source,
        )


def read_pickle(path: Path) -> list:
    """The list of paths in a CortexBench pickle (read with `pickles.load_paths`: only arrays
    and plain containers, so the file cannot run code)."""
    return load_paths(path, "demonstration pickle", "CortexBench")


def load_demos(path: Path, count: int | None = None) -> list[DemoRef]:
    """Demos from a crobo folder (index.json + npz) or a CortexBench `.pickle`; first `count`."""
    path = Path(path)
    if not path.exists():
        raise DataError(
            f"demonstrations not found at {path}; record them with `crobo demos dmc TASK --out "
            f"{path}`"
        )
    if path.is_dir():
        return list(open_folder(path, count)[1])
    if path.suffix in (".pickle", ".pkl"):
        paths = read_pickle(path)
        if count is not None and len(paths) < count:
            raise DataError(f"{path} holds {len(paths)} paths, {count} are needed")
        digest = file_digest(path)
        n = len(paths) if count is None else count
        return [PickleDemo(path, i, f"{digest}-{i}", f"{path}[{i}]", paths) for i in range(n)]
    raise DataError(f"{path} is neither a demo folder nor a .pickle file")


def cortexbench_name(task: str) -> str:
    """CortexBench's file name for a task: walker/stand -> dmc_walker_stand-v1.pickle."""
    domain, name = task.split("/")
    return f"dmc_{domain}_{name}-v1.pickle"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="crobo demos dmc", description="Record expert demonstrations on a DMC task."
    )
    p.add_argument("task", help=f"one of {', '.join(TASKS)}")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--size", type=int, default=256, help="rendered frame size in pixels (square)")
    p.add_argument(
        "--action-repeat",
        type=int,
        default=DEFAULT_ACTION_REPEAT,
        help=f"physics control steps per action (default {DEFAULT_ACTION_REPEAT}, CortexBench's)",
    )
    p.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="cap episode length (default: the task's 1,000 steps)",
    )
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    index = record(
        args.task,
        args.episodes,
        args.out,
        args.size,
        args.action_repeat,
        args.seed,
        args.workers,
        args.max_steps,
    )
    print(
        f"{len(index['episodes'])} episodes of {args.task} in {args.out} "
        f"(expert {index['expert']}, mean return {index['mean_return']:.1f}, action repeat "
        f"{args.action_repeat})"
    )
    return 0


__all__ = [
    "record",
    "load_demos",
    "read_pickle",
    "cortexbench_name",
    "NpzDemo",
    "PickleDemo",
    "main",
]
