"""Video inputs for the analyses: find clips, read their first frames, and decode ahead of the
encoder.

    # video files, frame folders, DAVIS roots
    clips = find_clips(["demo.mp4", "DAVIS/", "frames/bear"])
    for chunk in prefetch(iter_chunks(clips, frames=50, batch=25, min_frames=50)):
        # a background thread decodes ahead
        ...

A DAVIS root (a folder with `ImageSets/2017/<split>.txt`) gives the listed videos'
`JPEGImages/480p/<name>/` folders; MOSE-style roots (`JPEGImages/<video>/`) and any folder of
videos or frame folders are searched recursively.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crobo.data.files import IMAGE_EXTENSIONS, load_rgb
from crobo.data.video import VIDEO_EXTENSIONS, BadClipError, VideoReader
from crobo.errors import DataError


@dataclass(frozen=True)
class Clip:
    """One video: a file or a folder of frames (file-name order)."""

    name: str
    path: Path
    files: tuple[Path, ...] = ()  # frame files; empty for a video file

    @property
    def is_video(self) -> bool:
        return not self.files

    def num_frames(self) -> int:
        if self.files:
            return len(self.files)
        with VideoReader(self.path) as video:
            return video.num_frames


def _images(folder: Path) -> list[Path]:
    return sorted(
        p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS
    )


def _davis(root: Path, split: str) -> list[Clip]:
    listing = root / "ImageSets" / "2017" / f"{split}.txt"
    base = root / "JPEGImages" / "480p"
    names = [n.strip() for n in listing.read_text().splitlines() if n.strip()]
    clips, missing = [], []
    for name in names:
        folder = base / name
        files = _images(folder) if folder.is_dir() else []
        (clips.append(Clip(name, folder, tuple(files))) if files else missing.append(name))
    if missing:
        raise DataError(
            f"{listing} lists {len(missing)} videos without frames under {base}: "
            f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}; complete the DAVIS "
            "download"
        )
    return clips


def _search(root: Path) -> list[Clip]:
    clips = []
    for folder in sorted([root, *(p for p in root.rglob("*") if p.is_dir())]):
        files = _images(folder)
        if files:
            clips.append(
                Clip(
                    str(folder.relative_to(root)) if folder != root else folder.name,
                    folder,
                    tuple(files),
                )
            )
        for video in sorted(
            p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_EXTENSIONS
        ):
            clips.append(Clip(str(video.relative_to(root)), video))
    return clips


def find_clips(paths: Iterable[str | Path], davis_split: str = "val") -> list[Clip]:
    """Every clip under the given paths (see module docstring); names are unique."""
    clips: list[Clip] = []
    for raw in paths:
        path = Path(raw)
        if path.is_file():
            if path.suffix.lower() not in VIDEO_EXTENSIONS:
                raise DataError(
                    f"{path} is not a video file ({', '.join(VIDEO_EXTENSIONS)}); give videos, "
                    "frame folders or a DAVIS root"
                )
            clips.append(Clip(path.name, path))
        elif (path / "ImageSets" / "2017" / f"{davis_split}.txt").is_file():
            clips.extend(_davis(path, davis_split))
        elif path.is_dir():
            found = _search(path)
            if not found:
                raise DataError(
                    f"{path} holds no videos ({', '.join(VIDEO_EXTENSIONS)}) and no frame folders"
                )
            clips.extend(found)
        else:
            raise DataError(
                f"{path} does not exist; give video files, frame folders or a DAVIS root"
            )
    seen: dict[str, int] = {}
    unique = []
    for clip in clips:
        n = seen.get(clip.name, 0)
        seen[clip.name] = n + 1
        unique.append(clip if n == 0 else Clip(f"{clip.name}#{n}", clip.path, clip.files))
    return unique


def read_frames(clip: Clip, count: int, start: int = 0) -> Iterator[np.ndarray]:
    """Frames start .. start+count-1 of a clip in order, each (H, W, 3) uint8, decoded one by
    one."""
    if clip.files:
        for path in clip.files[start : start + count]:
            yield load_rgb(path)
        return
    with VideoReader(clip.path) as video:
        yield from (video.frames_at([i])[i] for i in range(start, start + count))


@dataclass
class Chunk:
    """Up to `batch` consecutive frames of one clip; `last` closes the clip."""

    clip: int
    frames: np.ndarray  # (T, H, W, 3) uint8
    last: bool
    extra: dict = field(default_factory=dict)  # what `transform` computed in the loader thread


def iter_chunks(
    clips: list[Clip],
    frames: int,
    batch: int,
    min_frames: int = 0,
    transform: Callable[[np.ndarray], dict] | None = None,
    skipped: list[tuple[str, str]] | None = None,
    stride: int = 1,
) -> Iterator[Chunk]:
    """Chunks of the first `frames` frames (every `stride`-th of them) of each clip with at least
    `min_frames` frames.

    Clips that are too short or unreadable are left out and recorded in `skipped` as
    (name, reason). `transform(frames)` runs here too (in the loader thread under `prefetch`).
    """
    for index, clip in enumerate(clips):
        try:
            total = clip.num_frames()
            if total < max(min_frames, 2):
                if skipped is not None:
                    skipped.append((clip.name, f"{total} frames < {max(min_frames, 2)}"))
                continue
            take = min(frames, total) if frames > 0 else total
            done = 0
            buffer: list[np.ndarray] = []
            for t, frame in enumerate(read_frames(clip, take)):
                done += 1
                if t % stride == 0:
                    buffer.append(frame)
                if len(buffer) == batch or done == take:
                    if len({f.shape for f in buffer}) > 1:
                        raise BadClipError(
                            clip.path, "decode_error", "frames of different sizes in one clip"
                        )
                    if buffer:
                        stack = np.stack(buffer)  # (T, H, W, 3)
                        yield Chunk(
                            index, stack, done == take, transform(stack) if transform else {}
                        )
                    else:  # the clip's last frames all fell between strides: close it empty
                        yield Chunk(index, np.zeros((0, 1, 1, 3), np.uint8), True)
                    buffer = []
        except BadClipError as err:
            if skipped is None:
                raise
            skipped.append((clip.name, str(err)))
            yield Chunk(index, np.zeros((0, 1, 1, 3), np.uint8), True, {"broken": True})


def prefetch(items: Iterator, depth: int = 3) -> Iterator:
    """Run an iterator in a background thread, `depth` items ahead (decoding overlaps encoding).

    Exceptions raised in the thread are re-raised in the caller.
    """
    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def work() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        q.put((item, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put((done, None))
        except BaseException as err:  # handed to the consumer
            q.put((done, err))

    thread = threading.Thread(target=work, name="crobo-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item, err = q.get()
            if item is done:
                if err is not None:
                    raise err
                return
            yield item
    finally:
        stop.set()


def frames_at(clip: Clip, indices: list[int]) -> dict[int, np.ndarray]:
    """Random access: {index: (H, W, 3) uint8} for the given frame indices of a clip."""
    if clip.files:
        return {i: load_rgb(clip.files[i]) for i in set(indices)}
    with VideoReader(clip.path) as video:
        return video.frames_at(list(indices))


def image_clips(paths: Iterable[str | Path]) -> list[Clip]:
    """Still images (files, or folders searched recursively), each a one-frame clip."""
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            files.extend(
                sorted(
                    p
                    for p in path.rglob("*")
                    if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS
                )
            )
        elif path.is_file() and path.suffix.lower() in IMAGE_EXTENSIONS:
            files.append(path)
        else:
            raise DataError(
                f"{path} is neither an image ({', '.join(IMAGE_EXTENSIONS)}) nor a folder of images"
            )
    if not files:
        raise DataError(f"no images under {', '.join(map(str, paths))}")
    return [Clip(p.name, p, (p,)) for p in files]
