"""`crobo demos kitchen`: record scripted-expert demonstrations in Franka Kitchen; read them
(and R3M's original demonstration pickles).

    crobo demos kitchen micro_open --camera left_cap2 --episodes 25 --out demos/micro_left
    crobo demos kitchen light_on --camera right_cap2 --episodes 2 --out /tmp/d --size 64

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
import pickle
from pathlib import Path

import numpy as np
from tqdm import tqdm

from crobo import __version__
from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.demos import (
    FORMAT,
    INDEX,
    Episode,
    NpzDemo,
    first_entries,
    read_index,
    save_episode,
    write_index,
)

VERSION = 1
R3M_FOLDER = "final_paths_multiview_rb_200"
N_PROPRIO = 9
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
) -> dict:
    """Record `episodes` successful expert demonstrations into `out` (resumable); return the index.

    Raises:
        ConfigError: the folder holds demos recorded with other settings.
        CroboError: the expert failed too often (the index keeps what was recorded).
    """
    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.experts import ScriptedExpert

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"size": size, "horizon": 50, "frame_skip": 40, "seed": seed}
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
            "expert": "crobo.envs.kitchen.experts.ScriptedExpert (rehearsed plans)",
            "kept": "successful expert episodes only; failed seeds are in rejected_seeds",
            "episodes": [],
            "rejected_seeds": [],
            "next_seed": seed,
        }
    env = make(task, seed=seed, camera=camera, size=size)
    expert = ScriptedExpert(env)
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


# ---- loading ----------------------------------------------------------------------------


def _load_npz(path: Path, entry: dict) -> Episode:
    """A crobo kitchen episode file with its index entry's seed and success flag."""
    episode = NpzDemo.open(path).load()
    if episode.proprio is None or episode.proprio.shape[1:] != (N_PROPRIO,):
        got = None if episode.proprio is None else episode.proprio.shape
        raise DataError(
            f"demonstration {path} needs proprio (T, {N_PROPRIO}), got {got}; record it with "
            "`crobo demos kitchen`"
        )
    episode.seed, episode.success = entry.get("seed"), entry.get("success")
    return episode


def r3m_pickle_path(root: Path, task: str, camera: str) -> Path:
    """Where R3M's demo release keeps a task's demos for a camera."""
    return Path(root) / R3M_FOLDER / camera / f"kitchen_{task}-v3.pickle"


def read_r3m_pickle(path: Path, count: int | None = None) -> list[Episode]:
    """Episodes from an R3M demo pickle: a list of dicts with `observations` (first 9 = the
    robot joint positions), `actions`, `rewards`, `images`. Only open files you trust:
    unpickling runs code."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            paths = pickle.load(f)
    except FileNotFoundError:
        raise DataError(f"R3M demonstration file {path} is missing") from None
    except (
        OSError,
        pickle.UnpicklingError,
        EOFError,
        AttributeError,
        ValueError,
        ImportError,
    ) as err:
        raise DataError(f"cannot read R3M demonstration pickle {path} ({err})") from err
    if not isinstance(paths, list) or not all(isinstance(p, dict) for p in paths):
        raise DataError(
            f"{path} should hold a list of path dicts (R3M layout), got {type(paths).__name__}"
        )
    if count is not None:
        if len(paths) < count:
            raise DataError(f"{path} holds {len(paths)} demonstrations, {count} are needed")
        paths = paths[:count]
    episodes = []
    for i, item in enumerate(paths):
        source = f"{path}[{i}]"
        try:
            obs = np.asarray(item["observations"], dtype=np.float32)
            episodes.append(
                Episode(
                    np.asarray(item["images"], dtype=np.uint8),
                    np.asarray(item["actions"], dtype=np.float32),
                    proprio=obs[:, :N_PROPRIO],
                    source=source,
                )
            )
        except (KeyError, TypeError, IndexError, ValueError) as err:
            raise DataError(
                f"{source}: an R3M path needs 'observations', 'actions' and 'images' ({err!r})"
            ) from err
    return episodes


def load_demos(
    path: Path, count: int | None = None, task: str | None = None, camera: str | None = None
) -> list[Episode]:
    """Demonstrations from a crobo demo folder, an R3M pickle file, or an R3M release root
    (then `task` and `camera` pick
    `<root>/final_paths_multiview_rb_200/<camera>/kitchen_<task>-v3.pickle`).
    `count` takes the first ones (R3M's protocol uses 25)."""
    path = Path(path)
    if path.is_file():
        return read_r3m_pickle(path, count)
    if (path / INDEX).exists():
        return [
            _load_npz(path / e["file"], e) for e in first_entries(read_index(path), path, count)
        ]
    if path.is_dir() and (path / R3M_FOLDER).is_dir():
        if task is None or camera is None:
            raise DataError(f"{path} is an R3M demo release: say which task and camera to read")
        return read_r3m_pickle(r3m_pickle_path(path, task, camera), count)
    raise DataError(
        f"no demonstrations at {path}: expected a crobo demo folder ({INDEX}), an R3M "
        f".pickle, or an R3M release root with {R3M_FOLDER}/"
    )


# ---- command ----------------------------------------------------------------------------


def main(argv: list[str]) -> int:
    from crobo.envs.kitchen import CAMERAS, TASKS, get_task
    from crobo.envs.kitchen.model import check_camera

    p = argparse.ArgumentParser(
        prog="crobo demos kitchen",
        description="Record scripted-expert demonstrations in Franka Kitchen.",
    )
    p.add_argument("task", help=", ".join(TASKS))
    p.add_argument("--camera", default="left_cap2", help=", ".join(CAMERAS))
    p.add_argument("--episodes", type=int, default=25)
    p.add_argument("--out", type=Path, required=True)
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
    args = p.parse_args(argv)
    get_task(args.task)
    check_camera(args.camera)
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    if args.size < 8:
        raise ConfigError(f"--size must be >= 8 pixels, got {args.size}")
    index = record(
        args.task, args.camera, args.episodes, args.out, args.seed, args.size, args.max_attempts
    )
    print(
        f"{len(index['episodes'])} successful {args.task} demos from {args.camera} in {args.out} "
        f"({len(index['rejected_seeds'])} failed expert seeds skipped)"
    )
    return 0


__all__ = [
    "Episode",
    "record",
    "record_episode",
    "load_demos",
    "read_r3m_pickle",
    "r3m_pickle_path",
    "read_index",
    "main",
]
