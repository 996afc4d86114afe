"""`crobo eval probe`: what-is-where probes on frozen [CLS] features of CLEVR-style videos.

    crobo data clevr --out data/clevr --videos 4000 --frames 8 --seed 11 --workers 2
    crobo eval probe --encoder runs/crobo --data data/clevr --out out/probe --controls

Each encoder gets whole frames resized to its own input side (`controls`). The probes (ridge,
and with `--probe ridge,mlp` an MLP beside it; `probe_metrics`) are fitted on the set's training
videos and scored on its test videos (the split in meta.json); every figure has a 95% interval
from resampling test videos. `--controls` adds, per architecture under test, a supervised ceiling
(trained on the set's training videos once, then cached under DATA/ceilings/) and a random floor,
and raw pooled pixels, all through the same probe. results.json keeps per encoder and control the
flat figures positions_r2, grid_colour_acc, grid_shape_acc, count_acc, motion_r2 (each with
`_ci95`) and the image-free baselines (docs/ANALYSIS.md).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from crobo.errors import CroboError
from crobo.evaluation import controls as ctl
from crobo.evaluation.ceiling import CeilingRecipe
from crobo.evaluation.ceiling_cache import arch_label
from crobo.evaluation.clevr_targets import load_clevr_set
from crobo.evaluation.intervals import BOOTSTRAP, LEVEL
from crobo.evaluation.probe_metrics import PROBES, flat_metrics, probe_features
from crobo.evaluation.straightness import (
    _save,
    embed_clips,
    labels_for,
    load_encoders,
    prepare_out,
)


def plot_predictions(preds: dict[str, dict], key: str, title: str, path: Path) -> Path:
    """Predicted against true x and y (test frames, valid slots), one panel per encoder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(preds), figsize=(3.2 * len(preds), 3.2), squeeze=False)
    for ax, (label, p) in zip(axes[0], preds.items()):
        y, pred, valid = p[key]
        v = np.repeat(valid, 2, axis=1)
        for j, (name, color) in enumerate((("x", "tab:blue"), ("y", "tab:orange"))):
            ax.scatter(
                y[:, j::2][v[:, j::2]],
                pred[:, j::2][v[:, j::2]],
                s=3,
                alpha=0.4,
                color=color,
                label=name,
            )
        lo, hi = float(y[v].min()), float(y[v].max())
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.7)
        ax.set_title(label, fontsize=8)
        ax.set_xlabel("true (px)", fontsize=7)
        ax.set_ylabel("predicted (px)", fontsize=7)
        ax.legend(fontsize=6)
    fig.suptitle(title, fontsize=9, y=1.04)
    fig.tight_layout()
    return _save(fig, path)


def with_controls(encoders, data, device, archs, ceiling_dir, recipe, progress) -> tuple:
    """The encoders followed by each architecture's ceiling and floor, then pooled pixels.

    Returns (encoders, roles {index: (role, arch)}, ceiling infos {arch: info})."""
    cfgs = {arch_label(c): c for c in [ctl.probe_arch(e) for e in encoders] + list(archs)}
    out, roles, infos = list(encoders), {i: ("encoder", None) for i in range(len(encoders))}, {}
    for label, cfg in cfgs.items():
        enc, info = ctl.ceiling(data, cfg, device, ceiling_dir, recipe, progress)
        infos[label] = {k: v for k, v in info.items()}
        roles[len(out)] = ("ceiling", label)
        out.append(enc)
        roles[len(out)] = ("random", label)
        out.append(ctl.floor(cfg, device))
    roles[len(out)] = ("pixels", None)
    out.append(ctl.PooledPixels(8))
    return out, roles, infos


def run(
    encoders,
    data_dir: str | Path,
    out: Path,
    grid: int = 3,
    stride: int = 2,
    gap: int = 4,
    max_videos: int = 0,
    progress: bool = True,
    controls: bool = False,
    archs: tuple = (),
    probes: tuple[str, ...] = ("ridge",),
    resolution: int | None = None,
    ceiling_dir: str | Path | None = None,
    recipe: CeilingRecipe | None = None,
) -> dict:
    """Features for every video, the probes per encoder (and control), figures and results.json
    under `out`. `archs`: ViTConfigs that get controls even without an encoder of theirs."""
    if gap < 1 or gap % stride:
        raise CroboError(f"--gap {gap} must be a positive multiple of --stride {stride}")
    if not probes or any(p not in PROBES for p in probes):
        raise CroboError(f"--probe {','.join(probes)}: choose from {', '.join(PROBES)}")
    if not encoders and not controls:
        raise CroboError("nothing to probe: give --encoder SPEC or --controls")
    data = load_clevr_set(data_dir, grid, max_videos)
    encoders = [ctl.at_resolution(e, resolution) for e in encoders]
    timing: dict[str, float] = {}
    roles = {i: ("encoder", None) for i in range(len(encoders))}
    ceilings: dict = {}
    if controls:
        device = encoders[0].mean.device if encoders else "cpu"
        start = time.perf_counter()
        encoders, roles, ceilings = with_controls(
            encoders, data, device, archs, ceiling_dir, recipe, progress
        )
        timing["controls_seconds"] = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    traj = embed_clips(
        encoders,
        [v.clip for v in data.videos],
        0,
        0,
        batch=32,
        pixels=False,
        progress=progress,
        stride=stride,
        desc="probe features",
    )
    timing["features_seconds"] = time.perf_counter() - start
    if traj.skipped:
        raise CroboError(
            f"{len(traj.skipped)} videos of {data_dir} could not be read: {traj.skipped[0]}"
        )
    labels = labels_for(encoders)
    results, preds = {}, {}
    start = time.perf_counter()
    for i, label in enumerate(labels):
        by_probe = {}
        for kind in probes:
            got = probe_features(data, traj.features[label], stride, gap, kind)
            by_probe[kind] = got
            if kind == probes[0]:
                preds[label] = got["predictions"]
        primary = by_probe[probes[0]]["metrics"]
        role, arch = roles[i]
        results[label] = {
            "role": role,
            "architecture": arch or _arch_of(encoders[i]),
            "resolution": encoders[i].crop if role != "pixels" else None,
            "probe": probes[0],
            **flat_metrics(primary),
            **primary,
            "by_probe": {k: flat_metrics(v["metrics"]) for k, v in by_probe.items()},
        }
    timing["probe_seconds"] = time.perf_counter() - start
    figures = {}
    for key, title in (
        ("positions", "object positions (test videos)"),
        ("motion", f"displacement over {gap} frames (test videos)"),
    ):
        if all(key in p for p in preds.values()):
            path = plot_predictions(preds, key, title, out / f"probe_{key}.png")
            figures[key] = str(path.relative_to(out))
    res = {
        "analysis": "probe",
        "data": str(data_dir),
        "grid": grid,
        "stride": stride,
        "gap": gap,
        "probes": list(probes),
        "intervals": f"{LEVEL:.0%} percentile bootstrap over test videos ({BOOTSTRAP} resamples)",
        "videos": {s: [v.name for v in data.split(s)] for s in ("train", "test")},
        "slots": "one per colour (the most visible object of that colour in a video's first frame)",
        "input": "the whole frame resized to each encoder's input side (no crop)",
        "encoders": {
            lb: {"name": e.name, "spec": e.load_info.get("spec", e.name)}
            for lb, e in zip(labels, encoders)
        },
        "results": results,
        "controls": _controls(results),
        "ceilings": ceilings,
        "timing": timing,
        "figures": figures,
    }
    (out / "results.json").write_text(json.dumps(res, indent=1))
    return res


def _arch_of(enc) -> str | None:
    return arch_label(ctl.probe_arch(enc)) if hasattr(enc.vit, "cfg") else None


def _controls(results: dict) -> dict:
    """{'ceiling': {arch: label}, 'random': {arch: label}, 'pixels': label or None}."""
    out: dict = {"ceiling": {}, "random": {}, "pixels": None}
    for label, m in results.items():
        if m["role"] in ("ceiling", "random"):
            out[m["role"]][m["architecture"]] = label
        elif m["role"] == "pixels":
            out["pixels"] = label
    return out


def _fmt(m: dict, key: str, spec: str) -> str:
    v, ci = m.get(key), m.get(f"{key}_ci95")
    if v is None:
        return "n/a"
    text = format(v, spec)
    if ci and all(c is not None and np.isfinite(c) for c in ci):
        text += f" [{format(ci[0], spec)}, {format(ci[1], spec)}]"
    return text


def summary_line(label: str, m: dict) -> str:
    return (
        f"{label}: positions R2 {_fmt(m, 'positions_r2', '.3f')}, colour grid "
        f"{_fmt(m, 'grid_colour_acc', '.1%')} (majority {m['grid_colour_majority']:.1%}), shape "
        f"grid {_fmt(m, 'grid_shape_acc', '.1%')}, count {_fmt(m, 'count_acc', '.1%')}, motion R2 "
        f"{_fmt(m, 'motion_r2', '.3f')}"
    )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="crobo eval probe", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--encoder",
        action="append",
        default=[],
        metavar="SPEC",
        help="run folder, checkpoint, .safetensors, DINOv2/MAE file or random:<size>[:<seed>]; "
        "repeatable",
    )
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    parser.add_argument(
        "--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)"
    )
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
        "--force", action="store_true", help="replace an earlier results.json in --out"
    )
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
    out = prepare_out(args.out, args.force)
    if args.threads:
        torch.set_num_threads(args.threads)
    encoders = load_encoders(args.encoder, args.device, args.threads) if args.encoder else []
    res = run(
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
    )
    for label, m in res["results"].items():
        print(summary_line(label, m))
    t = res["timing"]
    print(
        f"wrote {out / 'results.json'} (features {t['features_seconds']:.0f} s, probes "
        f"{t['probe_seconds']:.0f} s"
        + (f", controls {t['controls_seconds']:.0f} s" if "controls_seconds" in t else "")
        + ")"
    )
    return 0
