"""Positions R2 against pre-training steps, one line per recipe (method, peak lr, mask, target,
decoder), from probe results.

    python benchmarks/learning_curve.py PROBE_DIR [PROBE_DIR ...] --out docs/figures/curve.png

Each PROBE_DIR is the --out of a `crobo eval probe` run. Every probed encoder that is a crobo
run folder (or one of its numbered checkpoints, `run.keep_every`) becomes a point: its step from
the checkpoint's name or the run's last logged step, its series (method, peak lr, and the mask
ratio, normalised target, decoder or crop scales where they differ from the `crobo_cpu` preset)
from the run's config.yaml, its 95% interval from the probe. A point where the run's schedule
ended is filled, one taken part-way through a longer schedule (lr not yet decayed) is open.
`random:` encoders and the probe's controls (ceiling, random, pixels) are drawn as horizontal
lines. Nothing is typed in: every figure comes from the files. It prints the points as a table
too.
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import yaml

from crobo.config import load_config
from crobo.figures import pyplot, save_figure

KEY = "positions_r2"
RECIPE = load_config("crobo_cpu")  # a run's series names what it changes from this preset


def run_point(spec: str) -> dict | None:
    """(method, lr, step, total) of a crobo run folder or numbered checkpoint; None otherwise."""
    path = Path(spec)
    match = re.fullmatch(r"step_(\d+)\.pt", path.name)
    run = path.parent.parent if match else path
    if not (run / "config.yaml").is_file() or not (run / "metrics.jsonl").is_file():
        return None
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    lines = (run / "metrics.jsonl").read_text().splitlines()
    last = max(json.loads(x)["step"] for x in lines if x.strip())
    step = int(match.group(1)) if match else last
    model, recipe = cfg["model"], RECIPE.model
    variant = []  # what else sets a run apart from the recipe's line
    if model["mask_ratio"] != recipe.mask_ratio:
        variant.append(f"mask {model['mask_ratio']:g}")
    if model["norm_pix_loss"] != recipe.norm_pix_loss:
        variant.append("norm_pix" if model["norm_pix_loss"] else "plain pixels")
    if (model["decoder_depth"], model["decoder_dim"]) != (recipe.decoder_depth, recipe.decoder_dim):
        variant.append(f"decoder {model['decoder_depth']}x{model['decoder_dim']}")
    views = cfg.get("views", {})
    for key, label in (("global_scale", "source"), ("local_scale", "target")):
        preset = tuple(getattr(RECIPE.views, key))
        scale = tuple(views.get(key, preset))
        if scale != preset:
            variant.append(f"{label} crop {scale[0]:g}-{scale[1]:g}")
    name = ", ".join([cfg["method"], f"lr {cfg['optim']['lr']:g}", *variant])
    return {"series": name, "step": step, "end": step == last, "run": str(run)}


def collect(dirs: list[Path]) -> tuple[list[dict], dict[str, float]]:
    points, lines, seen = [], {}, set()
    for d in dirs:
        res = json.loads((d / "results.json").read_text())
        for label, m in res["results"].items():
            spec = res["encoders"].get(label, {}).get("spec", "")
            role = m.get("role", "encoder")
            if role != "encoder" or spec.startswith("random:"):
                name = "random" if spec.startswith("random:") else role
                lines.setdefault(name, m[KEY])
                continue
            p = run_point(spec)
            if p is None:
                print(f"skipped {label} ({spec}): not a crobo run folder")
                continue
            if (p["run"], p["step"]) in seen:  # the same checkpoint probed twice: the first
                continue
            seen.add((p["run"], p["step"]))
            p.update(value=m[KEY], ci=m.get(f"{KEY}_ci95"), probe=str(d))
            points.append(p)
    return points, lines


def plot(points: list[dict], lines: dict[str, float], out: Path) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    series = defaultdict(list)
    for p in points:
        series[p["series"]].append(p)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (name, ps) in enumerate(sorted(series.items())):
        c = colours[i % len(colours)]
        shift = 1 + 0.01 * (i - len(series) / 2)  # series side by side where steps coincide
        for p in ps:
            lo, hi = p["ci"] or (p["value"], p["value"])
            ax.errorbar(p["step"] * shift, p["value"], yerr=[[p["value"] - lo], [hi - p["value"]]],
                        fmt="o", color=c, mfc=c if p["end"] else "white", capsize=2)  # fmt: skip
        ends = sorted((p for p in ps if p["end"]), key=lambda p: p["step"])
        if len(ends) > 1:  # mean per schedule length, joined
            steps = sorted({p["step"] for p in ends})
            means = [sum(p["value"] for p in ends if p["step"] == s)
                     / sum(1 for p in ends if p["step"] == s) for s in steps]  # fmt: skip
            ax.plot([s * shift for s in steps], means, "-", color=c, lw=1)
        ax.plot([], [], "o", color=c, label=name)
    for name, style in (("ceiling", "g--"), ("random", "r:"), ("pixels", "k-.")):
        if name in lines:
            ax.axhline(lines[name], color=style[0], linestyle=style[1:], lw=1, label=name)
    ax.set_xlabel("pre-training steps (filled: end of schedule; open: part-way)")
    ax.set_ylabel("positions R2 (ridge, test videos)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("probes", nargs="+", type=Path, help="crobo eval probe output folders")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = p.parse_args(argv)
    missing = [str(d) for d in args.probes if not (d / "results.json").is_file()]
    if missing:
        p.error(f"no results.json in: {', '.join(missing)}")
    points, lines = collect(args.probes)
    print(f"{'series':<36}{'step':>6}{'end':>5}{KEY:>14}  run")
    for q in sorted(points, key=lambda q: (q["series"], q["step"])):
        print(
            f"{q['series']:<36}{q['step']:>6}{'yes' if q['end'] else 'no':>5}"
            f"{q['value']:>14.3f}  {q['run']}"
        )
    for name, v in lines.items():
        print(f"{name}: {v:.3f}")
    print(f"wrote {plot(points, lines, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
