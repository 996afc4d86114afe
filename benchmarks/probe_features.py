"""Videos/s of the probe's features pass (`embed_clips` as `crobo eval probe` runs it) with the
ViT batch gathered across videos against one video's frames per forward.

    PYTHONPATH=src python benchmarks/probe_features.py --data /path/to/clevr_set --videos 300
    PYTHONPATH=src python benchmarks/probe_features.py      # renders 64 videos into a temp dir

A probe video contributes 4 frames (8 frames, every 2nd), so before `embed_clips` gathered
frames across clips every ViT forward had a batch of 4. Measured in one run, on the same videos
and encoders (random ViT-Ti/8 at 64 px by default, as many as --encoders): `per video` passes
batch 4 (one video's frames per forward, the former behaviour), `gathered` the probe's batch
(64 frames from 16 videos). Rounds are interleaved and medians reported.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import torch

from crobo.encoders import load_encoder
from crobo.evaluation.clevr_targets import load_clevr_set
from crobo.evaluation.common import embed_clips


def render(out: Path, videos: int) -> Path:
    from crobo.cli import main

    code = main(
        ["data", "clevr", "--out", str(out), "--videos", str(videos), "--frames", "8",
         "--size", "128", "--seed", "11", "--workers", "1", "--no-progress"]
    )  # fmt: skip
    if code:
        raise SystemExit(f"rendering the benchmark's set failed ({code})")
    return out


def rate(encoders, clips, batch: int) -> float:
    traj = embed_clips(encoders, clips, 0, 0, batch=batch, progress=False, stride=2)
    return len(clips) / traj.seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, help="a `crobo data clevr` set (default: render 64)")
    p.add_argument("--videos", type=int, default=200, help="videos per measurement")
    p.add_argument("--encoders", type=int, default=2)
    p.add_argument("--spec", default="random:tiny/8@64")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or render(Path(tmp) / "clevr", 64)
        clips = [v.clip for v in load_clevr_set(data, 3, args.videos).videos][: args.videos]
        encoders = [load_encoder(args.spec, device="cpu") for _ in range(args.encoders)]
        rate(encoders, clips[:8], 64)  # warm-up
        got: dict[str, list[float]] = {"per video (batch 4)": [], "gathered (batch 64)": []}
        for _ in range(args.rounds):
            got["per video (batch 4)"].append(rate(encoders, clips, 4))
            got["gathered (batch 64)"].append(rate(encoders, clips, 64))
    print(
        f"{len(clips)} videos x 4 frames, {args.encoders} x {args.spec}, {args.threads} threads, "
        f"median of {args.rounds} interleaved rounds"
    )
    med = {k: statistics.median(v) for k, v in got.items()}
    for k, v in med.items():
        print(f"  {k:22s} {v:6.1f} videos/s  ({v * args.encoders:6.1f} encoder-videos/s)")
    print(f"  gathered / per video: {med['gathered (batch 64)'] / med['per video (batch 4)']:.2f}x")


if __name__ == "__main__":
    main()
