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

Choices made with the probe (which lr, how many steps) belong on a validation split, not on the
test videos: `--val-fraction 0.2` holds out a seeded fifth of the training videos (whole
videos, `--val-seed`), fits the same probes on the rest, and keeps their figures under each
result's "val". The test figures are untouched: the same probes on the same videos as without
it. The ceiling is trained on every training video, so it has no val figures.

    crobo eval probe --encoder runs/a --encoder runs/b --data data/clevr --out out/choice \
        --val-fraction 0.2
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from crobo.errors import CroboError
from crobo.evaluation import controls as ctl
from crobo.evaluation.ceiling import CeilingRecipe
from crobo.evaluation.ceiling_cache import arch_label
from crobo.evaluation.clevr_targets import load_clevr_set
from crobo.evaluation.common import embed_clips, labels_for, write_json
from crobo.evaluation.intervals import BOOTSTRAP, LEVEL
from crobo.evaluation.probe_metrics import PROBES, flat_metrics, probe_features, validation_set
from crobo.figures import pyplot, save_figure


def plot_predictions(preds: dict[str, dict], key: str, title: str, path: Path) -> Path:
    """Predicted against true x and y (test frames, valid slots), one panel per encoder."""
    plt = pyplot()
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
    return save_figure(fig, path)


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
    val_fraction: float = 0.0,
    val_seed: int = 0,
) -> dict:
    """Features for every video, the probes per encoder (and control), figures and results.json
    under `out`. `archs`: ViTConfigs that get controls even without an encoder of theirs.
    `val_fraction` > 0: also "val" figures on that share of the training videos (module
    docstring), the test figures unchanged."""
    if gap < 1 or gap % stride:
        raise CroboError(f"--gap {gap} must be a positive multiple of --stride {stride}")
    if not probes or any(p not in PROBES for p in probes):
        raise CroboError(f"--probe {','.join(probes)}: choose from {', '.join(PROBES)}")
    if not encoders and not controls:
        raise CroboError("nothing to probe: give --encoder SPEC or --controls")
    data = load_clevr_set(data_dir, grid, max_videos)
    val = validation_set(data, val_fraction, val_seed) if val_fraction else None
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
        batch=64,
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
        if val is not None:  # the ceiling learnt the val videos' labels: no val figures
            results[label]["val"] = None if role == "ceiling" else _val_figures(
                val, traj.features[label], stride, gap, probes
            )  # fmt: skip
    timing["probe_seconds"] = time.perf_counter() - start
    figures = {}
    for key, title in (
        ("positions", "object positions (test videos)"),
        ("motion", f"displacement over {gap} frames (test videos)"),
    ):
        if all(key in p for p in preds.values()):
            path = plot_predictions(preds, key, title, out / f"probe_{key}.png")
            figures[key] = str(path.relative_to(out))
    val_info = None
    if val is not None:
        val_info = {"fraction": val_fraction, "seed": val_seed,
                    "videos": [v.name for v in val.split("test")]}  # fmt: skip
    res = {
        "analysis": "probe",
        "data": str(data_dir),
        "grid": grid,
        "stride": stride,
        "gap": gap,
        "probes": list(probes),
        "intervals": f"{LEVEL:.0%} percentile bootstrap over test videos ({BOOTSTRAP} resamples)",
        "videos": {s: [v.name for v in data.split(s)] for s in ("train", "test")},
        "val": val_info,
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
    write_json(out / "results.json", res)
    return res


def _val_figures(val, feats: dict, stride: int, gap: int, probes: tuple[str, ...]) -> dict:
    """The flat figures of each probe fitted on the training videos outside the validation
    split and scored on it (the first probe's also at the top level)."""
    by_probe = {k: flat_metrics(probe_features(val, feats, stride, gap, k)["metrics"])
                for k in probes}  # fmt: skip
    return {**by_probe[probes[0]], "by_probe": by_probe}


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


def fmt_interval(m: dict, key: str, spec: str) -> str:
    """m[key] in `spec`, with m[key + '_ci95'] behind it where finite; 'n/a' when absent."""
    v, ci = m.get(key), m.get(f"{key}_ci95")
    if v is None:
        return "n/a"
    text = format(v, spec)
    if ci and all(c is not None and np.isfinite(c) for c in ci):
        text += f" [{format(ci[0], spec)}, {format(ci[1], spec)}]"
    return text


def summary_line(label: str, m: dict) -> str:
    f = fmt_interval
    return (
        f"{label}: positions R2 {f(m, 'positions_r2', '.3f')}, colour grid "
        f"{f(m, 'grid_colour_acc', '.1%')} (majority {m['grid_colour_majority']:.1%}), shape "
        f"grid {f(m, 'grid_shape_acc', '.1%')}, count {f(m, 'count_acc', '.1%')}, motion R2 "
        f"{f(m, 'motion_r2', '.3f')}, feature rank {f(m, 'feature_rank', '.1f')}"
    )
