"""The family study's report: docs/STUDY.md (mean and 95% interval over seeds per method, the
controls, whether each of the paper's orderings holds) and its figure, from the study's JSON.
benchmarks/family_study.py runs the study, then calls `assemble_study` and `write_report`."""

from __future__ import annotations

import os
import platform
import textwrap
from dataclasses import asdict
from pathlib import Path

from study_orderings import LABELS, ORDERINGS, difference_text, over_seeds, verdict
from study_plan import ALIASES, BC_TASKS, MASK_ABLATION, RECIPE, Scale, StudyRun, run_summary
from study_stages import Ledger

from crobo.figures import pyplot, save_figure
from crobo.models.masking import num_visible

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
    """The study's JSON: the recipe, what each method's runs are (`what_ran`: mask, frame gap,
    budget, FLOPs), the controls, each method's measured runs in the plan's order (whichever
    session measured them; an alias such as mask90 shares its target's runs), the ledger's
    seconds and machines, and which runs are still pending."""
    results: dict[str, list[dict]] = {}
    what_ran: dict[str, dict] = {}
    for run in runs:
        if run.method not in what_ran:  # the same for every seed
            what_ran[run.method] = run_summary(run, scale)
        if run.name in done:
            results.setdefault(run.method, []).append(done[run.name])
    for alias, target in ALIASES.items():
        if alias in methods and target in results:
            n = scale.mask_seeds if alias in MASK_ABLATION else scale.seeds
            results[alias] = results[target][:n]
        if alias in methods and target in what_ran:
            what_ran[alias] = what_ran[target]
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
        "what_ran": {m: what_ran[m] for m in methods if m in what_ran},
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


def _flops_cells(w: dict | None) -> list[str]:
    if not w:
        return ["-", "-"]
    return [f"{w['flops_per_pair'] / 1e9:.2f}", f"{w['flops'] / 1e15:.3f}"]


def _share(x: float) -> str:
    """0.890625 -> '89.06%', 0.9375 -> '93.75%', 0.75 -> '75%'."""
    return f"{x * 100:.2f}".rstrip("0").rstrip(".") + "%"


def _what_ran_text(study: dict) -> str:
    """Each method's mask, frame gap and budget, and its compute against the recipe's, from the
    runs' configs (study["what_ran"])."""
    what = study.get("what_ran")
    if not what:
        return ""
    lines = ["| method | target patches visible (share masked) | count rule | frame gap "
             "(paper preset's) | view pairs a step x steps | model GFLOP a view pair | "
             "x CroBo's |", "|" + " --- |" * 7]  # fmt: skip
    ref = what.get(RECIPE, next(iter(what.values())))["flops_per_pair"]
    for method, w in what.items():
        share = 1 - w["visible"] / w["patches"]
        gap = "-"
        if w["frame_gap"]:
            gap = f"[{', '.join(f'{g:g}' for g in w['frame_gap'])}] "
            gap += f"({'-'.join(f'{g:g}' for g in w['paper_frame_gap'])})"
        lines.append(
            f"| {LABELS.get(method, method)} | {w['visible']} of {w['patches']} ({_share(share)}; "
            f"nominal {_share(w['mask_ratio'])}) | {w['mask_count']} | {gap} | "
            f"{w['pairs_per_step']} x {w['steps']:,} = {w['pairs']:,} | "
            f"{w['flops_per_pair'] / 1e9:.2f} | {w['flops_per_pair'] / ref:.2f} |"
        )
    floor = sorted({(w["mask_ratio"], w["visible"], w["patches"]) for w in what.values()
                    if w["mask_count"] == "masked_floor"
                    and w["visible"] != round(w["patches"] * (1 - w["mask_ratio"]))})  # fmt: skip
    gaps: dict[tuple, list[str]] = {}
    for method, w in what.items():
        if w["frame_gap"] and method not in ALIASES:
            key = (*w["paper_frame_gap"], *w["frame_gap"])
            gaps.setdefault(key, []).append(LABELS.get(method, method))
    r = study["recipe"]
    notes = []
    if floor:
        kept = " and ".join(f'{v} of {n} visible at "{_share(q)}" ({_share(1 - v / n)} masked)'
                            for q, v, n in floor)  # fmt: skip
        official = " and ".join(str(num_visible(n, q, "visible_int")) for q, _, n in floor)
        notes.append(f"The CroBo runs' count rule, masked_floor (floor(rN) removed, the paper's "
                     f"text), left {kept}; the official code's int(N(1-r)) kept would leave "
                     f"{official}.")  # fmt: skip
    if gaps:
        mapped = "; ".join(f"{', '.join(names)}: {a:g}-{b:g} frames become [{c:g}, {d:g}]"
                           for (a, b, c, d), names in gaps.items())  # fmt: skip
        notes.append(f"In the {r['pre_frames']}-frame clips the gaps shrink ({mapped}).")
    patches = next(iter(what.values()))["patches"]  # the recipe's grid, every method's
    cost = {m: w["flops_per_pair"] / ref for m, w in what.items() if m not in ALIASES}
    cheap, dear = min(cost, key=cost.get), max(cost, key=cost.get)
    text = " ".join([
        "From each run's resolved config (benchmarks/study_plan.py; `what_ran` in the JSON).",
        f"Masks are counted on the recipe's grid of {patches} patches, so a rule's nominal",
        "ratio is not always the share it masks; frame gaps are the paper preset's scaled by the",
        "share of the longest paper gap (96 frames).", *notes,
        "The study compares the methods at equal view pairs (the same passes over the same",
        "clips), **not at equal compute**: a view pair's model FLOPs (crobo.models.flops,",
        "analytic, forward and backward; in the first table with the run's total) run from",
        f"{cost[cheap]:.2f}x CroBo's ({LABELS.get(cheap, cheap)}) to {cost[dear]:.2f}x",
        f"({LABELS.get(dear, dear)}).",
    ])  # fmt: skip
    return f"""
## What each run is

{textwrap.fill(text, 96, break_long_words=False, break_on_hyphens=False)}

{chr(10).join(lines)}
"""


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
    what_ran = study.get("what_ran", {})
    head = ["method", "seeds", "model GFLOP a view pair", "model PFLOP in all", *SHOWN,
            *(f"BC {t}" for t in tasks)]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for method, runs in study["runs"].items():
        cells = [LABELS.get(method, method), str(len(runs)), *_flops_cells(what_ran.get(method))]
        cells += [_cell(stats[method][k], spec[k]) for k in SHOWN]
        cells += [_cell(bc_stats[method][t], ".1f") for t in tasks]
        lines.append("| " + " | ".join(cells) + " |")
    for role, m in study["controls"].items():
        cells = [f"*{role}*", "-", "-", "-"]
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
{_what_ran_text(study)}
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
