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
inwards. An index or frame table that is malformed, edited or cut short is a DataError naming
the file and the entry when the folder is opened (crobo.data.shard_index). What touches one
clip raises BadClipError when read, so RobustSource skips and counts it as a broken video: its
shard missing (`missing`) or ending before a frame (`truncated`), a frame's row not a tar
member's place (`bad_index`), a read that fails (`unreadable`), a JPEG that does not decode
(`decode_error`). `crobo data verify DIR` reads every frame (crobo.data.shard_verify).

    source = ShardSource("/data/k400-shards")
    [(frame, _)] = source.read(3, np.random.default_rng([0, 0, 3]), 1, None)
"""

from __future__ import annotations

import math
import os
import tarfile
from pathlib import Path

import numpy as np

from crobo.data.shard_index import FORMAT, FRAMES_NAME, INDEX_NAME, VERSION, open_table, read_index
from crobo.data.video import BadClipError, draw_targets
from crobo.errors import ConfigError, DataError

# the index names stay importable from here, where the writer and older code took them
__all__ = [
    "FORMAT",
    "FRAMES_NAME",
    "INDEX_NAME",
    "VERSION",
    "ShardSource",
    "import_simplejpeg",
    "stored_gap",
]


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
        if gap_unit not in ("frames", "seconds"):
            raise ConfigError(f"gap_unit '{gap_unit}' is not valid; valid: frames, seconds")
        index = read_index(self.root)
        self.where = str(self.root)
        self.every = int(index["every"])
        self.shards = list(index["shards"])
        self.clips = list(index["clips"])
        self.gap_unit = gap_unit
        self.known_bad: dict[str, int] = {}
        for bad in index.get("broken", []):
            self.known_bad[bad["reason"]] = self.known_bad.get(bad["reason"], 0) + 1
        self._paths = [str(self.root / name) for name in self.shards]
        self._frames: np.ndarray | None = open_table(self.root, self.clips)  # (F, 2) offset, length
        self._fds: dict[int, tuple[int, int]] = {}  # shard -> (fd, size in bytes when opened)

    # a data-loader worker maps the table and opens the shards itself
    def __getstate__(self) -> dict:
        return {**self.__dict__, "_frames": None, "_fds": {}}

    def __del__(self) -> None:
        for fd, _ in getattr(self, "_fds", {}).values():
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
            self._frames = open_table(self.root, self.clips)
        return self._frames

    def _shard(self, shard: int, index: int) -> tuple[int, int]:
        """(fd, size) of a shard, opened once per process."""
        if shard not in self._fds:
            try:
                fd = os.open(self._paths[shard], os.O_RDONLY)
            except OSError as err:
                raise BadClipError(
                    self.describe(index), "missing", f"cannot open the shard: {err}"
                ) from err
            self._fds[shard] = fd, os.fstat(fd).st_size
        return self._fds[shard]

    def frame_bytes(self, index: int, frame: int, before: int = 0) -> bytes:
        """Stored frame `frame` of clip `index` as JPEG bytes, after the `before` bytes that
        precede it (its tar header is the 512 before: `crobo data verify` reads them too).
        A row of the frame table that does not lie inside the shard is this clip's error."""
        clip = self.clips[index]
        row = clip["first"] + frame
        offset, length = self._table()[row].tolist()
        if offset < tarfile.BLOCKSIZE or length <= 0:  # a member's data follows its header
            raise BadClipError(
                self.describe(index),
                "bad_index",
                f"row {row} of {FRAMES_NAME} (frame {frame}) holds offset {offset}, length "
                f"{length}: not a tar member's data",
            )
        fd, size = self._shard(clip["shard"], index)
        if offset + length > size:
            raise BadClipError(
                self.describe(index),
                "truncated",
                f"the shard ends before frame {frame} ({size} bytes; the frame lies at bytes "
                f"{offset}-{offset + length})",
            )
        try:
            data = os.pread(fd, length + before, offset - before)
        except OSError as err:  # a disk error: this clip's, the run goes on
            raise BadClipError(
                self.describe(index), "unreadable", f"reading frame {frame} failed: {err}"
            ) from err
        if len(data) < length + before:  # the file shrank since it was opened
            raise BadClipError(
                self.describe(index),
                "truncated",
                f"the shard ends before frame {frame} ({len(data)} of {length + before} bytes)",
            )
        return data

    def decode(self, index: int, frame: int, data: bytes) -> np.ndarray:
        """(H, W, 3) uint8 RGB of a stored frame's JPEG bytes."""
        try:
            return import_simplejpeg().decode_jpeg(data, colorspace="RGB")
        except ValueError as err:
            raise BadClipError(
                f"{self.describe(index)} frame {frame}",
                "decode_error",
                f"the stored JPEG does not decode: {err}",
            ) from err

    def frame(self, index: int, frame: int) -> np.ndarray:
        """Stored frame `frame` of clip `index`: one pread and one JPEG decode."""
        return self.decode(index, frame, self.frame_bytes(index, frame))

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
