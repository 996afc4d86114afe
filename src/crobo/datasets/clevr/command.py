"""`crobo data clevr`: CLEVR-style videos rendered with MuJoCo, with per-frame object labels.

    crobo data clevr --out data/clevr --videos 24 --frames 48 --size 128
    crobo data clevr --out data/clevr --videos 24 --frames 48 --size 128   # again: reused

The work is `generate.generate`; this module parses and prints.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from crobo.datasets.clevr.generate import generate
from crobo.datasets.clevr.labels import read_meta
from crobo.datasets.clevr.output import ClevrArgs


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="crobo data clevr",
        description="Generate CLEVR-style videos (MuJoCo, no download) with per-frame object "
        "labels: "
        "DIR/videos/*.mp4, DIR/labels/*.json, DIR/meta.json.",
    )
    parser.add_argument(
        "--out", required=True, type=Path, help="output folder (new, empty or an earlier clevr set)"
    )
    d = ClevrArgs()  # the defaults
    parser.add_argument("--videos", type=int, default=d.videos)
    parser.add_argument("--frames", type=int, default=d.frames, help="frames per video")
    parser.add_argument("--size", type=int, default=d.size, help="image side in pixels (even)")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--fps", type=float, default=d.fps)
    parser.add_argument("--min-objects", type=int, default=d.min_objects)
    parser.add_argument("--max-objects", type=int, default=d.max_objects)
    parser.add_argument("--no-shadows", action="store_true", help="render without shadows (faster)")
    parser.add_argument(
        "--test-fraction", type=float, default=d.test_fraction, help="share of test videos"
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="parallel processes (output does not depend on it)"
    )
    parser.add_argument(
        "--force", action="store_true", help="write into a non-empty folder that is not a clevr set"
    )
    parser.add_argument("--no-progress", action="store_true")
    a = parser.parse_args(argv)
    start = time.perf_counter()
    args = ClevrArgs(
        videos=a.videos,
        frames=a.frames,
        size=a.size,
        seed=a.seed,
        fps=a.fps,
        min_objects=a.min_objects,
        max_objects=a.max_objects,
        shadows=not a.no_shadows,
        test_fraction=a.test_fraction,
    )
    out = generate(a.out, args, a.workers, a.force, progress=not a.no_progress)
    meta = read_meta(out)
    count = len(meta["videos"])
    print(
        f"{out}: {count} video{'s' if count != 1 else ''} ({len(meta['split']['train'])} train, "
        f"{len(meta['split']['test'])} test), {a.frames} frames at {a.size}x{a.size}, "
        f"{time.perf_counter() - start:.1f} s"
    )
    return 0
