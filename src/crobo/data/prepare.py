"""Re-encode videos for fast random frame access: small short side, frequent keyframes.

A frame is reached by decoding from the keyframe before it, so a Kinetics download (a
keyframe every ~250 frames, 340x256 or larger) costs far more per sampled frame than the
same clip with a keyframe every 16 frames. The default size is the official CroBo code's
(KoreanChirs/CroBo `pretraining/data_preprocessing/make_224scale.py`): the short side scaled to
224, smaller videos scaled up too, the long side truncated to an even number as its ffmpeg
filter does, so the paper's recipe sees the frames it saw. Outputs mirror the source tree as
H.264 ``.mp4`` (video only; the official script keeps x264's defaults, a keyframe every ~250
frames, and the audio); originals are never touched. Each output is written under a temporary
name and renamed when complete, so an interrupted run resumes by skipping finished files.

    crobo data prepare /data/k400/train /data/k400-224/train --workers 16
"""

from __future__ import annotations

import glob
import multiprocessing
import os
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from crobo.data.files import list_files, process_alive
from crobo.data.video import VIDEO_EXTENSIONS, BadClipError, VideoReader
from crobo.errors import ConfigError, DataError

PRESETS = (
    "ultrafast",
    "superfast",
    "veryfast",
    "faster",
    "fast",
    "medium",
    "slow",
    "slower",
    "veryslow",
)


@dataclass(frozen=True, kw_only=True)
class EncodeSettings:
    """How outputs are encoded (libx264, yuv420p). Keyword-only: a field added later cannot
    shift the meaning of positional arguments."""

    short_side: int = 224  # the official make_224scale.py's side
    upscale: bool = True  # scale smaller inputs up to short_side too, as make_224scale.py does
    keyint: int = 16  # a keyframe exactly every `keyint` frames (no scene-cut keyframes)
    crf: int = 23
    preset: str = "veryfast"


def x264_params(settings: EncodeSettings) -> str:
    """Encoder settings chosen for cheap random access.

    A keyframe exactly every ``keyint`` frames (no scene-cut ones). Three B-frames in a
    fixed pattern that no frame refers to (no B-pyramid): the reader skips them undecoded
    on the way to a target, so reaching a frame decodes about a quarter of the group.
    CAVLC instead of CABAC: faster entropy decoding. Measured on 340x256 clips
    (benchmarks/video_loader.py clips, CRF 23): 2.5 vs 4.2-4.5 ms per sampled frame
    against x264's defaults, +6% size, -0.5 dB PSNR; deblocking stays on (x264's
    ``fastdecode`` tune also drops it: a little faster again, visibly blockier).
    """
    return (
        f"keyint={settings.keyint}:min-keyint={settings.keyint}:scenecut=0"
        ":bframes=3:b-pyramid=none:b-adapt=0:cabac=0"
    )


def output_size(width: int, height: int, short_side: int, upscale: bool = True) -> tuple[int, int]:
    """(width, height) with the short side ``short_side`` (a smaller input kept as it is unless
    ``upscale``) and the long side scaled alike and truncated to an even number, as the ffmpeg
    filter of make_224scale.py computes it (``trunc(oh*a/2)*2``)."""
    short = min(width, height)
    if short <= short_side and not upscale:
        side = short
    else:
        side = short_side
    side -= side % 2

    def long_side(length: int) -> int:
        return max(2, int(length * side / short / 2) * 2)

    if width >= height:
        return long_side(width), side
    return side, long_side(height)


def encode(src: str | Path, dst: str | Path, settings: EncodeSettings) -> int:
    """Re-encode ``src`` to ``dst`` (an .mp4, written in place); returns the frame count.

    Raises BadClipError when the source cannot be decoded.
    """
    import av
    from av.video.frame import PictureType

    with VideoReader(src) as reader:
        container, stream = reader._container, reader._stream
        width, height = output_size(
            reader.width, reader.height, settings.short_side, settings.upscale
        )
        rate = Fraction(
            stream.average_rate
            or stream.guessed_rate
            or Fraction(reader.fps).limit_denominator(1001)
        )
        frames = 0
        with av.open(str(dst), "w") as out:
            video = out.add_stream("libx264", rate=rate)
            video.width, video.height, video.pix_fmt = width, height, "yuv420p"
            video.options = {
                "crf": str(settings.crf),
                "preset": settings.preset,
                "x264-params": x264_params(settings),
                "threads": "1",  # one process per core does the parallel work
            }
            try:
                for frame in container.decode(stream):
                    small = frame.reformat(width, height, "yuv420p", interpolation="AREA")
                    small.pts, small.time_base = frames, 1 / rate
                    small.pict_type = (
                        PictureType.NONE
                    )  # keyframes where keyint says, not where the source had them
                    out.mux(video.encode(small))
                    frames += 1
            except av.FFmpegError as err:
                raise BadClipError(
                    src, "decode_error", f"decoding stopped after frame {frames}: {err}"
                ) from err
            if frames == 0:
                raise BadClipError(src, "empty", "the video stream has no frames")
            out.mux(video.encode())
    return frames


def _remove_stale_partials(final: Path) -> None:
    """Delete temporary outputs for ``final`` left by processes that no longer run.

    Only ``.{stem}.{pid}.partial.mp4`` is ``final``'s: the glob also matches the temporaries of a
    longer name (``.a.b.123.partial.mp4`` is ``a.b.mp4``'s, not ``a.mp4``'s), which are left.
    """
    for leftover in final.parent.glob(f".{glob.escape(final.stem)}.*.partial.mp4"):
        pid = leftover.name[len(final.stem) + 2 : -len(".partial.mp4")]
        if pid.isdigit() and not process_alive(int(pid)):
            leftover.unlink(missing_ok=True)


def _job(job: tuple[str, str, EncodeSettings]) -> tuple[str, str]:
    """Encode one file to a temporary name, then rename; returns (src, error or '').

    The temporary name holds the process id: two runs writing into one folder (a rerun
    started while an old one still works) never write into the same file.
    """
    src, dst, settings = job
    final = Path(dst)
    final.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_partials(final)
    tmp = final.with_name(f".{final.stem}.{os.getpid()}.partial.mp4")
    try:
        encode(src, tmp, settings)
    except (BadClipError, OSError) as err:
        tmp.unlink(missing_ok=True)
        return src, str(err)
    os.replace(tmp, final)
    return src, ""


def plan(src_root: Path, dst_root: Path) -> list[tuple[str, str]]:
    """(source, output) pairs for every video under ``src_root``, mirrored under ``dst_root``."""
    pairs: dict[str, str] = {}
    for path in list_files(src_root, VIDEO_EXTENSIONS):
        out = str((dst_root / path.relative_to(src_root)).with_suffix(".mp4"))
        if out in pairs:
            raise ConfigError(
                f"{pairs[out]} and {path} would both become {out}; rename one of them"
            )
        pairs[out] = str(path)
    return [(src, out) for out, src in pairs.items()]


def prepare(
    src_root: str | Path,
    dst_root: str | Path,
    settings: EncodeSettings,
    workers: int | None = None,
    progress: bool = True,
) -> dict[str, int | list[str]]:
    """Re-encode every video under ``src_root`` not yet present under ``dst_root``.

    Returns counts (``done``, ``skipped`` as already finished, ``failed``) and ``errors``.
    """
    from tqdm import tqdm

    src_root, dst_root = Path(src_root).resolve(), Path(dst_root).resolve()
    if not src_root.is_dir():
        raise DataError(f"source folder {src_root} does not exist")
    if dst_root == src_root or src_root in dst_root.parents:
        raise ConfigError(
            f"the output folder {dst_root} must lie outside the source folder {src_root}"
        )
    pairs = plan(src_root, dst_root)
    if not pairs:
        raise DataError(f"no video files ({', '.join(VIDEO_EXTENSIONS)}) under {src_root}")
    todo = [(s, d, settings) for s, d in pairs if not Path(d).exists()]
    errors: list[str] = []
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    bar = tqdm(
        total=len(todo),
        desc=f"re-encoding ({workers} proc)",
        unit="video",
        disable=not progress or not todo,
        dynamic_ncols=True,
    )
    pool = (
        multiprocessing.get_context("spawn").Pool(workers)
        if workers > 1 and len(todo) > 1
        else None
    )
    try:
        for _src, error in pool.imap_unordered(_job, todo) if pool else map(_job, todo):
            if error:
                errors.append(error)
                bar.write(f"failed: {error}")
            bar.update()
    finally:
        if pool:
            pool.terminate()
        bar.close()
    return {
        "done": len(todo) - len(errors),
        "skipped": len(pairs) - len(todo),
        "failed": len(errors),
        "errors": errors,
    }
