"""Tiny crobo demo folders written without a simulator, in the layout `crobo demos dmc|kitchen`
writes (index.json + episode npz files), for the export tests.

Frame t of episode e is a flat grey of level `level(e, t, camera)`, so a decoded frame says
which episode, step and camera it came from; actions and joints are distinct per step."""

from pathlib import Path

import numpy as np

from crobo.evaluation.bc.demos import FORMAT, Episode, save_episode, write_index

KITCHEN_SETTINGS = {
    "size": 64,
    "horizon": 50,
    "frame_skip": 40,
    "seed": 0,
    "action_scale": 6.283185,
    "env": "r3m-mj_envs-v0.0.5/1",
}


def level(episode: int, step: int, camera: int = 0) -> int:
    """A grey level 8 apart for every (episode, step, camera) of the tests' small folders."""
    return 8 * (1 + 3 * episode + step) + 100 * camera


def _frames(episode: int, steps: int, camera: int, size: int) -> np.ndarray:
    levels = [level(episode, t, camera) for t in range(steps)]
    return np.stack([np.full((size, size, 3), v, np.uint8) for v in levels])  # (T, S, S, 3)


def kitchen_folder(
    root: Path, camera: str, camera_number: int, episodes: int = 2, steps: int = 6
) -> Path:
    """A kitchen folder of one camera; the same seeds, actions and joints for every camera."""
    root.mkdir(parents=True)
    entries = []
    for e in range(episodes):
        rng = np.random.default_rng(e)  # the same per seed for every camera, as the expert's
        solved = np.arange(steps) >= steps - 2
        episode = Episode(
            _frames(e, steps, camera_number, KITCHEN_SETTINGS["size"]),
            rng.uniform(-1, 1, (steps, 9)).astype(np.float32),
            states=rng.normal(size=(steps, 21)).astype(np.float32),
            proprio=rng.normal(size=(steps, 9)).astype(np.float32),
            solved=solved,
        )
        name = f"episode_{e:06d}.npz"
        save_episode(root / name, episode)
        entries.append({"file": name, "seed": e, "success": True, "solved_steps": 2})
    index = {
        "format": FORMAT, "version": 1, "suite": "kitchen", "task": "sdoor_open",
        "camera": camera, "settings": KITCHEN_SETTINGS, "expert": "test", "episodes": entries,
        "rejected_seeds": [], "next_seed": episodes,
    }  # fmt: skip
    write_index(root, index)
    return root


def dmc_folder(root: Path, episodes: int = 2, steps: int = 5, size: int = 64) -> Path:
    """A reacher/easy folder (2 actions, 6 state dimensions) at action repeat 2."""
    root.mkdir(parents=True)
    entries = []
    for e in range(episodes):
        rng = np.random.default_rng(100 + e)
        episode = Episode(
            _frames(e, steps + e, 0, size),  # episodes of different lengths
            rng.uniform(-1, 1, (steps + e, 2)).astype(np.float32),
            rewards=rng.uniform(0, 1, steps + e).astype(np.float32),
            states=rng.normal(size=(steps + e, 6)).astype(np.float32),
        )
        name = f"episode_{e:04d}.npz"
        save_episode(root / name, episode)
        entries.append({"file": name, "seed": e, "return": 1.0, "steps": steps + e})
    settings = {"size": size, "action_repeat": 2, "seed": 0, "max_steps": steps, "camera": 0}
    index = {
        "format": FORMAT, "version": 1, "suite": "dmc", "task": "reacher/easy",
        "settings": settings, "expert": "test", "episodes": entries, "mean_return": 1.0,
    }  # fmt: skip
    write_index(root, index)
    return root
