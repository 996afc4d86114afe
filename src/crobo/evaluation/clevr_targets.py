"""Probe targets from a CLEVR-style set written by `crobo data clevr`.

Reads the set's documented files directly (DIR/meta.json with `videos`, `vocabulary`, `width`,
`height`; DIR/labels/<name>.json with per-frame objects carrying `id`, `shape`, `color`,
`material`, `size`, `pixel` (x right, y down, pixels), `in_frame`, `visible`, `visible_pixels`).

One slot per colour of the vocabulary: slot c holds "the <colour c> object", a question the image
answers and a linear probe can learn (a label id alone is arbitrary: no probe could know which
object is "id 0"). Where a video has several objects of one colour, the slot follows the one most
visible in its first frame (fixed for the whole video, so displacements follow one object); the
others still count for the grid and the count. A slot is valid in a frame when its object is in
the frame and visible.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crobo.errors import DataError
from crobo.evaluation.clips import Clip

META_FORMAT = "crobo-clevr"
LABELS_FORMAT = "crobo-clevr-labels"


@dataclass(frozen=True)
class VideoTargets:
    """Per frame of one video (T frames, S slots, G x G grid)."""

    name: str
    split: str
    clip: Clip
    pixels: np.ndarray  # (T, S, 2) float, x and y of each colour slot's object (nan where none)
    valid: np.ndarray  # (T, S) bool, in frame and visible
    count: np.ndarray  # (T,) int, visible objects
    cell_color: np.ndarray  # (T, G*G) int, 0 = empty, 1 + colour index of the object in the cell
    cell_shape: np.ndarray  # (T, G*G) int, 0 = empty, 1 + shape index
    labels: Path | None = None  # the labels file the targets were read from


@dataclass(frozen=True)
class ClevrSet:
    root: Path
    width: int
    height: int
    colors: tuple[str, ...]
    shapes: tuple[str, ...]
    slots: int  # one per colour
    max_objects: int
    grid: int
    videos: tuple[VideoTargets, ...]

    def split(self, name: str) -> list[VideoTargets]:
        return [v for v in self.videos if v.split == name]


def _json(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError(
            f"{path}: no such file; expected the {what} of a `crobo data clevr` output"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DataError(
            f"{path}: cannot read it as JSON ({err}); regenerate the set with `crobo data clevr`"
        ) from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a JSON object")
    return data


def colour_slots(objects: list[dict], colors: list[str]) -> dict[int, int]:
    """{object id: slot} with slot = colour index, the most visible object of each colour (then
    lowest id)."""
    best: dict[int, tuple[int, int]] = {}
    for obj in objects:
        c = colors.index(obj["color"])
        key = (int(obj["visible_pixels"]), -int(obj["id"]))
        if c not in best or key > best[c]:
            best[c] = key
    return {-key[1]: c for c, key in best.items()}


def video_targets(
    entry: dict,
    root: Path,
    vocab: dict[str, list[str]],
    slots: int,
    grid: int,
    width: int,
    height: int,
) -> VideoTargets:
    """The targets of one listed video."""
    path = root / entry["labels"]
    labels = _json(path, "labels file")
    if labels.get("format") != LABELS_FORMAT:
        raise DataError(
            f"{path}: not a `crobo data clevr` labels file (format {labels.get('format')!r})"
        )
    try:
        frames = labels["frames"]
        slot_of = colour_slots(frames[0]["objects"], vocab["color"])
        T = len(frames)
        pixels = np.full((T, slots, 2), np.nan)
        valid = np.zeros((T, slots), bool)
        count = np.zeros(T, np.int64)
        cell_color = np.zeros((T, grid * grid), np.int64)
        cell_shape = np.zeros((T, grid * grid), np.int64)
        for t, frame in enumerate(frames):
            best = np.full(grid * grid, -1)
            for obj in frame["objects"]:
                x, y = map(float, obj["pixel"])
                seen = (
                    bool(obj["in_frame"])
                    and bool(obj["visible"])
                    and 0 <= x < width
                    and 0 <= y < height
                )
                k = slot_of.get(int(obj["id"]))
                if k is not None:
                    pixels[t, k] = (x, y)
                    valid[t, k] = seen
                if not seen:
                    continue
                count[t] += 1
                cell = min(int(y / height * grid), grid - 1) * grid + min(
                    int(x / width * grid), grid - 1
                )
                if (
                    int(obj["visible_pixels"]) > best[cell]
                ):  # the most visible object names the cell
                    best[cell] = int(obj["visible_pixels"])
                    cell_color[t, cell] = 1 + vocab["color"].index(obj["color"])
                    cell_shape[t, cell] = 1 + vocab["shape"].index(obj["shape"])
    except (KeyError, IndexError, TypeError, ValueError) as err:
        raise DataError(
            f"{path}: malformed labels ({type(err).__name__}: {err}); regenerate the set"
        ) from None
    clip = Clip(entry["name"], root / entry["video"])
    return VideoTargets(
        entry["name"], entry["split"], clip, pixels, valid, count, cell_color, cell_shape, path
    )


def load_clevr_set(root: str | Path, grid: int = 3, max_videos: int = 0) -> ClevrSet:
    """All listed videos' targets; `max_videos` keeps the first N of each split."""
    root = Path(root)
    meta = _json(root / "meta.json", "meta.json")
    if meta.get("format") != META_FORMAT:
        raise DataError(
            f"{root}/meta.json is not a `crobo data clevr` meta file (format "
            f"{meta.get('format')!r})"
        )
    if not meta.get("complete", False):
        raise DataError(
            f"{root}: the set is unfinished; run the same `crobo data clevr` command again to "
            "complete it"
        )
    try:
        vocab = {k: list(v) for k, v in meta["vocabulary"].items()}
        entries = list(meta["videos"])
        width, height = int(meta["width"]), int(meta["height"])
        slots = len(vocab["color"])
        max_objects = max(int(e["num_objects"]) for e in entries)
    except (KeyError, TypeError, ValueError) as err:
        raise DataError(
            f"{root}/meta.json lacks {err}; regenerate the set with `crobo data clevr`"
        ) from None
    if max_videos:
        entries = [
            e
            for s in ("train", "test")
            for e in [x for x in entries if x["split"] == s][:max_videos]
        ]
    videos = tuple(video_targets(e, root, vocab, slots, grid, width, height) for e in entries)
    for split in ("train", "test"):
        if not any(v.split == split for v in videos):
            raise DataError(
                f"{root}: no {split} videos; the probe needs both splits (see meta.json 'split')"
            )
    return ClevrSet(
        root,
        width,
        height,
        tuple(vocab["color"]),
        tuple(vocab["shape"]),
        slots,
        max_objects,
        grid,
        videos,
    )


def fit_val_split(data: ClevrSet) -> tuple[list[VideoTargets], list[VideoTargets]]:
    """The training videos by name: the first 80% fit the probes (and train the supervised
    ceiling), the last 20% choose their hyper-parameters. A set with one training video uses it
    for both."""
    train = sorted(data.split("train"), key=lambda v: v.name)
    n_val = max(1, len(train) // 5) if len(train) > 1 else 0
    fit = train[: len(train) - n_val] or train
    return fit, train[len(train) - n_val :] or train
