"""Frames/s of the straightness pipeline (decode, transform, encode) beside the bare encoder
forward.

    # ViT-S/16 at 224 px, real 176x144 clip
    PYTHONPATH=src python benchmarks/analysis.py
    PYTHONPATH=src python benchmarks/analysis.py --frames 400 --threads 2 --size small

Measured in one run, on the same encoder and frames:
- bare: the ViT alone on preprocessed (B, 3, 224, 224) batches already in memory;
- pipeline: `embed_clips` with the pixel tap as `crobo eval straightness` runs it (PyAV decode,
  resize 256 + centre crop 224 and the pixel-curvature baseline in a loader thread, the encoder
  in the main thread);
- serial: the same steps one after another in one thread (what the loader thread saves);
- loader alone: decode + transform + pixel curvature without the encoder (the overlap's ceiling).
The measurements are interleaved over rounds and medians reported (the machine is shared).
The aim is pipeline >= 80% of bare.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from crobo.encoders import load_encoder
from crobo.evaluation.clips import Clip, iter_chunks, read_frames
from crobo.evaluation.common import embed_clips
from crobo.evaluation.straightness import PixelCurvatures, RunningCurvature


def real_clip() -> Clip:
    import iscc_samples

    path = next(
        p for p in iscc_samples.videos() if p.suffix == ".mp4"
    )  # 60 s, 176x144, 24 fps, CC-BY-4.0
    return Clip(path.name, path)


def bare_rate(enc, clip: Clip, frames: int, batch: int) -> float:
    """The ViT alone on one preprocessed batch of the clip's frames, repeated `frames` / `batch`
    times."""
    x = enc.preprocess(np.stack(list(read_frames(clip, batch))))  # (B, 3, 224, 224)
    with torch.inference_mode():
        enc.vit(x)  # warm-up
        start, done = time.perf_counter(), 0
        while done < frames:
            enc.vit(x)
            done += batch
    return done / (time.perf_counter() - start)


def serial_rate(enc, clip: Clip, frames: int, batch: int) -> float:
    start, done = time.perf_counter(), 0
    run = RunningCurvature()
    with torch.inference_mode():
        for chunk in iter_chunks([clip], frames, batch):
            run.push(chunk.frames)
            enc.vit(enc.preprocess(chunk.frames))
            done += len(chunk.frames)
    return done / (time.perf_counter() - start)


def loader_rate(enc, clip: Clip, frames: int, batch: int) -> float:
    """Decode + transform + pixel curvature alone: the loader thread's work without the encoder."""
    start, done = time.perf_counter(), 0
    run = RunningCurvature()
    for chunk in iter_chunks([clip], frames, batch, transform=lambda f: {"x": enc.preprocess(f)}):
        run.push(chunk.frames)
        done += len(chunk.frames)
    return done / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="small", help="ViT size (small = ViT-S/16)")
    parser.add_argument(
        "--frames", type=int, default=200, help="frames of the clip per measurement"
    )
    parser.add_argument("--batch", type=int, default=25)
    parser.add_argument(
        "--rounds", type=int, default=3, help="interleaved rounds of the three measurements"
    )
    parser.add_argument(
        "--threads", type=int, default=0, help="torch threads (0 = torch's default)"
    )
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    enc = load_encoder(f"random:{args.size}")
    clip = real_clip()
    loader = loader_rate(enc, clip, args.frames, args.batch)
    # rounds interleave the measurements, so load changes on a shared machine hit all alike
    rows = []
    for _ in range(args.rounds):
        bare = bare_rate(enc, clip, args.frames, args.batch)
        pixels = PixelCurvatures()
        traj = embed_clips([enc], [clip], args.frames, 0, args.batch, False, tap=pixels)
        pipe = traj.frames / traj.seconds
        serial = serial_rate(enc, clip, args.frames, args.batch)
        rows.append((bare, pipe, serial))
    b, p, s = (float(np.median(c)) for c in zip(*rows))
    ratio = float(np.median([r[1] / r[0] for r in rows]))
    ratio_serial = float(np.median([r[2] / r[0] for r in rows]))
    print(
        f"ViT-{args.size[0].upper()}/16 at 224 px, batch {args.batch}, {args.frames} frames of "
        f"{clip.name} "
        f"(176x144), torch threads {torch.get_num_threads()}, {args.rounds} interleaved rounds "
        "(medians)"
    )
    print(f"bare forward     {b:7.1f} frames/s  rounds: {', '.join(f'{r[0]:.1f}' for r in rows)}")
    print(
        f"pipeline         {p:7.1f} frames/s  = {ratio:.0%} of bare  (decode + transform in a "
        "thread)"
    )
    print(
        f"serial           {s:7.1f} frames/s  = {ratio_serial:.0%} of bare  (one thread, for "
        "reference)"
    )
    print(
        f"loader alone     {loader:7.1f} frames/s  (decode + resize/crop + pixel curvature, no "
        "encoder)"
    )


if __name__ == "__main__":
    main()
