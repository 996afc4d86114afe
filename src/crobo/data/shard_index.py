"""Reading a shard folder's index (crobo-shards.json) and frame table, checked when opened.

A shard folder is written once and read for days, so an edit, a partial copy or a disk error
must stop a run at its start with a message naming the file and the entry, not with a
KeyError or an IndexError hours later. What is cheap is checked here: the index's keys and
types, each clip's shard and frame rows, and the frame table's header against the rows the
index uses. The table's values (F rows of offset and length, F in the tens of millions for
Kinetics) are checked per frame as it is read (`ShardSource.frame_bytes`) and all of them by
`crobo data verify`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from crobo.errors import DataError

INDEX_NAME = "crobo-shards.json"
FRAMES_NAME = "crobo-shards-frames.npy"
FORMAT = "crobo-shards"
VERSION = 1
# the integer keys of a clip entry -> their least value; fps is a number > 0 or null (frame
# folders and images have none)
CLIP_INTS = {"shard": 0, "first": 0, "frames": 1, "width": 1, "height": 1}


def _redo(root: Path) -> str:
    return (
        f"restore {root} from a good copy, or prepare it again "
        f"(crobo data prepare SRC {root} --format shards)"
    )


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def clip_problem(clip: object, shards: int) -> str | None:
    """What is wrong with one clip entry of the index (None: nothing)."""
    if not isinstance(clip, dict):
        return f"is a JSON {type(clip).__name__}, not an object"
    if not isinstance(clip.get("name"), str):
        return f"has 'name' {clip.get('name')!r}, not a string"
    for key, least in CLIP_INTS.items():
        value = clip.get(key)
        if not _is_int(value) or value < least:
            return f"has '{key}' {value!r}, not an integer >= {least}"
    if clip["shard"] >= shards:
        return f"has 'shard' {clip['shard']}, but the index lists {shards} shards"
    fps = clip.get("fps")
    number = isinstance(fps, (int, float)) and not isinstance(fps, bool)
    if fps is not None and not (number and math.isfinite(fps) and fps > 0):  # json reads NaN
        return f"has 'fps' {fps!r}, not a number > 0 or null"
    return None


def read_index(root: Path) -> dict:
    """crobo-shards.json of `root`, its keys, types and clip entries checked."""
    path = root / INDEX_NAME
    if not path.is_file():
        raise DataError(
            f"{root} holds no shard index ({INDEX_NAME}); write one with "
            f"`crobo data prepare SRC {root} --format shards`, or check data.path"
        )
    try:
        index = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DataError(f"the shard index {path} cannot be read: {err}; {_redo(root)}") from err
    if not isinstance(index, dict):
        raise DataError(f"{path} holds a JSON {type(index).__name__}, not a crobo shard index")
    if index.get("format") != FORMAT or index.get("version") != VERSION:
        raise DataError(
            f"{path} is not a version-{VERSION} crobo shard index (format "
            f"{index.get('format')!r}, version {index.get('version')!r}); prepare it again"
        )
    every, shards, clips = index.get("every"), index.get("shards"), index.get("clips")
    if not _is_int(every) or every < 1:
        raise DataError(f"{path}: 'every' is {every!r}, not an integer >= 1; {_redo(root)}")
    if not isinstance(shards, list) or not all(isinstance(s, str) and s for s in shards):
        raise DataError(f"{path}: 'shards' is not a list of file names; {_redo(root)}")
    outside = [s for s in shards if Path(s).name != s or s in (".", "..")]
    if outside:  # the writer names shards inside the folder; anything else is an edit
        raise DataError(
            f"{path}: shard {outside[0]!r} is not a file name inside {root} ({len(outside)} such "
            f"entries); {_redo(root)}"
        )
    if not isinstance(clips, list):
        raise DataError(f"{path}: 'clips' is {type(clips).__name__}, not a list; {_redo(root)}")
    broken = index.get("broken", [])
    if not isinstance(broken, list) or not all(
        isinstance(b, dict) and isinstance(b.get("reason"), str) for b in broken
    ):
        raise DataError(f"{path}: 'broken' is not a list of {{name, reason, error}} entries")
    problems = [(i, p) for i, c in enumerate(clips) if (p := clip_problem(c, len(shards)))]
    if problems:
        i, problem = problems[0]
        name = clips[i].get("name") if isinstance(clips[i], dict) else None
        raise DataError(
            f"{path}: clip {i} ({name!r}) {problem} ({len(problems)} of {len(clips)} clip "
            f"entries are malformed); {_redo(root)}"
        )
    if not clips:
        raise DataError(f"the shard index {path} lists no readable clip")
    return index


def open_table(root: Path, clips: list[dict]) -> np.ndarray:
    """The (F, 2) frame table, memory-mapped, checked to hold every row the clips use."""
    path = root / FRAMES_NAME
    try:
        # a plain array over the mapped pages: indexing a np.memmap is slower
        table = np.asarray(np.load(path, mmap_mode="r"))
    except FileNotFoundError:
        raise DataError(
            f"{root} has an index but no frame table {FRAMES_NAME}; {_redo(root)}"
        ) from None
    except (OSError, ValueError, EOFError) as err:  # a cut header or body: ValueError
        raise DataError(f"the frame table {path} cannot be read: {err}; {_redo(root)}") from err
    if table.ndim != 2 or table.shape[1] != 2 or table.dtype.kind not in "iu":
        raise DataError(
            f"{path} holds a {table.dtype} array of shape {table.shape}, not the (F, 2) integer "
            f"table of frame offsets and lengths; {_redo(root)}"
        )
    last = max(range(len(clips)), key=lambda i: clips[i]["first"] + clips[i]["frames"])
    needed = clips[last]["first"] + clips[last]["frames"]
    if len(table) < needed:
        raise DataError(
            f"{path} holds {len(table)} frame rows, but {INDEX_NAME} needs {needed} (clip "
            f"{last}, {clips[last]['name']!r}, ends there): a partial copy? {_redo(root)}"
        )
    return table
