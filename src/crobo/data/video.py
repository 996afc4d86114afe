"""Random frame access in video files with PyAV (keyframe-aware seeking).

A frame is addressed by its index ``i`` in presentation order; its time is
``start + i / fps``. To reach it we seek to the keyframe at or before that time and
decode forward, so the cost depends on the keyframe interval, not on the clip length.
Several targets in one clip (a frame and its later partner, or ``count`` repeated
samples) are decoded in time order from one open container: a target close ahead of
the decoder's position is reached by decoding on, a far one by another seek.

    with VideoReader("clip.mp4") as video:
        frames = video.frames_at([10, 14, 200])      # {index: (H, W, 3) uint8 RGB}
    pairs = sample_clip("clip.mp4", rng, count=2, gap=(4, 48))

Anything unreadable raises :class:`BadClipError` (a ``DataError``) naming the file and
the reason, so callers can skip the clip and count it.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from crobo.errors import DataError

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mkv", ".webm", ".mov")

# Decoding forward costs ~1 frame decode per frame; a seek flushes the decoder and restarts
# at a keyframe. With no keyframe interval known yet, assume this many frames per group.
DEFAULT_GOP = 32
# A seek also costs a demuxer jump and decoder flush, worth about this many decoded frames.
SEEK_OVERHEAD_FRAMES = 2


class BadClipError(DataError):
    """One clip (video, frame folder or image) that cannot be read.

    ``reason`` is a short key for summaries (``missing``, ``empty``, ``unreadable``,
    ``no_video_stream``, ``decode_error``, ``truncated``, ``too_short``, ``unreadable_image``;
    shards also ``bad_index``, and from ``crobo data verify`` ``corrupt`` and ``wrong_size``).
    """

    def __init__(self, path: str | Path, reason: str, detail: str) -> None:
        self.path = str(path)
        self.reason = reason
        self.detail = detail
        super().__init__(
            f"{path}: {detail} ({reason}). Re-encode or remove the file, or let "
            "the data source skip it (max_bad_fraction)."
        )

    def __reduce__(self):  # rebuilt from its three arguments (data-loader workers pickle errors)
        return BadClipError, (self.path, self.reason, self.detail)


@dataclass(frozen=True)
class VideoInfo:
    """What a sampler needs to know about one video file."""

    frames: int  # decodable frames in presentation order (exact when counted)
    fps: float
    duration: float  # seconds
    width: int
    height: int
    keyint: int = 0  # typical keyframe interval in frames; 0 = unknown

    def to_dict(self) -> dict:
        return asdict(self)


def _import_av():
    try:
        import av  # optional dependency: crobo[video]
    except ModuleNotFoundError as err:
        raise DataError(
            "reading videos needs PyAV: pip install 'crobo[video]' (or pip install av)"
        ) from err
    return av


class VideoReader:
    """One open video file; random frame access by index.

    Args:
        path: the video file.
        threads: codec threads; 0 = no threading (fastest for seek-heavy access at <= 480p;
            benchmarks/video_loader.py measures it), >0 = slice threads.
        keyint: the file's keyframe interval if known (from the manifest), else learnt on the go.
        frames: the exact frame count if known (from the manifest); else taken from the
            container header or counted by demuxing (no decoding).
    """

    skip_nonref = (
        True  # skip non-reference frames before a target (benchmarks turn it off to compare)
    )

    def __init__(
        self, path: str | Path, threads: int = 0, keyint: int = 0, frames: int = 0
    ) -> None:
        av = _import_av()
        self.path = str(path)
        try:
            size = os.path.getsize(self.path)
        except OSError as err:
            raise BadClipError(path, "missing", f"cannot access the file: {err.strerror}") from err
        if size == 0:
            raise BadClipError(path, "empty", "the file is empty (0 bytes)")
        try:
            self._container = av.open(self.path, metadata_errors="ignore")
        except (av.FFmpegError, OSError, UnicodeDecodeError) as err:
            raise BadClipError(
                path, "unreadable", f"not a readable video container: {err}"
            ) from err
        if not self._container.streams.video:
            self._container.close()
            raise BadClipError(path, "no_video_stream", "the file holds no video stream")
        self._av = av
        self._stream = self._container.streams.video[0]
        ctx = self._stream.codec_context
        if threads > 0:
            ctx.thread_type = "SLICE"
            ctx.thread_count = threads
        else:
            ctx.thread_count = 1
        rate = self._stream.average_rate or self._stream.guessed_rate or self._stream.base_rate
        if not rate or float(rate) <= 0:
            self.close()
            raise BadClipError(path, "unreadable", "the video stream has no frame rate")
        self.fps = float(rate)
        tb = self._stream.time_base
        self._tb = float(tb) if tb else 1.0 / self.fps
        start = self._stream.start_time
        self._start = float(start * self._tb) if start is not None else 0.0
        self.width = int(ctx.width)
        self.height = int(ctx.height)
        self._frames = int(frames) or int(self._stream.frames or 0)
        self._gop = int(keyint)
        self._gop_floor = 0  # learnt: the keyframe interval is at least this
        self._pos = -1  # index of the last decoded frame, -1 = must seek
        self._last_key = -1  # latest keyframe index at or before _pos
        self._iter = None
        self._skip_below = -(2**62)  # pts below which non-reference frames need not be decoded
        self._keys: np.ndarray | None = None  # keyframe indices from the container index (lazy)

    # -- context management ---------------------------------------------------------------
    def close(self) -> None:
        self._container.close()

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- metadata -------------------------------------------------------------------------
    @property
    def num_frames(self) -> int:
        """Frames in the file; counted by demuxing when the header does not say."""
        if self._frames <= 0:
            self._frames = self._count_packets()[0]
            self._pos = -1
        return self._frames

    def _count_packets(self) -> tuple[int, int]:
        """(frames, median keyframe interval) by reading packets only (no decoding)."""
        n, keys = 0, []
        try:
            self._container.seek(0, stream=self._stream)
            for packet in self._container.demux(self._stream):
                if packet.size == 0:
                    continue
                if packet.is_keyframe:
                    keys.append(n)
                n += 1
        except self._av.FFmpegError as err:
            raise BadClipError(self.path, "truncated", f"packets stop after {n}: {err}") from err
        self._iter = None
        gaps = np.diff(keys)
        return n, int(np.median(gaps)) if len(gaps) else 0

    def info(self, exact: bool = False) -> VideoInfo:
        """Metadata; ``exact`` counts frames and keyframes by demuxing the whole file."""
        keyint = self._gop
        if exact:
            self._frames, keyint = self._count_packets()
            self._pos = -1
        frames = self.num_frames
        return VideoInfo(
            frames=frames,
            fps=self.fps,
            duration=frames / self.fps,
            width=self.width,
            height=self.height,
            keyint=keyint,
        )

    # -- decoding -------------------------------------------------------------------------
    def _index_of(self, frame) -> int:
        if frame.pts is None:
            return self._pos + 1
        return int(round((frame.pts * self._tb - self._start) * self.fps))

    def _pts(self, index: int) -> int:
        # rounded, not truncated: frame 24 at 10 fps is 24576 ticks of 1/10240, not 24575.99
        return round((self._start + index / self.fps) / self._tb)

    def _seek(self, index: int) -> None:
        try:
            self._container.seek(
                max(self._pts(index), 0), stream=self._stream, backward=True, any_frame=False
            )
        except self._av.FFmpegError as err:
            raise BadClipError(
                self.path, "unreadable", f"cannot seek to frame {index}: {err}"
            ) from err
        self._iter = self._decode()
        self._pos = -1
        self._last_key = -1

    def _decode(self):
        """Frames from the demuxer's position on. Packets shown before the wanted frame
        that no other frame refers to (non-reference B-frames) are skipped undecoded:
        ~1/3 of x264's frames, so ~30% less decoding on the way to a target."""
        ctx = self._stream.codec_context
        for packet in self._container.demux(self._stream):
            if packet.size == 0:
                break
            before = self.skip_nonref and packet.pts is not None and packet.pts < self._skip_below
            ctx.skip_frame = "NONREF" if before else "DEFAULT"
            yield from ctx.decode(packet)
        ctx.skip_frame = "DEFAULT"
        yield from ctx.decode(None)

    def _next(self, wanted: int):
        try:
            frame = next(self._iter)
        except StopIteration:
            raise BadClipError(
                self.path, "truncated", f"the stream ended before frame {wanted} of {self._frames}"
            ) from None
        except self._av.FFmpegError as err:
            raise BadClipError(
                self.path, "decode_error", f"frame {wanted} failed to decode: {err}"
            ) from err
        index = self._index_of(frame)
        if frame.key_frame:
            if self._last_key >= 0 and index > self._last_key:
                gap = index - self._last_key
                self._gop = gap if self._gop <= 0 else min(self._gop, gap)
            self._last_key = index
        self._pos = index
        return frame

    def _keyframes(self) -> np.ndarray | None:
        """Keyframe indices from the container's index (mp4, mov, avi), or None.

        The index lists packets in decode order; a keyframe's place there is its place
        in presentation order (nothing decoded after it is shown before it in a closed
        group). Matroska/WebM keep only sparse cues: None, and the interval is learnt.
        """
        if self._keys is None:
            entries = self._stream.index_entries
            keys = np.flatnonzero([e.is_keyframe for e in entries]) if len(entries) > 1 else []
            complete = len(entries) >= 0.9 * max(self._frames, 1) and len(keys) > 0
            self._keys = np.asarray(keys if complete else [], np.int64)
        return self._keys if len(self._keys) else None

    def _should_seek(self, index: int) -> bool:
        """Decide between decoding on from the current position and seeking."""
        if self._iter is None or self._pos < 0 or index <= self._pos:
            return True
        ahead = index - self._pos
        keys = self._keyframes()
        if keys is not None:
            key = int(keys[max(np.searchsorted(keys, index, side="right") - 1, 0)])
            # A seek lands on `key`: worth it only when that skips decoding frames.
            return key > self._pos and ahead > index - key + SEEK_OVERHEAD_FRAMES
        gop = max(self._gop or DEFAULT_GOP, self._gop_floor)
        if self._last_key >= 0 and self._last_key + gop > index:
            return False  # the same group: a seek would land behind us
        # The seek restarts at the keyframe before the target: (index mod gop) frames on average.
        from_key = (index - self._last_key) % gop if self._last_key >= 0 else gop // 2
        return ahead > from_key + SEEK_OVERHEAD_FRAMES

    def frames_at(self, indices: list[int]) -> dict[int, np.ndarray]:
        """Decode the given frame indices; returns {index: (H, W, 3) uint8 RGB}."""
        out: dict[int, np.ndarray] = {}
        for index in sorted(set(int(i) for i in indices)):
            self._skip_below = self._pts(index) - int(0.5 / self.fps / self._tb)
            if self._should_seek(index):
                seek_key = self._last_key
                self._seek(index)
                frame = self._next(index)
                if frame.key_frame and seek_key >= 0 and self._pos == seek_key:
                    # Landed on the keyframe we already knew: the group is longer than assumed.
                    self._gop_floor = max(self._gop_floor, index - seek_key + 1)
            else:
                frame = self._next(index)
            while self._pos < index:
                frame = self._next(index)
            out[index] = self._rgb(frame, index)
        return out

    def _rgb(self, frame, index: int) -> np.ndarray:
        try:
            return frame.to_ndarray(format="rgb24")  # (H, W, 3) uint8
        except (self._av.FFmpegError, ValueError) as err:
            raise BadClipError(
                self.path, "decode_error", f"frame {index} cannot be converted: {err}"
            ) from err


def draw_targets(
    num_frames: int,
    rng: np.random.Generator,
    count: int,
    gap: tuple[int, int] | None,
    path: str = "",
) -> list[tuple[int, int | None]]:
    """Draw ``count`` (frame, later frame) index pairs in a clip of ``num_frames`` frames.

    The gap is uniform in [gap[0], min(gap[1], num_frames - 1)]; the first frame is then
    uniform among the frames that leave room for it. Without ``gap`` the partner is None.
    """
    if num_frames <= 0:
        raise BadClipError(path, "empty", "the clip has no frames")
    pairs: list[tuple[int, int | None]] = []
    for _ in range(count):
        if gap is None:
            pairs.append((int(rng.integers(num_frames)), None))
            continue
        low, high = int(gap[0]), int(gap[1])
        if num_frames - 1 < low:
            raise BadClipError(
                path,
                "too_short",
                f"the clip has {num_frames} frames, fewer than the frame gap {low} + 1",
            )
        g = int(rng.integers(low, min(high, num_frames - 1) + 1))
        first = int(rng.integers(num_frames - g))
        pairs.append((first, first + g))
    return pairs


def sample_clip(
    path: str | Path,
    rng: np.random.Generator,
    count: int = 1,
    gap: tuple[float, float] | None = None,
    info: VideoInfo | None = None,
    threads: int = 0,
    gap_unit: str = "frames",
) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """``count`` random (frame, later frame or None) samples from one open video file.

    ``gap_unit`` ``seconds`` converts the gap range with the file's frame rate.
    """
    with VideoReader(
        path, threads=threads, keyint=info.keyint if info else 0, frames=info.frames if info else 0
    ) as video:
        if gap is not None and gap_unit == "seconds":
            gap = (round(gap[0] * video.fps), round(gap[1] * video.fps))
        pairs = draw_targets(video.num_frames, rng, count, gap, str(path))
        wanted = [i for pair in pairs for i in pair if i is not None]
        frames = video.frames_at(wanted)
    return [(frames[a], frames[b] if b is not None else None) for a, b in pairs]
