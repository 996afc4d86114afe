"""Probe targets from a CLEVR-style set written by `crobo data clevr`, read through its one
reader (`crobo.datasets.clevr.labels`).

One slot per colour of the vocabulary: slot c holds "the <colour c> object", a question the image
answers and a linear probe can learn (a label id alone is arbitrary: no probe could know which
object is "id 0"). Where a video has several objects of one colour, the slot follows the one most
visible in its first frame (fixed for the whole video, so displacements follow one object); the
others still count for the grid and the count. A slot is valid in a frame when its object is in
the frame and visible.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crobo.datasets.clevr.labels import ObjectLabel, VideoEntry, load_labels, load_meta
from crobo.errors import DataError
from crobo.evaluation.clips import Clip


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


def colour_slots(objects: tuple[ObjectLabel, ...], colors: tuple[str, ...]) -> dict[int, int]:
    """{object id: slot} with slot = colour index, the most visible object of each colour (then
    lowest id)."""
    best: dict[int, tuple[int, int]] = {}
    for obj in objects:
        c = colors.index(obj.color)
        key = (obj.visible_pixels, -obj.id)
        if c not in best or key > best[c]:
            best[c] = key
    return {-key[1]: c for c, key in best.items()}


def video_targets(
    entry: VideoEntry,
    vocab: dict[str, tuple[str, ...]],
    grid: int,
    width: int,
    height: int,
) -> VideoTargets:
    """The targets of one listed video."""
    frames = load_labels(entry.labels).frames
    colors, shapes = vocab["color"], vocab["shape"]
    try:
        slot_of = colour_slots(frames[0].objects, colors)
    except (IndexError, ValueError) as err:  # no frames, or a colour outside the vocabulary
        raise DataError(f"{entry.labels}: {err}; regenerate the set") from None
    T, slots = len(frames), len(colors)
    pixels = np.full((T, slots, 2), np.nan)
    valid = np.zeros((T, slots), bool)
    count = np.zeros(T, np.int64)
    cell_color = np.zeros((T, grid * grid), np.int64)
    cell_shape = np.zeros((T, grid * grid), np.int64)
    for t, frame in enumerate(frames):
        best = np.full(grid * grid, -1)
        for obj in frame.objects:
            x, y = obj.pixel
            seen = obj.in_frame and obj.visible and 0 <= x < width and 0 <= y < height
            k = slot_of.get(obj.id)
            if k is not None:
                pixels[t, k] = (x, y)
                valid[t, k] = seen
            if not seen:
                continue
            count[t] += 1
            cell = min(int(y / height * grid), grid - 1) * grid + min(
                int(x / width * grid), grid - 1
            )
            if obj.visible_pixels > best[cell]:  # the most visible object names the cell
                best[cell] = obj.visible_pixels
                cell_color[t, cell] = 1 + colors.index(obj.color)
                cell_shape[t, cell] = 1 + shapes.index(obj.shape)
    clip = Clip(entry.name, entry.video)
    return VideoTargets(
        entry.name, entry.split, clip, pixels, valid, count, cell_color, cell_shape, entry.labels
    )


def load_clevr_set(root: str | Path, grid: int = 3, max_videos: int = 0) -> ClevrSet:
    """All listed videos' targets; `max_videos` keeps the first N of each split."""
    root = Path(root)
    meta = load_meta(root)
    entries = list(meta.videos)
    if not entries or any(k not in meta.vocabulary for k in ("color", "shape")):
        raise DataError(f"{root}/meta.json lists no videos or no colour and shape vocabulary")
    if max_videos:
        entries = [
            e for s in ("train", "test") for e in [x for x in entries if x.split == s][:max_videos]
        ]
    w, h = meta.width, meta.height
    videos = tuple(video_targets(e, meta.vocabulary, grid, w, h) for e in entries)
    for split in ("train", "test"):
        if not any(v.split == split for v in videos):
            raise DataError(
                f"{root}: no {split} videos; the probe needs both splits (see meta.json 'split')"
            )
    return ClevrSet(
        root,
        w,
        h,
        meta.vocabulary["color"],
        meta.vocabulary["shape"],
        len(meta.vocabulary["color"]),
        max(e.num_objects for e in entries),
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
