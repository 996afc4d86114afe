"""The family study's report: docs/STUDY.md (mean and 95% interval over seeds per method, the
controls, whether each of the paper's orderings holds) and its figure, from the study's JSON.
benchmarks/family_study.py runs the study, then calls `assemble_study` and `write_report`."""

from __future__ import annotations

import os
import platform
from dataclasses import asdict
from pathlib import Path

from study_orderings import LABELS, ORDERINGS, difference_text, over_seeds, verdict
from study_plan import ALIASES, BC_TASKS, MASK_ABLATION, RECIPE, Scale, StudyRun
from study_stages import Ledger

from crobo.figures import pyplot, save_figure

SHOWN = ("positions_r2", "grid_colour_acc", "count_acc", "motion_r2", "context_gain",
         "curvature_deg", "curvature_iscc_deg")  # fmt: skip
SPEC = {"positions_r2": ".3f", "motion_r2": ".3f", "grid_colour_acc": ".1%", "count_acc": ".1%",
        "context_gain": ".4f", "curvature_deg": ".1f", "curvature_iscc_deg": ".1f"}  # fmt: skip


# methods whose decoder reads the source through its [CLS] alone, so that their context gain
# measures the same thing (SiamMAE's and CropMAE's is of the whole source view; MAE has none);
# mask90 is crobo_cpu's runs again
CLS_GAIN = ("crobo_cpu", "time", "timecrop", "tobo", "mask75", "mask95")


def assemble_study(
    scale: Scale,
    arch: str,
    runs: list[StudyRun],
    methods: list[str],
    controls: dict,
    done: dict[str, dict],
    ledger: Ledger,
    results_file: str,
) -> dict:
    """The study's JSON: the recipe, the controls, each method's measured runs in the plan's
    order (whichever session measured them; an alias such as mask90 shares its target's runs),
    the ledger's seconds and machines, and which runs are still pending."""
    results: dict[str, list[dict]] = {}
    for run in runs:
        if run.name in done:
            results.setdefault(run.method, []).append(done[run.name])
    for alias, target in ALIASES.items():
        if alias in methods and target in results:
            n = scale.mask_seeds if alias in MASK_ABLATION else scale.seeds
            results[alias] = results[target][:n]
    pending = [r.name for r in runs if r.name not in done]
    return {
        "recipe": {
            "preset": RECIPE, "arch": arch, "overrides": list(scale.overrides),
            "scale": asdict(scale), "pre_videos": scale.pre_videos, "pre_frames": scale.pre_frames,
            "probe_videos": scale.probe_videos, "curve_videos": scale.curve_videos,
            "size": scale.size, "seeds": scale.seeds, "mask_seeds": scale.mask_seeds,
            "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores",
            "methods": {r.name: {"preset": r.preset, "overrides": list(r.overrides)} for r in runs},
        },
        "controls": controls,
        "runs": {m: results[m] for m in methods if m in results},
        "results_file": results_file,
        "seconds": ledger.seconds(),
        "machines": ledger.machines(),
        "complete": not pending,
        "pending": pending,
    }  # fmt: skip


def gain_vs_positions(study: dict) -> dict:
    """Every [CLS]-bottleneck run as a point (context gain, positions R2), with Spearman's rank
    correlation over the points and its two-sided permutation p-value (exact up to 7 points,
    else 9,999 random pairings, seed 0); rho is None with fewer than 3 points."""
    from scipy import stats

    points = [
        (method, r["seed"], r["context_gain"], r["positions_r2"]) for method, r in _cls_runs(study)
    ]
    out: dict = {"points": points, "rho": None, "p": None}
    if len(points) < 3:
        return out
    x = [p[2] for p in points]
    y = [p[3] for p in points]

    def rho(a):
        return stats.spearmanr(a, y).statistic

    test = stats.permutation_test(
        (x,), rho, permutation_type="pairings", n_resamples=9999, random_state=0
    )
    out.update(rho=float(rho(x)), p=float(test.pvalue))
    return out


def _cls_runs(study: dict) -> list[tuple[str, dict]]:
    """(method, run) for every CLS_GAIN run with both a context gain and a positions R2."""
    return [
        (method, r)
        for method in CLS_GAIN
        for r in study["runs"].get(method, [])
        if r.get("context_gain") is not None and r.get("positions_r2") is not None
    ]


def _p_text(p: float) -> str:
    """0.003 as it is; below 0.001 (9,999 random pairings reach down to 1e-4) in one digit."""
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1g}"


def _gain_text(g: dict, figure: str | None) -> str:
    n = len(g["points"])
    if g["rho"] is None:
        return (
            f"\n## Context gain against positions\n\n{n} [CLS]-bottleneck runs measured; the "
            "rank correlation needs 3 or more.\n"
        )
    return f"""
## Context gain against positions

Each [CLS]-bottleneck run ({", ".join(LABELS[m] for m in CLS_GAIN)}; every seed a point): how
much its decoder uses the source [CLS] (context gain) against how well a ridge probe reads object
positions from that [CLS]. Spearman's rank correlation over the {n} runs: **rho = {g["rho"]:.2f}**
(two-sided permutation p = {_p_text(g["p"])}). The methods' targets differ (a later frame for
Time and ToBo, a crop for CroBo), so the gain is comparable across them only as "how much the
decoder needs the source"; within one method, more steps raised both (docs/LEARNING.md).

![context gain against positions R2]({figure})
"""


def _cell(s: dict | None, spec: str) -> str:
    if not s or s.get("mean") is None:
        return "-"
    text = format(s["mean"], spec)
    return text + (f" ± {format(s['ci95'], spec)}" if s.get("ci95") is not None else "")


def _machines(study: dict) -> str:
    """Which machines and precisions measured the entries: runs in bf16 and fp32 differ a little
    (docs/LEARNING.md measures it on the recipe), so a mixed study says so."""
    kinds: dict[str, list[str]] = {}
    for name, m in sorted(study.get("machines", {}).items()):
        kind = f"{m.get('cpu', '?')} x {m.get('cores', '?')}, {m.get('auto_precision', '?')}"
        kinds.setdefault(kind, []).append(name)
    if not kinds:
        return ""
    parts = [f"{kind} ({len(names)} entries)" for kind, names in kinds.items()]
    mixed = " **Mixed precisions.**" if len({k.rsplit(", ", 1)[1] for k in kinds}) > 1 else ""
    return f"Measured on: {'; '.join(parts)}.{mixed}\n"


def _scale_text(scale: dict) -> str:
    """The study's Scale as `name value` pairs (empty tuples and unset values read "none")."""

    def text(v: object) -> str:
        if v is None or v == () or v == []:
            return "none"
        return " ".join(map(str, v)) if isinstance(v, (list, tuple)) else str(v)

    return ", ".join(f"{k} {text(v)}" for k, v in scale.items())


def _pending(study: dict) -> str:
    pending = study.get("pending") or []
    if not pending:
        return ""
    return (
        f"\n**Part-way**: {len(pending)} runs are not measured yet ({', '.join(pending)}); "
        "the command goes on from its ledger (benchmarks/results/family_study_runs/).\n"
    )


def write_report(study: dict, docs: Path, seconds: float) -> Path:
    """docs/STUDY.md: the table (mean ± 95% interval over seeds), the controls, the orderings,
    and a figure of positions R2 per method between the floor and the ceiling."""
    docs.mkdir(parents=True, exist_ok=True)
    stats = {
        method: {k: over_seeds(runs, k) for k in SHOWN} for method, runs in study["runs"].items()
    }
    bc_stats = {
        method: {t: over_seeds([r["bc"] for r in runs], t) for _, t, _ in BC_TASKS}
        for method, runs in study["runs"].items()
    }
    spec = SPEC
    tasks = [t for _, t, _ in BC_TASKS]
    head = ["method", "seeds", *SHOWN, *(f"BC {t}" for t in tasks)]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for method, runs in study["runs"].items():
        cells = [LABELS.get(method, method), str(len(runs))]
        cells += [_cell(stats[method][k], spec[k]) for k in SHOWN]
        cells += [_cell(bc_stats[method][t], ".1f") for t in tasks]
        lines.append("| " + " | ".join(cells) + " |")
    for role, m in study["controls"].items():
        cells = [f"*{role}*", "-"]
        for k in SHOWN:
            v = m.get(k)
            cells.append("-" if v is None else format(v, spec[k]))
        cells += ["-" if m.get("bc", {}).get(t) is None else f"{m['bc'][t]:.1f}" for t in tasks]
        lines.append("| " + " | ".join(cells) + " |")
    order_lines = ["| claim (the paper) | here | neighbours in the order measured |",
                   "| --- | --- | --- |"]  # fmt: skip
    for claim, key, methods, higher in ORDERINGS:
        got = verdict(study["runs"], key, methods, higher)
        diffs = "; ".join(difference_text(a, b, d, spec[key]) for a, b, d in got["differences"])
        order_lines.append(f"| {claim} | {got['verdict']} | {diffs or '-'} |")
    figure = plot_positions(study, stats, docs / "study_positions.png")
    gain = gain_vs_positions(study)
    scatter = plot_gain_positions(study, gain, docs / "study_gain_positions.png")
    r = study["recipe"]
    so_far = " so far" if study.get("pending") else ""
    text = f"""# The family study

Produced by `python benchmarks/family_study.py` (results in `{study["results_file"]}`; this page
is rewritten by each run). Every method is pre-trained from its paper preset scaled onto the CPU
recipe `{r["preset"]}` (benchmarks/study_plan.py) on the same {r["pre_videos"]} CLEVR-style
videos ({r["pre_frames"]} frames, {r["size"]} px, seed 0), with the same budget of passes
({", ".join(r["overrides"]) or "the preset's own"}), and measured by the same instruments:
the what-is-where probe on the {r["probe_videos"]}-scene set (seed 11; ridge probe on the
[CLS]; figures with 95% intervals over test videos in the JSON), the decoder's context gain
(own source [CLS] vs another clip's, held-out pairs; SiamMAE's and CropMAE's decoders
cross-attend to all the source's tokens, so theirs is the gain of the whole source view, and
MAE, with no source view, has none), the curvature of [CLS] trajectories on
{r["curve_videos"]} held-out CLEVR videos and on the iscc-samples clip, and
quick BC on reacher/easy and sdoor_open (left camera). Cells: mean ± 95% t-interval over the
pre-training seeds (seeds 0..n-1). Controls (one measurement each): *ceiling* = the same ViT
trained with supervision on the probe set's training videos; *random* = a random ViT of the same
architecture; *pixels* = raw pooled pixels (curvature: raw frames); *state* = BC on the
simulator state.

Scale: {_scale_text(r["scale"])}. Wall time of the measurements{so_far}: {seconds / 3600:.2f} h
(summed over the study's runs of the command; this page was written on {r["machine"]}).
{_machines(study)}{_pending(study)}
{chr(10).join(lines)}

![positions R2 per method]({figure.name})

## The paper's orderings, here

Every method of a seed is pre-trained from the same initialisation on the same clip order, so
neighbouring methods are compared **paired by seed**: the mean of their per-seed differences and
its 95% t-interval over the n seeds they share. A pair is *apart* when that interval excludes 0;
methods that share fewer than two seeds are compared unpaired, apart when their 95% intervals
over seeds do not overlap. A claim *holds* when the means are in the claimed order and every
neighbouring pair is apart; *in order, not apart* means the seeds cannot separate them; a claim
that *does not hold* is followed by the order measured and whether its neighbours are apart.

{chr(10).join(order_lines)}
{_gain_text(gain, scatter.name if scatter else None)}"""
    path = docs / "STUDY.md"
    path.write_text(text + study.get("discussion", ""))
    return path


def plot_positions(study: dict, stats: dict, path: Path) -> Path:
    plt = pyplot()
    methods = list(study["runs"])
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(methods), 3.2))
    for i, method in enumerate(methods):
        s = stats[method]["positions_r2"]
        if s["mean"] is None:
            continue
        ax.bar(i, s["mean"], yerr=s["ci95"] or 0, color="tab:blue", alpha=0.8, capsize=3)
        values = [r["positions_r2"] for r in study["runs"][method]]
        ax.scatter([i] * len(values), values, color="k", s=8, zorder=3)
    for role, style in (("ceiling", "g--"), ("random", "r:"), ("pixels", "k-.")):
        v = study["controls"].get(role, {}).get("positions_r2")
        if v is not None:
            ax.axhline(v, linestyle=style[1:], color=style[0], lw=1, label=role)
    ax.set_xticks(range(len(methods)), [LABELS.get(m, m) for m in methods], rotation=30,
                  ha="right", fontsize=7)  # fmt: skip
    ax.set_ylabel("positions R2 (test videos)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_gain_positions(study: dict, gain: dict, path: Path) -> Path | None:
    """Context gain against positions R2, a point per run with both 95% intervals, coloured by
    method, the controls' positions as lines."""
    if gain["rho"] is None:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    colours = dict(zip(CLS_GAIN, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    by_method: dict[str, list[dict]] = {}
    for method, r in _cls_runs(study):
        by_method.setdefault(method, []).append(r)
    for method, runs in by_method.items():
        x = [r["context_gain"] for r in runs]
        y = [r["positions_r2"] for r in runs]
        ax.errorbar(x, y, xerr=_half_widths(runs, "context_gain"),
                    yerr=_half_widths(runs, "positions_r2"), fmt="o", ms=4, capsize=2, lw=0.8,
                    color=colours[method], label=LABELS[method])  # fmt: skip
    for role, style in (("random", "r:"), ("pixels", "k-.")):
        v = study["controls"].get(role, {}).get("positions_r2")
        if v is not None:
            ax.axhline(v, linestyle=style[1:], color=style[0], lw=1, label=role)
    ax.set_xlabel("context gain (held-out pairs)")
    ax.set_ylabel("positions R2 (test videos)")
    ax.set_title(f"Spearman rho = {gain['rho']:.2f} over {len(gain['points'])} runs", fontsize=8)
    ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    return save_figure(fig, path)


def _half_widths(runs: list[dict], key: str) -> list[list[float]]:
    """(2, n) distances from each run's `key` to its interval's ends (0 where it has none)."""
    lo, hi = [], []
    for r in runs:
        ci = r.get(f"{key}_ci95")
        lo.append(r[key] - ci[0] if ci else 0.0)
        hi.append(ci[1] - r[key] if ci else 0.0)
    return [lo, hi]
