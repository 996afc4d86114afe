"""`crobo eval straightness|recon|probe` and `crobo compare`: the analyses' commands.

    crobo eval straightness --encoder runs/crobo --encoder random:small --videos DAVIS/ \
        --out out/straight
    crobo eval recon --encoder runs/crobo --videos clip.mp4 --out out/recon
    crobo eval probe --encoder runs/crobo --data data/clevr --out out/probe --controls
    crobo compare --encoders runs/crobo random:small --videos DAVIS/ --data data/clevr \
        --out out/compare

Each command parses its arguments, checks them, calls its analysis module and prints a summary;
the analyses themselves (straightness.run, recon.run, probe.run, report.compare) take typed
arguments.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from crobo.errors import CroboError
from crobo.evaluation import controls as ctl
from crobo.evaluation import probe, recon, report, straightness
from crobo.evaluation.ceiling import CeilingRecipe
from crobo.evaluation.clips import find_clips, image_clips
from crobo.evaluation.common import load_encoders, prepare_out
from crobo.evaluation.probe_metrics import PROBES

SPEC_HELP = (
    "run folder, checkpoint, .safetensors, local-dir:PATH, hf-hub:ORG/NAME[@REVISION], "
    "DINOv2/MAE file or random:<size>[-<blocks>][/<patch>@<side>][:<seed>]"
)


def _parser(prog: str, module) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog=prog, description=module.__doc__.split("\n\n")[0])


def add_encoder_args(parser: argparse.ArgumentParser, required: bool = True) -> None:
    """--encoder SPEC (repeatable), --device, --threads."""
    parser.add_argument(
        "--encoder",
        action="append",
        required=required,
        default=None if required else [],
        metavar="SPEC",
        help=f"{SPEC_HELP}; repeatable",
    )
    add_device_args(parser)


def add_device_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    parser.add_argument(
        "--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)"
    )


def add_force_arg(parser: argparse.ArgumentParser, what: str = "results.json") -> None:
    parser.add_argument("--force", action="store_true", help=f"replace an earlier {what} in --out")


def _out_and_encoders(args: argparse.Namespace) -> tuple[Path, list]:
    """--out checked (not created) before the --encoder specs are loaded."""
    out = prepare_out(args.out, args.force)
    return out, load_encoders(args.encoder, args.device, args.threads)


def straightness_main(argv: list[str]) -> int:
    parser = _parser("crobo eval straightness", straightness)
    add_encoder_args(parser)
    parser.add_argument(
        "--videos",
        nargs="+",
        required=True,
        metavar="PATH",
        help="video files, frame folders, folders of them, or a DAVIS root "
        "(ImageSets/2017/val.txt)",
    )
    parser.add_argument("--out", required=True, help="output folder (results.json, figures)")
    parser.add_argument(
        "--frames", type=int, default=50, help="first frames used per video (0 = all)"
    )
    parser.add_argument(
        "--min-frames", type=int, default=None, help="skip shorter videos (default: --frames)"
    )
    parser.add_argument("--davis-split", default="val", help="DAVIS ImageSets/2017/<split>.txt")
    parser.add_argument(
        "--max-videos", type=int, default=0, help="use at most this many videos (0 = all)"
    )
    parser.add_argument(
        "--plots", type=int, default=-1, help="PCA plots for the first N videos (-1 = all)"
    )
    parser.add_argument("--batch", type=int, default=25, help="frames per encoder batch")
    add_force_arg(parser)
    args = parser.parse_args(argv)
    if args.frames in (1, 2) or args.frames < 0:
        raise CroboError(
            f"--frames {args.frames}: a curvature needs at least 3 frames (0 = all frames)"
        )
    out, encoders = _out_and_encoders(args)
    res = straightness.run(
        encoders,
        args.videos,
        out,
        args.frames,
        args.min_frames,
        args.batch,
        args.max_videos,
        args.plots,
        args.davis_split,
    )
    for label, row in res["summary"].items():
        ci = f" ± {row['ci95']:.2f}" if row["ci95"] is not None else ""
        print(f"{label:>24}: {row['mean']:.2f}°{ci} over {row['n']} videos")
    print(
        f"wrote {out / 'results.json'} ({len(res['figures'])} figures, {len(res['skipped'])} "
        "videos skipped)"
    )
    return 0


def recon_main(argv: list[str]) -> int:
    parser = _parser("crobo eval recon", recon)
    parser.add_argument(
        "--encoder",
        required=True,
        metavar="RUN",
        help="crobo run folder or pre-training checkpoint",
    )
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", nargs="+", metavar="PATH", help="image files or folders")
    src.add_argument(
        "--videos", nargs="+", metavar="PATH", help="video files, frame folders or a DAVIS root"
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--samples", type=int, default=8, help="view pairs to reconstruct")
    parser.add_argument(
        "--gain-pairs",
        type=int,
        default=256,
        help="view pairs for the context gain (own vs another clip's source; 0 = skip)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--mask-ratio",
        type=float,
        default=None,
        help="share of target patches removed (default: the run's own model.mask_ratio)",
    )
    parser.add_argument(
        "--target",
        default=None,
        help="views.target override (crop, later_crop, frame, later_frame)",
    )
    parser.add_argument("--global-scale", type=float, nargs=2, default=None, metavar=("LO", "HI"))
    parser.add_argument("--local-scale", type=float, nargs=2, default=None, metavar=("LO", "HI"))
    parser.add_argument("--flip-prob", type=float, default=None)
    add_force_arg(parser)
    args = parser.parse_args(argv)
    if args.samples < 1 or args.gain_pairs < 0:
        raise CroboError("--samples must be >= 1 and --gain-pairs >= 0")
    clips = image_clips(args.images) if args.images else find_clips(args.videos)
    out = prepare_out(args.out, args.force)
    res = recon.run(
        args.encoder,
        clips,
        out,
        args.samples,
        args.seed,
        args.mask_ratio,
        args.target,
        args.global_scale,
        args.local_scale,
        args.flip_prob,
        args.gain_pairs,
    )
    name, g = res["encoder"]["name"], res["context_gain"]
    if g is not None:
        ci = g["gain_ci95"]
        print(
            f"{name}: context gain {g['gain']:.4f}"
            + (f" [{ci[0]:.4f}, {ci[1]:.4f}]" if ci else "")
            + f" (masked-patch MSE own source {g['loss_own']:.4f}, another clip's "
            f"{g['loss_other']:.4f}, zeros {g['loss_zeros']:.4f}; {g['pairs']} pairs from "
            f"{g['clips']} clips)"
        )
    print(
        f"{name}: masked-patch MSE {res['masked_mse']['mean']:.4f} over {args.samples} samples "
        f"(mask {res['mask_ratio']:.0%}); wrote {out / 'reconstructions.png'} and "
        f"{len(res['figures'])} figures"
    )
    return 0


def probe_main(argv: list[str]) -> int:
    parser = _parser("crobo eval probe", probe)
    add_encoder_args(parser, required=False)
    parser.add_argument("--data", required=True, help="a `crobo data clevr` output folder")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument(
        "--controls",
        action="store_true",
        help="add a supervised ceiling and a random floor per architecture, and pooled pixels",
    )
    parser.add_argument(
        "--arch",
        action="append",
        default=[],
        metavar="SIZE/PATCH@SIDE",
        help=f"controls for this architecture too (default without --encoder: {ctl.DEFAULT_ARCH})",
    )
    parser.add_argument(
        "--probe",
        default="ridge",
        help=f"probes, comma-separated: {', '.join(PROBES)}; the first gives the flat figures",
    )
    parser.add_argument(
        "--resolution",
        type=int,
        default=None,
        help="input side for every encoder (default: each encoder's own training side)",
    )
    parser.add_argument(
        "--ceiling-dir", default=None, help="where ceilings are cached (default: DATA/ceilings)"
    )
    parser.add_argument(
        "--ceiling-epochs",
        type=float,
        default=CeilingRecipe.epochs,
        help="passes over the fit frames when a ceiling is trained (part of its cache key)",
    )
    parser.add_argument(
        "--grid", type=int, default=3, help="cells per side of the what-is-where grid"
    )
    parser.add_argument("--stride", type=int, default=2, help="use every N-th frame")
    parser.add_argument(
        "--gap", type=int, default=4, help="frames between the two frames of the motion probe"
    )
    parser.add_argument(
        "--max-videos", type=int, default=0, help="use the first N videos of each split (0 = all)"
    )
    parser.add_argument(
        "--val-fraction",
        type=float,
        default=0.0,
        help="hold out this share of the training videos (whole videos) and report the probes' "
        "figures on it as 'val', for choices; the test figures are unchanged (0 = none)",
    )
    parser.add_argument("--val-seed", type=int, default=0, help="which videos --val-fraction draws")
    add_force_arg(parser)
    args = parser.parse_args(argv)
    if args.grid < 1 or args.stride < 1:
        raise CroboError("--grid and --stride must be >= 1")
    archs = [ctl.parse_arch(a) for a in args.arch]
    if args.controls and not args.encoder and not archs:
        archs = [ctl.parse_arch(ctl.DEFAULT_ARCH)]
    probes = tuple(p.strip() for p in args.probe.split(",") if p.strip())
    try:
        recipe = CeilingRecipe(epochs=args.ceiling_epochs)
    except ValueError as err:
        raise CroboError(f"--ceiling-epochs: {err}") from None
    out, encoders = _out_and_encoders(args)
    res = probe.run(
        encoders,
        args.data,
        out,
        args.grid,
        args.stride,
        args.gap,
        args.max_videos,
        controls=args.controls,
        archs=tuple(archs),
        probes=probes,
        resolution=args.resolution,
        ceiling_dir=args.ceiling_dir,
        recipe=recipe,
        val_fraction=args.val_fraction,
        val_seed=args.val_seed,
    )
    for label, m in res["results"].items():
        print(probe.summary_line(label, m))
        if m.get("val"):
            print(probe.summary_line(f"{label} (val)", m["val"]))
    t = res["timing"]
    print(
        f"wrote {out / 'results.json'} (features {t['features_seconds']:.0f} s, probes "
        f"{t['probe_seconds']:.0f} s"
        + (f", controls {t['controls_seconds']:.0f} s" if "controls_seconds" in t else "")
        + ")"
    )
    return 0


def compare_main(argv: list[str]) -> int:
    parser = _parser("crobo compare", report)
    parser.add_argument(
        "--encoders", nargs="+", required=True, metavar="SPEC", help=f"encoder specs: {SPEC_HELP}"
    )
    parser.add_argument(
        "--out", required=True, help="output folder (report.html and one folder per analysis)"
    )
    parser.add_argument(
        "--analyses",
        default="straightness,probe,recon",
        help=f"comma-separated, of {', '.join(report.ANALYSES)}; or none (e.g. only --bc results)",
    )
    parser.add_argument(
        "--videos",
        nargs="+",
        metavar="PATH",
        help="videos for straightness (and recon without --images)",
    )
    parser.add_argument("--data", help="CLEVR-style set for the probe (`crobo data clevr` output)")
    parser.add_argument("--images", nargs="+", metavar="PATH", help="images for recon")
    parser.add_argument(
        "--frames", type=int, default=50, help="straightness: first frames per video"
    )
    parser.add_argument(
        "--min-frames",
        type=int,
        default=None,
        help="straightness: skip shorter videos (default --frames)",
    )
    parser.add_argument(
        "--max-videos",
        type=int,
        default=0,
        help="straightness and probe: at most N videos (0 = all)",
    )
    parser.add_argument("--plots", type=int, default=4, help="PCA plots shown in the report")
    parser.add_argument("--stride", type=int, default=2, help="probe: every N-th frame")
    parser.add_argument("--gap", type=int, default=4, help="probe: frames between the motion pair")
    parser.add_argument("--grid", type=int, default=3, help="probe: grid cells per side")
    parser.add_argument("--samples", type=int, default=6, help="recon: view pairs per encoder")
    parser.add_argument(
        "--mask-ratio",
        type=float,
        default=None,
        help="recon: share of target patches removed (default: each run's own model.mask_ratio)",
    )
    parser.add_argument("--seed", type=int, default=0, help="recon: sample seed")
    add_device_args(parser)
    add_force_arg(parser, "report")
    parser.add_argument(
        "--bc",
        nargs="+",
        default=[],
        metavar="DIR",
        help="`crobo eval bc` output folders to include (their tables and curves)",
    )
    args = parser.parse_args(argv)
    analyses = [] if args.analyses == "none" else report.parse_analyses(args.analyses)
    path = report.compare(
        args.encoders,
        Path(args.out),
        analyses,
        videos=args.videos,
        data=args.data,
        images=args.images,
        bc=tuple(args.bc),
        frames=args.frames,
        min_frames=args.min_frames,
        max_videos=args.max_videos,
        plots=args.plots,
        stride=args.stride,
        gap=args.gap,
        grid=args.grid,
        samples=args.samples,
        mask_ratio=args.mask_ratio,
        seed=args.seed,
        device=args.device,
        threads=args.threads,
        force=args.force,
    )
    print(f"wrote {path}")
    return 0
