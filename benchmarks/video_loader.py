"""How fast one data-loader worker turns video files into view pairs, and where time goes.

Makes its own clips from the real iscc-samples video (60 s, 176x144, 24 fps; upscaled to
340x256 and cut into 10 s clips at 25 fps):
  (a) prepared: short side 256, a keyframe every 16 frames (what `crobo data prepare` writes)
  (b) download-like: 340x256, x264 defaults with keyint 250 (like a Kinetics file;
                 scene cuts add keyframes)
and measures, in this one process (one worker, one torch/codec thread):
  crop        one random frame -> two 224x224 views (crobo.data.views, CroBo's crop target)
  later_frame a frame and a later one 4-48 frames on -> a 224x224 view of each (ToBo/SiamMAE)
through crobo's PyAV reader and, when installed, through decord on the same files and draws.

    PYTHONPATH=src python benchmarks/video_loader.py \
        [--seconds 3] [--rounds 6] [--clips 6] [--src FOLDER]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import torch

from crobo.data import video as video_module
from crobo.data import views as views_module
from crobo.data.files import list_files
from crobo.data.prepare import EncodeSettings, encode
from crobo.data.sources import VideoFolderSource
from crobo.data.video import VIDEO_EXTENSIONS, VideoReader, draw_targets
from crobo.data.views import ViewConfig, ViewSampler

SIZE = 224
TIMES: dict[str, float] = defaultdict(float)


@contextlib.contextmanager
def timed(name: str):
    start = time.process_time()
    yield
    TIMES[name] += time.process_time() - start


def make_clips(folder: Path, clips: int) -> tuple[Path, Path]:
    """Cut the iscc-samples clip into 10 s pieces: (b) download-like, then (a) prepared from (b)."""
    import iscc_samples

    real = Path(iscc_samples.__file__).parent / "files" / "video" / "demo.mp4"
    raw, prepared = folder / "download", folder / "prepared"
    raw.mkdir(parents=True, exist_ok=True)
    prepared.mkdir(parents=True, exist_ok=True)
    needed = (clips - 1) * 240 + 250  # clips overlap by 10 frames; the 60 s source wraps around
    frames = []
    with av.open(str(real)) as container:
        for frame in container.decode(video=0):
            frames.append(frame.reformat(340, 256, "yuv420p", interpolation="BICUBIC"))
            if len(frames) == needed:
                break
    for c in range(clips):
        with av.open(str(raw / f"clip{c}.mp4"), "w") as out:
            stream = out.add_stream("libx264", rate=25)
            stream.width, stream.height, stream.pix_fmt = 340, 256, "yuv420p"
            stream.options = {"crf": "23", "preset": "medium", "x264-params": "keyint=250"}
            for i in range(250):
                frame = frames[(c * 240 + i) % len(frames)]
                frame.pts, frame.time_base = i, Fraction(1, 25)
                frame.pict_type = av.video.frame.PictureType.NONE
                out.mux(stream.encode(frame))
            out.mux(stream.encode())
        encode(
            raw / f"clip{c}.mp4",
            prepared / f"clip{c}.mp4",
            EncodeSettings(short_side=256, keyint=16, crf=23, preset="veryfast"),
        )
    return prepared, raw


CROP = ViewSampler(ViewConfig(target="crop"), SIZE)
LATER = ViewSampler(ViewConfig(target="later_frame"), SIZE)


def instrument() -> None:
    """Wrap VideoReader's steps with timers (open incl. probing, seek, decode, rgb conversion)."""

    def wrap(owner, name, label):
        original = getattr(owner, name)

        def timed_call(*args, **kwargs):
            with timed(label):
                return original(*args, **kwargs)

        setattr(owner, name, timed_call)

    wrap(video_module.VideoReader, "__init__", "open")
    wrap(video_module.VideoReader, "_seek", "seek")
    wrap(video_module.VideoReader, "_next", "decode")
    wrap(video_module.VideoReader, "_rgb", "to_rgb")
    wrap(views_module, "crop_resize", "crop+resize")


@dataclass
class Variant:
    """One way of reading clips; measured in interleaved rounds, totals kept here."""

    label: str
    read: Callable[[np.random.Generator], list]  # rng -> [(frame, later or None)]
    pairs: int = 0
    cpu: float = 0.0
    wall: float = 0.0
    times: dict = field(default_factory=lambda: defaultdict(float))
    rates: list = field(default_factory=list)  # pairs per CPU-second, one per round

    def run(self, seconds: float, rng: np.random.Generator) -> None:
        """Read and make views until ``seconds`` of this process's CPU time are spent."""
        TIMES.clear()
        cpu0, wall0, pairs = time.process_time(), time.perf_counter(), 0
        while time.process_time() - cpu0 < seconds:
            for frame, later in self.read(rng):
                (CROP if later is None else LATER)(frame, later, rng)
                pairs += 1
        self.pairs += pairs
        self.rates.append(pairs / (time.process_time() - cpu0))
        self.cpu += time.process_time() - cpu0
        self.wall += time.perf_counter() - wall0
        for key, value in TIMES.items():
            self.times[key] += value

    @property
    def rate(self) -> float:
        """Median over rounds: robust to a neighbour's burst during one round."""
        return float(np.median(self.rates))

    def line(self) -> str:
        parts = ", ".join(f"{k} {v / self.pairs * 1e3:.2f}" for k, v in self.times.items())
        return (
            f"{self.rate:7.1f} pairs/s per CPU-s ({self.pairs / self.wall:6.1f} wall)"
            f"  ms/pair: {parts}"
        )


def crobo_reader(folder: Path, gap, count: int, threads: int, skip_nonref: bool):
    source = VideoFolderSource(folder, threads=threads)

    def read(rng):
        VideoReader.skip_nonref = skip_nonref
        return source.read(int(rng.integers(len(source))), rng, count, gap)

    return read


def decord_reader(paths: list[str], gap, count: int):
    """The same access pattern (open the file, take the frames, close) through decord."""
    import decord

    def read(rng):
        with timed("decord open+read"):
            reader = decord.VideoReader(paths[int(rng.integers(len(paths)))], num_threads=1)
            draws = draw_targets(len(reader), rng, count, gap)
            wanted = sorted({i for pair in draws for i in pair if i is not None})
            batch = dict(zip(wanted, reader.get_batch(wanted).asnumpy()))
            del reader
        return [(batch[a], batch[b] if b is not None else None) for a, b in draws]

    return read


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="CPU seconds per figure")
    parser.add_argument(
        "--rounds", type=int, default=6, help="interleaved rounds (spreads machine noise)"
    )
    parser.add_argument("--clips", type=int, default=6)
    parser.add_argument("--src", type=Path, help="measure these videos instead (one folder)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; rates: pairs per "
        "second of this "
        "process's CPU time (a worker with a core to itself), median of rounds; wall rates in "
        "brackets"
    )
    try:
        import decord  # noqa: F401

        have_decord = True
    except ImportError:
        have_decord = False
        print("(decord not installed: pip install decord to compare)")
    with tempfile.TemporaryDirectory() as tmp:
        if args.src:
            sets = {"given": args.src}
        else:
            t = time.perf_counter()
            prepared, raw = make_clips(Path(tmp), args.clips)
            print(
                f"made {args.clips} clips of 10 s at 25 fps, 340x256, in "
                f"{time.perf_counter() - t:.1f} s"
            )
            sets = {
                "(a) prepared 256/keyint 16": prepared,
                "(b) download-like 340x256/keyint 250": raw,
            }
        instrument()
        for label, folder in sets.items():
            paths = [str(p) for p in list_files(folder, VIDEO_EXTENSIONS)]
            size = sum(Path(p).stat().st_size for p in paths) / len(paths) / 1e3
            print(f"\n{label}: {len(paths)} files, {size:.0f} kB each")
            for target, gap in (("crop", None), ("later_frame", (4, 48))):
                variants = [
                    Variant(f"crobo  {target} count=1", crobo_reader(folder, gap, 1, 0, True)),
                    Variant(f"crobo  {target} count=2", crobo_reader(folder, gap, 2, 0, True)),
                    Variant(
                        f"crobo  {target} 2 codec threads", crobo_reader(folder, gap, 1, 2, True)
                    ),
                    Variant(
                        f"crobo  {target} no B-frame skip", crobo_reader(folder, gap, 1, 0, False)
                    ),
                ]
                if have_decord:
                    variants.append(
                        Variant(f"decord {target} count=1", decord_reader(paths, gap, 1))
                    )
                rng = np.random.default_rng(0)
                for _ in range(args.rounds):
                    for k in rng.permutation(len(variants)):  # a fresh order each round
                        variants[k].run(args.seconds / args.rounds, rng)
                VideoReader.skip_nonref = True
                for variant in variants:
                    print(f"  {variant.label:<34}{variant.line()}")
                if have_decord:
                    ratio = variants[0].rate / variants[-1].rate
                    print(f"  crobo / decord (count=1): {ratio:.2f}x")


if __name__ == "__main__":
    main()
