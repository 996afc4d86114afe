"""Demonstrations in an open format, shared by the BC suites.

A demo folder holds one `episode_XXXX.npz` per episode and an `index.json`:

    index.json   {"format": "crobo-demos", "version": 1, "suite": "dmc", "task": ...,
                  "settings": {...},
                  "episodes": [{"file": "episode_0000.npz", "seed": 0, "return": 971.2,
                                "steps": 1000}, ...]}
    episode_XXXX.npz
        frames   (T, H, W, 3) uint8   the observation before action t
        actions  (T, A) float32
        rewards  (T,) float32
        states   (T, S) float32      the expert's state observation (optional)
        physics  (T, Q) float64      the simulator state, enough to replay the scene (optional)
        proprio  (T, P) float32      robot proprioception (optional; Franka Kitchen)
        solved   (T,) bool           the task's solved test after action t (optional;
                                     Franka Kitchen)

`DemoRef` is a lazy handle: the feature cache encodes one episode at a time, so a set of
100 x 1,000 frames never has to sit in memory.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from crobo.errors import DataError

INDEX = "index.json"
FORMAT = "crobo-demos"


@dataclass
class Episode:
    """One demonstration loaded into memory (T steps), for every suite; unused fields stay None.

    Metadata (`source`, `seed`, `success`) says where an episode came from, for messages and
    for the recorder's index; it is not stored in the episode file.
    """

    frames: np.ndarray  # (T, H, W, 3) uint8
    actions: np.ndarray  # (T, A) float32
    rewards: np.ndarray | None = None  # (T,) (DMC)
    states: np.ndarray | None = None  # (T, S) privileged state (the "state" ceiling)
    physics: np.ndarray | None = None  # (T, Q) simulator state (DMC)
    proprio: np.ndarray | None = None  # (T, P) robot proprioception (Franka Kitchen)
    solved: np.ndarray | None = (
        None  # (T,) bool, the task's solved test after action t (Franka Kitchen)
    )
    source: str = ""  # file (and position) it came from
    seed: int | None = None  # the recorder's episode seed, where known
    success: bool | None = None  # the suite's success rule, where known

    ARRAYS = ("frames", "actions", "rewards", "states", "physics", "proprio", "solved")

    def __post_init__(self) -> None:
        where = f"{self.source}: " if self.source else ""
        if self.frames.ndim != 4 or self.frames.shape[-1] != 3 or self.frames.dtype != np.uint8:
            raise DataError(
                f"{where}frames must be (T, H, W, 3) uint8, got {self.frames.shape} "
                f"{self.frames.dtype}"
            )
        t = len(self.frames)
        if self.actions.ndim != 2 or len(self.actions) != t:
            raise DataError(
                f"{where}actions must be (T, A) with T = {t} frames, got {self.actions.shape}"
            )
        for name in self.ARRAYS[2:]:
            value = getattr(self, name)
            if value is not None and len(value) != t:
                raise DataError(f"{where}{name} has {len(value)} rows, the episode has {t} frames")

    def arrays(self) -> dict[str, np.ndarray]:
        """The episode's arrays that are present, by name (what an episode file holds)."""
        return {k: getattr(self, k) for k in self.ARRAYS if getattr(self, k) is not None}


class DemoRef(Protocol):
    """A demonstration that can be loaded on demand."""

    key: str  # identity of the content (file digest), keys the feature cache
    source: str  # where it came from, for messages

    def load(self) -> Episode: ...

    def read(
        self, *names: str
    ) -> dict[str, np.ndarray]: ...  # only these arrays, no frames decoded


def file_digest(path: Path) -> str:
    """sha1 of a file's bytes (first 16 hex digits), so a re-recorded file gets a new key."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha1").hexdigest()[:16]


@dataclass
class NpzDemo:
    """One `episode_XXXX.npz` file."""

    path: Path
    key: str
    source: str

    @classmethod
    def open(cls, path: Path) -> NpzDemo:
        if not path.is_file():
            raise DataError(
                f"demonstration file {path} is missing; record it again with `crobo demos ...`"
            )
        return cls(path, file_digest(path), str(path))

    def read(self, *names: str) -> dict[str, np.ndarray]:
        """The named arrays (all when none are named); npz members are decompressed one by one."""
        try:
            with np.load(self.path) as z:
                missing = [n for n in names if n not in z.files]
                if missing:
                    raise DataError(
                        f"demonstration {self.path} has no {missing} array (has {sorted(z.files)})"
                    )
                return {k: z[k] for k in (names or z.files)}
        except (OSError, ValueError, zipfile.BadZipFile, zlib.error, EOFError) as err:
            raise DataError(
                f"cannot read demonstration {self.path} ({err}); delete it and record it again"
            ) from err

    def load(self) -> Episode:
        arrays = self.read()
        for name in ("frames", "actions"):
            if name not in arrays:
                raise DataError(
                    f"demonstration {self.path} has no '{name}' array (has {sorted(arrays)})"
                )
        return Episode(
            arrays["frames"],
            arrays["actions"].astype(np.float32),
            arrays.get("rewards"),
            arrays.get("states"),
            arrays.get("physics"),
            arrays.get("proprio"),
            arrays.get("solved"),
            str(self.path),
        )


def save_episode(path: Path, episode: Episode) -> None:
    """Write an episode as compressed npz via a temp file + rename (a kill leaves no half file)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **episode.arrays())
    tmp.replace(path)


def read_index(folder: Path) -> dict:
    """Parse a demo folder's index.json; missing or corrupt gives a DataError naming the file."""
    path = folder / INDEX
    if not path.is_file():
        raise DataError(
            f"{folder} has no {INDEX}: not a crobo demo folder (record one with `crobo demos ...`)"
        )
    try:
        index = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DataError(f"{path} is not valid JSON ({err}); record the demos again") from err
    if not isinstance(index, dict) or index.get("format") != FORMAT or "episodes" not in index:
        raise DataError(
            f"{path} is not a crobo demo index (format "
            f"{index.get('format') if isinstance(index, dict) else None!r})"
        )
    return index


def write_index(folder: Path, index: dict) -> None:
    tmp = folder / (INDEX + ".tmp")
    tmp.write_text(json.dumps(index, indent=1) + "\n")
    tmp.replace(folder / INDEX)


def open_folder(folder: Path, count: int | None = None) -> tuple[dict, list[NpzDemo]]:
    """The index and the first `count` episodes (all when None) of a demo folder."""
    index = read_index(folder)
    return index, [NpzDemo.open(folder / e["file"]) for e in first_entries(index, folder, count)]


def first_entries(index: dict, folder: Path, count: int | None) -> list[dict]:
    """The index's first `count` episode entries (all when None); too few is a DataError."""
    entries = index["episodes"]
    if count is None:
        return entries
    if len(entries) < count:
        raise DataError(
            f"{folder} holds {len(entries)} demonstrations, {count} are needed; "
            f"record more with `crobo demos ... --episodes {count}` (finished ones are kept)"
        )
    return entries[:count]
