"""`crobo data index`, `crobo data prepare` and `crobo data verify`: the video data commands.

    crobo data index data/k400/train --workers 16
    crobo data index data/k400 --kind kinetics --annotations data/k400/train.csv --split train \
        --out runs/k400-index.json
    crobo data prepare /data/k400/train /data/k400-224/train --workers 16   # short side 224
    crobo data prepare /data/k400/train /data/k400-shards --format shards  # JPEG frames in tars
    crobo data verify /data/k400-shards --bad-list runs/k400-bad.tsv        # read every frame
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

from crobo.data import manifest
from crobo.data import prepare as reencode
from crobo.data.sources import DataConfig, build_source
from crobo.errors import ConfigError, DataError


def index_main(argv: list[str]) -> int:
    """``crobo data index``: build or refresh a video manifest."""
    parser = argparse.ArgumentParser(
        prog="crobo data index", description=manifest.__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "src", help="a folder of videos, a list file, or (--kind kinetics) the Kinetics root"
    )
    parser.add_argument(
        "--kind",
        choices=["video_folder", "list", "kinetics"],
        default=None,
        help="default: video_folder for a folder, list for a file",
    )
    parser.add_argument("--annotations", help="Kinetics annotation CSV (with --kind kinetics)")
    parser.add_argument("--split", help="Kinetics split to index (train, val, ...)")
    parser.add_argument(
        "--out", help=f"the manifest file (.json or .csv); default SRC/{manifest.MANIFEST_NAME}"
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument(
        "--full", action="store_true", help="decode every frame (slow, finds mid-file damage)"
    )
    args = parser.parse_args(argv)
    if not Path(args.src).exists():
        raise DataError(
            f"{args.src} does not exist; give a folder of videos, a list file or the Kinetics root"
        )
    kind = args.kind or ("video_folder" if Path(args.src).is_dir() else "list")
    cfg = DataConfig(source=kind, path=args.src, annotations=args.annotations, split=args.split)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the summary below reports missing files
        source = build_source(cfg).source  # the listed files, before any index
    out = Path(args.out) if args.out else manifest.default_path(source.home)
    start = time.monotonic()
    entries = manifest.build(source.paths, out, workers=args.workers, full=args.full)
    broken: dict[str, int] = {}
    for entry in entries.values():
        if entry.status != "ok":
            broken[entry.reason] = broken.get(entry.reason, 0) + 1
            print(f"broken: {entry.error}")
    frames = sum(e.frames for e in entries.values())
    missing = source.known_bad.get("missing", 0)
    print(
        f"indexed {len(entries)} files in {time.monotonic() - start:.1f} s: "
        f"{len(entries) - sum(broken.values())} ok, {frames} frames"
        + "".join(f", {n} {reason}" for reason, n in sorted(broken.items()))
        + (f", {missing} listed but missing" if missing else "")
        + f" -> {out}"
    )
    return 0


def prepare_main(argv: list[str]) -> int:
    """``crobo data prepare``: re-encode a video folder for fast sampling, or (--format shards)
    write any source's frames as JPEG shards."""
    parser = argparse.ArgumentParser(
        prog="crobo data prepare", description=reencode.__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "src",
        help="folder of videos (searched recursively); with --format shards any source: "
        "--kind says which",
    )
    parser.add_argument("dst", help="output folder (mirrors SRC; must lie outside it)")
    parser.add_argument(
        "--format",
        choices=["mp4", "shards"],
        default="mp4",
        help="mp4: H.264 with frequent keyframes (default); shards: JPEG frames in tar shards "
        "with an offset index, one read + one decode per frame (crobo.data.shards)",
    )
    parser.add_argument(
        "--short-side",
        type=int,
        default=224,
        help="short side in pixels (default 224, the official CroBo code's make_224scale.py)",
    )
    parser.add_argument(
        "--no-upscale",
        action="store_true",
        help="keep videos whose short side is already smaller (the official script scales up)",
    )
    parser.add_argument("--keyint", type=int, default=16, help="mp4: a keyframe every K frames")
    parser.add_argument(
        "--crf", type=int, default=23, help="mp4: x264 quality (lower = better, larger)"
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument(
        "--preset", default="veryfast", choices=reencode.PRESETS, help="mp4: x264 speed preset"
    )
    shards = parser.add_argument_group("--format shards")
    shards.add_argument(
        "--kind",
        choices=["video_folder", "kinetics", "list", "frames", "images"],
        default=None,
        help="what SRC is, as data.source (default: video_folder for a folder, list for a file)",
    )
    shards.add_argument("--annotations", help="Kinetics annotation CSV (with --kind kinetics)")
    shards.add_argument("--split", help="Kinetics split (train, val, ...)")
    shards.add_argument("--quality", type=int, default=90, help="JPEG quality (default 90)")
    shards.add_argument(
        "--every",
        type=int,
        default=1,
        help="keep every K-th frame (default 1: all, the recipe's sampling unchanged)",
    )
    shards.add_argument("--clips-per-shard", type=int, default=64, help="clips per tar file")
    args = parser.parse_args(argv)
    if args.format == "shards":
        return _prepare_shards(args)
    if args.kind not in (None, "video_folder"):
        raise ConfigError(
            f"--kind {args.kind} needs --format shards; --format mp4 re-encodes a folder of videos"
        )
    if args.short_side < 16 or args.keyint < 1 or not 0 <= args.crf <= 51:
        raise ConfigError("need --short-side >= 16, --keyint >= 1 and 0 <= --crf <= 51")
    settings = reencode.EncodeSettings(
        short_side=args.short_side,
        upscale=not args.no_upscale,
        keyint=args.keyint,
        crf=args.crf,
        preset=args.preset,
    )
    start = time.monotonic()
    result = reencode.prepare(args.src, args.dst, settings, workers=args.workers)
    print(
        f"re-encoded {result['done']} videos, skipped {result['skipped']} already done, "
        f"{result['failed']} failed, in {time.monotonic() - start:.1f} s -> {args.dst}"
    )
    if result["failed"] and not result["done"] and not result["skipped"]:
        raise DataError(
            f"no video under {args.src} could be re-encoded; first error: {result['errors'][0]}"
        )
    return 0


def _prepare_shards(args: argparse.Namespace) -> int:
    from crobo.data.shard_writer import ShardSettings, prepare_shards

    if not Path(args.src).exists():
        raise DataError(f"{args.src} does not exist; give a folder, a list file or a Kinetics root")
    kind = args.kind or ("video_folder" if Path(args.src).is_dir() else "list")
    settings = ShardSettings(
        args.short_side, not args.no_upscale, args.quality, args.every, args.clips_per_shard
    )
    cfg = DataConfig(source=kind, path=args.src, annotations=args.annotations, split=args.split)
    source = build_source(cfg).source  # the listed clips (missing files warned about)
    root = Path(args.src) if Path(args.src).is_dir() else Path(args.src).parent
    start = time.monotonic()
    result = prepare_shards(source, root, args.dst, settings, workers=args.workers)
    seconds = time.monotonic() - start
    clips = max(result["clips"], 1)
    print(
        f"wrote {result['written']} shards, kept {result['kept']} already done: "
        f"{result['clips']} clips, {result['frames']} frames, {result['broken']} left out as "
        f"broken, {result['bytes'] / 1e6:.1f} MB ({result['bytes'] / clips / 1e6:.2f} MB a "
        f"clip), in {seconds:.1f} s -> {args.dst}"
    )
    if not result["clips"]:
        raise DataError(f"no clip of {args.src} could be prepared; see the errors above")
    return 0


def verify_main(argv: list[str]) -> int:
    """``crobo data verify``: read every frame of a shard folder; exit 1 if any clip is broken."""
    from crobo.data import shard_verify

    parser = argparse.ArgumentParser(
        prog="crobo data verify",
        description="Read every index entry and every frame of a folder written by `crobo data "
        "prepare --format shards`, check them against the index, the frame table and the tar "
        "headers, and list the broken clips. Exits 0 when every clip is intact, 1 when one is "
        "broken or the folder cannot be opened. Nothing in DIR is modified.",
    )
    parser.add_argument("dir", metavar="DIR", help="the shard folder (holding crobo-shards.json)")
    parser.add_argument(
        "--decode",
        action="store_true",
        help="also decode every JPEG and check its size against the index (CPU-bound: use "
        "--workers); without it the bytes, JPEG markers and tar headers are checked",
    )
    parser.add_argument(
        "--bad-list",
        metavar="FILE",
        help="write the broken clips to FILE, one a line: name, shard, reason, detail "
        "(tab-separated, a '#' header line; written even when none is broken); outside DIR",
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    args = parser.parse_args(argv)
    root = Path(args.dir).expanduser().resolve()
    bad_list = Path(args.bad_list).expanduser() if args.bad_list else None
    if bad_list is not None and (bad_list.resolve() == root or root in bad_list.resolve().parents):
        raise ConfigError(
            f"--bad-list {bad_list} lies inside {root}; verify writes nothing into the folder it "
            "checks: give a path outside it"
        )
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    result = shard_verify.verify_folder(root, decode=args.decode, workers=args.workers)
    bad = result["bad"]
    reasons: dict[str, int] = {}
    for check in bad:
        reasons[check.reason] = reasons.get(check.reason, 0) + 1
    left_out = result["left_out"]
    print(
        f"verified {result['clips']} clips in {result['seconds']:.1f} s: "
        f"{result['clips'] - len(bad)} intact, {len(bad)} broken"
        + "".join(f", {n} {reason}" for reason, n in sorted(reasons.items()))
        + f"; {result['frames']} frames, {result['bytes'] / 1e6:.1f} MB of JPEG read"
        + (" and decoded" if args.decode else "")
        + (
            f"; {sum(left_out.values())} clips were left out at preparation ("
            + ", ".join(f"{n} {reason}" for reason, n in sorted(left_out.items()))
            + ", listed in the index)"
            if left_out
            else ""
        )
    )
    if bad_list is not None:
        shard_verify.write_bad_list(bad_list, result["source"], bad)
        print(f"{len(bad)} broken clips listed in {bad_list}")
    return 1 if bad else 0
