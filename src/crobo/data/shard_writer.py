"""Writing the shard format (crobo.data.shards) from any clip source crobo reads.

The clips are split, in the source's order, into shards of `clips_per_shard` clips; one process
per core writes whole shards. A shard is written under a temporary name and renamed when
complete, then its part of the index (a sidecar `shard-NNNNN.json`); a rerun after an
interruption keeps every shard whose sidecar exists and lists the same clips. The index and the
frame table are written last, from the sidecars. A clip that fails to decode is left out and
listed in the index with its reason (the reader counts it as broken); nothing of it is written.

    crobo data prepare /data/k400/train /data/k400-shards --format shards --workers 16
    crobo data prepare /data/k400 /data/k400-shards --format shards --kind kinetics \
        --annotations /data/k400/train.csv --split train
"""

from __future__ import annotations

import io
import json
import multiprocessing
import os
import tarfile
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from crobo.data import shards
from crobo.data.files import load_rgb
from crobo.data.image_sources import FrameFolderSource, ImageFolderSource
from crobo.data.prepare import output_size
from crobo.data.sources import VideoFilesSource
from crobo.data.video import BadClipError, VideoReader
from crobo.errors import ConfigError, DataError


@dataclass(frozen=True)
class ShardSettings:
    """How frames are stored.

    Args:
        short_side: the frames' short side (224: the official make_224scale.py's rule).
        upscale: scale smaller frames up to short_side too (as make_224scale.py does).
        quality: JPEG quality.
        every: keep every k-th frame (1 = all: the recipe's sampling unchanged).
        clips_per_shard: clips per tar file.
    """

    short_side: int = 224
    upscale: bool = True
    quality: int = 90
    every: int = 1
    clips_per_shard: int = 64

    def __post_init__(self) -> None:
        if self.short_side < 16 or self.every < 1 or self.clips_per_shard < 1:
            raise ConfigError("need --short-side >= 16, --every >= 1 and --clips-per-shard >= 1")
        if not 1 <= self.quality <= 100:
            raise ConfigError(f"--quality must lie in [1, 100], got {self.quality}")


# A clip to prepare: (name for the index, kind, the file or the frame files).
Clip = tuple[str, str, list[str]]


def clips_of(source, root: Path) -> list[Clip]:
    """The clips of an (unwrapped) crobo source, named relative to `root` where they lie in it."""

    def name(path: str) -> str:
        p = Path(path)
        return str(p.relative_to(root)) if root in p.parents else str(p)

    if isinstance(source, FrameFolderSource):
        return [
            (name(folder), "frames", files)
            for folder, files in zip(source.folders, source.frame_files)
        ]
    if isinstance(source, ImageFolderSource):
        return [(name(p), "image", [p]) for p in source.paths]
    if isinstance(source, VideoFilesSource):  # a folder, a list file, a Kinetics CSV
        return [(name(p), "video", [p]) for p in source.paths]
    raise ConfigError(
        f"shards are written from video files, frame folders or images, not from "
        f"{type(source).__name__}"
    )


def _frames_of(clip: Clip, settings: ShardSettings):
    """(fps or None, iterator of (H, W, 3) uint8 frames at the stored size, every k-th)."""
    _, kind, files = clip
    if kind == "video":
        reader = VideoReader(files[0])

        def decoded():
            av = reader._av
            try:
                width, height = output_size(
                    reader.width, reader.height, settings.short_side, settings.upscale
                )
                for i, frame in enumerate(reader._container.decode(reader._stream)):
                    if i % settings.every == 0:
                        # ffmpeg's scale filter default (bicubic), as make_224scale.py resizes
                        yield frame.reformat(
                            width, height, "rgb24", interpolation="BICUBIC"
                        ).to_ndarray()
            except av.FFmpegError as err:
                raise BadClipError(files[0], "decode_error", f"decoding stopped: {err}") from err
            finally:
                reader.close()

        return reader.fps, decoded()

    from PIL import Image

    def loaded():
        for path in files[:: settings.every]:
            image = load_rgb(path)
            h, w = image.shape[:2]
            size = output_size(w, h, settings.short_side, settings.upscale)
            if size != (w, h):
                image = np.asarray(Image.fromarray(image).resize(size, Image.BICUBIC))
            yield image

    return None, loaded()


def encode_clip(clip: Clip, settings: ShardSettings) -> tuple[dict, list[bytes]]:
    """A clip's index record (without its place in a shard) and its frames as JPEG bytes."""
    jpeg = shards.import_simplejpeg()
    fps, frames = _frames_of(clip, settings)
    blobs, shape = [], None
    for image in frames:
        shape = image.shape
        blobs.append(
            jpeg.encode_jpeg(
                np.ascontiguousarray(image),
                quality=settings.quality,
                colorspace="RGB",
                colorsubsampling="420",
            )
        )
    if not blobs:
        raise BadClipError(clip[2][0], "empty", "the clip has no frames")
    record = {"name": clip[0], "frames": len(blobs), "fps": fps}
    record.update(width=int(shape[1]), height=int(shape[0]))
    return record, blobs


def _sidecar(out: Path, shard: int) -> Path:
    return out / f"shard-{shard:05d}.json"


def _shard_name(shard: int) -> str:
    return f"shard-{shard:05d}.tar"


def write_shard(job: tuple[Path, int, list[Clip], ShardSettings]) -> tuple[int, list[str]]:
    """Write one shard and its sidecar; returns (shard, errors of the clips left out)."""
    out, shard, clips, settings = job
    final = out / _shard_name(shard)
    tmp = out / f".{final.name}.{os.getpid()}.partial"
    records, broken = [], []
    try:
        with tarfile.open(tmp, "w", format=tarfile.USTAR_FORMAT) as tar:
            for c, clip in enumerate(clips):
                try:
                    record, blobs = encode_clip(clip, settings)
                except BadClipError as err:
                    broken.append({"name": clip[0], "reason": err.reason, "error": str(err)})
                    continue
                spans = []
                for f, blob in enumerate(blobs):
                    info = tarfile.TarInfo(f"{c:06d}/{f:06d}.jpg")
                    info.size = len(blob)
                    tar.addfile(info, io.BytesIO(blob))
                    # the data sits before the 512-byte padding that ends the member
                    start = tar.offset - -(-len(blob) // tarfile.BLOCKSIZE) * tarfile.BLOCKSIZE
                    spans.append((start, len(blob)))
                records.append({**record, "spans": spans})
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, final)
    side = {"clips": [c[0] for c in clips], "records": records, "broken": broken}
    side_tmp = _sidecar(out, shard).with_suffix(".json.partial")
    side_tmp.write_text(json.dumps(side))
    os.replace(side_tmp, _sidecar(out, shard))
    return shard, [b["error"] for b in broken]


SIDECAR_KEYS = ("clips", "records", "broken")


def read_sidecar(path: Path) -> dict:
    """A shard's sidecar, checked: a DataError naming the file when it does not parse or lacks
    a key (sidecars are written atomically, so either means the file was damaged)."""
    try:
        side = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DataError(f"{path} cannot be read as a shard's sidecar: {err}") from err
    missing = [k for k in SIDECAR_KEYS if not isinstance(side, dict) or k not in side]
    if missing:
        raise DataError(f"{path} is not a shard's sidecar: it lacks {', '.join(missing)}")
    return side


def _done(out: Path, shard: int, clips: list[Clip]) -> bool:
    path = _sidecar(out, shard)
    if not path.is_file() or not (out / _shard_name(shard)).is_file():
        return False
    try:
        listed = read_sidecar(path)["clips"]
    except DataError as err:  # the shard is written again from the source: nothing is lost
        warnings.warn(f"{err}; writing shard {shard} again", stacklevel=2)
        return False
    if listed != [c[0] for c in clips]:
        raise DataError(
            f"{path} lists other clips than this run would put in shard {shard}: the source "
            f"changed since {out} was written; prepare into a new folder"
        )
    return True


def write_index(out: Path, plan: list[list[Clip]], settings: ShardSettings, where: str) -> dict:
    """Merge the sidecars into crobo-shards.json and the frame table; returns the index."""
    clips, broken, table, first = [], [], [], 0
    for shard in range(len(plan)):
        side = read_sidecar(_sidecar(out, shard))
        broken += side["broken"]
        for record in side["records"]:
            spans = np.asarray(record.pop("spans"), np.int64).reshape(-1, 2)  # (frames, 2)
            clips.append({**record, "shard": shard, "first": first})
            table.append(spans)
            first += len(spans)
    frames = np.concatenate(table) if table else np.zeros((0, 2), np.int64)  # (F, 2)
    tmp = out / f".{shards.FRAMES_NAME}.partial"
    with open(tmp, "wb") as handle:
        np.save(handle, frames)
    os.replace(tmp, out / shards.FRAMES_NAME)
    index = {
        "format": shards.FORMAT,
        "version": shards.VERSION,
        "source": where,
        **asdict(settings),
        "shards": [_shard_name(s) for s in range(len(plan))],
        "clips": clips,
        "broken": broken,
    }
    tmp = out / f".{shards.INDEX_NAME}.partial"
    tmp.write_text(json.dumps(index))
    os.replace(tmp, out / shards.INDEX_NAME)
    return index


def prepare_shards(
    source,
    root: str | Path,
    out: str | Path,
    settings: ShardSettings,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Write the clips of `source` (a crobo source, unwrapped; names relative to `root`) as
    shards into `out`. Returns counts: clips, frames, broken, shards written / kept, bytes."""
    from tqdm import tqdm

    shards.import_simplejpeg()  # fail before any work
    out = Path(out).expanduser().resolve()
    root = Path(root).expanduser().resolve()
    if out == root or out in root.parents or (root.is_dir() and root in out.parents):
        raise ConfigError(f"the output folder {out} must lie outside the source {root}")
    out.mkdir(parents=True, exist_ok=True)
    clips = clips_of(source, root)
    n = settings.clips_per_shard
    plan = [clips[i : i + n] for i in range(0, len(clips), n)]
    todo = [(out, s, part, settings) for s, part in enumerate(plan) if not _done(out, s, part)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    bar = tqdm(
        total=len(todo),
        desc=f"writing shards ({workers} proc)",
        unit="shard",
        disable=not progress or not todo,
        dynamic_ncols=True,
    )
    pool = multiprocessing.get_context("spawn").Pool(workers) if workers > 1 else None
    try:
        for _, errors in pool.imap_unordered(write_shard, todo) if pool else map(write_shard, todo):
            for error in errors:
                bar.write(f"left out: {error}")
            bar.update()
    finally:
        if pool:
            pool.terminate()
        bar.close()
    index = write_index(out, plan, settings, str(root))
    size = sum((out / name).stat().st_size for name in index["shards"])
    return {
        "clips": len(index["clips"]),
        "frames": sum(c["frames"] for c in index["clips"]),
        "broken": len(index["broken"]),
        "written": len(todo),
        "kept": len(plan) - len(todo),
        "bytes": size,
    }
