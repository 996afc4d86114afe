"""The prepared pre-training format: JPEG frames in plain tar shards, with an offset index.

A video's random frame costs a seek to the keyframe before it and decoding forward (half a
keyframe interval of frames on average); a frame stored as its own JPEG costs one read and one
JPEG decode. `crobo data prepare --format shards` writes every frame of every clip of a source
(a video folder, a Kinetics CSV, a list file, DAVIS-style frame folders, images) at the official
size rule (short side 224, `crobo.data.prepare.output_size`) as a JPEG (quality 90, 4:2:0) into
tar files of `clips_per_shard` clips, and an index beside them:

    OUT/crobo-shards.json          settings, shard names, per clip: name, shard, first frame row,
                                   frames, fps, size; clips that failed to prepare, with reasons
    OUT/crobo-shards-frames.npy    (F, 2) int64: per stored frame, its byte offset in its shard
                                   and its length (memory-mapped by each reader)
    OUT/shard-00000.tar ...        plain tar (members CLIP/FRAME.jpg), readable by tar and
                                   webdataset; crobo reads a frame with one os.pread

Sampling is the videos': `draw_targets` over the clip's stored frames with the same rng, so
with every frame kept (``every`` 1, the default) a draw takes the same frame indices as the
video source would. With ``every`` k only frames 0, k, 2k, ... are kept: a random frame is
uniform over those, and frame gaps (counted in the video's frames) are divided by k, rounded
inwards. A shard that is missing or truncated, or a frame that fails to decode, raises
BadClipError, so RobustSource skips and counts it as for a broken video.

    source = ShardSource("/data/k400-shards")
    [(frame, _)] = source.read(3, np.random.default_rng([0, 0, 3]), 1, None)
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from crobo.data.video import BadClipError, draw_targets
from crobo.errors import ConfigError, DataError

INDEX_NAME = "crobo-shards.json"
FRAMES_NAME = "crobo-shards-frames.npy"
FORMAT = "crobo-shards"
VERSION = 1


def import_simplejpeg():
    try:
        import simplejpeg  # optional dependency: crobo[shards]
    except ModuleNotFoundError as err:
        raise DataError(
            "the shard format encodes and decodes JPEG with simplejpeg (libjpeg-turbo, 1.6x "
            "Pillow's decode here): pip install 'crobo[shards]' (or pip install simplejpeg)"
        ) from err
    return simplejpeg


def stored_gap(gap: tuple[int, int], every: int, where: str) -> tuple[int, int]:
    """A gap in the video's frames as a gap in stored frames (every `every`-th kept), rounded
    inwards so no draw lies outside the asked range."""
    low, high = math.ceil(gap[0] / every), math.floor(gap[1] / every)
    if high < low:
        raise ConfigError(
            f"views.frame_gap {list(gap)} holds no multiple of {every}, but {where} keeps only "
            f"every {every}-th frame; widen the gap or prepare the shards with --every 1"
        )
    return low, high


class ShardSource:
    """Clips stored by `crobo data prepare --format shards` (see the module docstring).

    Args:
        root: the folder holding crobo-shards.json, the frame table and the shards.
        gap_unit: frames (of the original video) or seconds (with each clip's frame rate).
    """

    def __init__(self, root: str | Path, gap_unit: str = "frames") -> None:
        self.root = Path(root).expanduser()
        index_path = self.root / INDEX_NAME
        if not index_path.is_file():
            raise DataError(
                f"{self.root} holds no shard index ({INDEX_NAME}); write one with "
                f"`crobo data prepare SRC {self.root} --format shards`, or check data.path"
            )
        try:
            index = json.loads(index_path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise DataError(f"the shard index {index_path} cannot be read: {err}") from err
        if index.get("format") != FORMAT or index.get("version") != VERSION:
            raise DataError(
                f"{index_path} is not a version-{VERSION} crobo shard index (format "
                f"{index.get('format')!r}, version {index.get('version')!r}); prepare it again"
            )
        if gap_unit not in ("frames", "seconds"):
            raise ConfigError(f"gap_unit '{gap_unit}' is not valid; valid: frames, seconds")
        self.where = str(self.root)
        self.every = int(index["every"])
        self.shards = list(index["shards"])
        self.clips = list(index["clips"])
        self.gap_unit = gap_unit
        self.known_bad: dict[str, int] = {}
        for bad in index.get("broken", []):
            self.known_bad[bad["reason"]] = self.known_bad.get(bad["reason"], 0) + 1
        if not self.clips:
            raise DataError(f"the shard index {index_path} lists no readable clip")
        self._paths = [str(self.root / name) for name in self.shards]
        self._frames: np.ndarray | None = None  # (F, 2) offset, length; mapped when first read
        self._fds: dict[int, int] = {}

    # a data-loader worker maps the table and opens the shards itself
    def __getstate__(self) -> dict:
        return {**self.__dict__, "_frames": None, "_fds": {}}

    def __del__(self) -> None:
        for fd in getattr(self, "_fds", {}).values():
            os.close(fd)

    def __len__(self) -> int:
        return len(self.clips)

    def describe(self, index: int) -> str:
        clip = self.clips[index]
        return f"{self._paths[clip['shard']]}:{clip['name']}"

    def summary(self) -> dict[str, int]:
        return {"clips": len(self), **self.known_bad}

    @property
    def largest_frame(self) -> tuple[int, int]:
        """(H, W) holding every stored frame (crops on the device pad frames to it)."""
        return max(c["height"] for c in self.clips), max(c["width"] for c in self.clips)

    def _table(self) -> np.ndarray:
        if self._frames is None:
            path = self.root / FRAMES_NAME
            try:
                # a plain array over the mapped pages: indexing a np.memmap is slower
                self._frames = np.asarray(np.load(path, mmap_mode="r"))
            except (OSError, ValueError) as err:
                raise DataError(f"the frame table {path} cannot be read: {err}") from err
        return self._frames

    def _fd(self, shard: int, index: int) -> int:
        if shard not in self._fds:
            try:
                self._fds[shard] = os.open(self._paths[shard], os.O_RDONLY)
            except OSError as err:
                raise BadClipError(
                    self.describe(index), "missing", f"cannot open the shard: {err}"
                ) from err
        return self._fds[shard]

    def frame(self, index: int, frame: int) -> np.ndarray:
        """Stored frame `frame` of clip `index`: one pread and one JPEG decode."""
        clip = self.clips[index]
        offset, length = self._table()[clip["first"] + frame].tolist()
        data = os.pread(self._fd(clip["shard"], index), length, offset)
        if len(data) < length:
            raise BadClipError(
                self.describe(index),
                "truncated",
                f"the shard ends before frame {frame} ({len(data)} of {length} bytes)",
            )
        try:
            return import_simplejpeg().decode_jpeg(data, colorspace="RGB")
        except ValueError as err:
            raise BadClipError(
                f"{self.describe(index)} frame {frame}",
                "decode_error",
                f"the stored JPEG does not decode: {err}",
            ) from err

    def read(
        self, index: int, rng: np.random.Generator, count: int, gap: tuple[int, int] | None
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        clip = self.clips[index]
        where = self.describe(index)
        if gap is not None:
            if self.gap_unit == "seconds":
                if not clip.get("fps"):
                    raise ConfigError(
                        f"{where} has no frame rate (it came from frame folders), so a gap in "
                        "seconds cannot be converted: use data.gap_unit=frames"
                    )
                gap = (round(gap[0] * clip["fps"]), round(gap[1] * clip["fps"]))
            gap = stored_gap(gap, self.every, where)
        pairs = draw_targets(clip["frames"], rng, count, gap, where)
        loaded = {i: self.frame(index, i) for pair in pairs for i in pair if i is not None}
        return [(loaded[a], loaded[b] if b is not None else None) for a, b in pairs]
