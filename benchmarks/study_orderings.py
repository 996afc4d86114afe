"""Whether each of the paper's orderings holds in the family study, and by how much.

Every method of a seed is pre-trained from the same initialisation on the same clip order, so
two methods that share seeds are compared seed by seed: the mean of the per-seed differences and
its 95% t-interval over the n shared seeds (n - 1 degrees of freedom). What a seed does to every
method alike (a lucky initialisation, an easy clip order) drops out of the difference, which an
interval over each method's seeds on its own keeps. Methods that share fewer than two seeds are
compared by their own intervals over seeds (apart when they do not overlap).
"""

from __future__ import annotations

from crobo.evaluation.common import mean_ci

LABELS = {
    "crobo_cpu": "CroBo (Crop)", "time": "Time", "timecrop": "Time+Crop", "tobo": "ToBo",
    "mae": "MAE", "siammae": "SiamMAE", "cropmae": "CropMAE", "mask75": "CroBo mask 75%",
    "mask90": "CroBo mask 90%", "mask95": "CroBo mask 95%",
}  # fmt: skip
CROP_TIME = ("crobo_cpu", "time", "timecrop")
MASKS = ("mask95", "mask90", "mask75")
FAMILY = ("crobo_cpu", "tobo", "mae")
# (claim, metric, methods from best to worst, True when higher is better)
ORDERINGS = (
    ("Crop > Time > Time+Crop (positions R2)", "positions_r2", CROP_TIME, True),
    ("mask 95 > 90 > 75 (positions R2)", "positions_r2", MASKS, True),
    ("CroBo > ToBo > MAE on what-is-where (positions R2)", "positions_r2", FAMILY, True),
    ("CroBo > ToBo > MAE on what-is-where (colour grid)", "grid_colour_acc", FAMILY, True),
    ("CroBo straighter than MAE (curvature, CLEVR)", "curvature_deg", ("crobo_cpu", "mae"), False),
    ("CroBo straighter than MAE (curvature, real clip)", "curvature_iscc_deg", ("crobo_cpu", "mae"),
     False),
)  # fmt: skip


def over_seeds(runs: list[dict], key: str) -> dict:
    """Mean and 95% t-interval half-width over a method's seeds."""
    values = [r[key] for r in runs if r.get(key) is not None]
    if not values:
        return {"mean": None, "ci95": None, "n": 0}
    return mean_ci(values).as_dict()


def difference(a: list[dict], b: list[dict], key: str) -> dict:
    """`key` of runs `a` less that of runs `b`. Paired where they share two or more seeds: the
    mean per-seed difference with its 95% t-interval (`lo`, `hi`) over the `n` shared seeds.
    Otherwise unpaired: the difference of the means, with each side's interval over its seeds
    (`a`, `b`: over_seeds)."""
    va = {r["seed"]: r[key] for r in a if r.get(key) is not None}
    vb = {r["seed"]: r[key] for r in b if r.get(key) is not None}
    shared = sorted(va.keys() & vb.keys())
    if len(shared) >= 2:
        ci = mean_ci([va[s] - vb[s] for s in shared])
        lo, hi = ci.mean - ci.half_width, ci.mean + ci.half_width
        return {"paired": True, "mean": ci.mean, "lo": lo, "hi": hi, "n": len(shared)}
    sa, sb = over_seeds(a, key), over_seeds(b, key)
    return {"paired": False, "mean": sa["mean"] - sb["mean"], "a": sa, "b": sb}


def apart(d: dict) -> bool | None:
    """Whether a difference is told apart from none: a paired interval excludes 0, or unpaired
    intervals do not overlap; None where a side has one seed (no interval)."""
    if d["paired"]:
        return d["lo"] > 0 or d["hi"] < 0
    ha, hb = d["a"]["ci95"], d["b"]["ci95"]
    if ha is None or hb is None:
        return None
    return abs(d["mean"]) > ha + hb


def verdict(runs: dict[str, list[dict]], key: str, methods: tuple[str, ...], higher: bool) -> dict:
    """A claim's verdict: "holds" (means in the claimed order, each neighbouring pair apart),
    "in order, not apart", "does not hold: <the order measured>, apart | not apart" (the measured
    neighbours apart or not; "apart only A > B" names the ones apart where some are), a note
    where a pair has one seed, or "not measured"; and the neighbouring differences in the order
    measured (`differences`: (better, worse, difference))."""
    stats = {m: over_seeds(runs.get(m, []), key) for m in methods}
    if any(s["mean"] is None for s in stats.values()):
        return {"verdict": "not measured", "differences": []}
    sign = 1 if higher else -1
    measured = sorted(methods, key=lambda m: sign * stats[m]["mean"], reverse=True)
    diffs = [(a, b, difference(runs[a], runs[b], key)) for a, b in zip(measured, measured[1:])]
    flags = [apart(d) for _, _, d in diffs]
    better = " > " if higher else " < "  # by the metric: higher or lower is better
    if None in flags:
        sep = "one seed: no interval"
    elif all(flags) or not any(flags):
        sep = "apart" if all(flags) else "not apart"
    else:  # name the neighbours that are apart
        pairs = [f"{LABELS.get(a, a)}{better}{LABELS.get(b, b)}" for (a, b, _), f in
                 zip(diffs, flags) if f]  # fmt: skip
        sep = f"apart only {', '.join(pairs)}"
    if measured != list(methods):
        order = better.join(LABELS.get(m, m) for m in measured)
        text = f"does not hold: {order}, {sep}"
    elif sep == "apart":
        text = "holds"
    else:
        text = f"in order ({sep})" if sep.startswith("one") else f"in order, {sep}"
    return {"verdict": text, "differences": diffs}


def difference_text(a: str, b: str, d: dict, spec: str) -> str:
    """'MAE - CroBo (Crop) +0.050 [+0.028, +0.071], paired over 3 seeds' (or unpaired, with each
    side's mean and interval over its seeds)."""
    head = f"{LABELS.get(a, a)} − {LABELS.get(b, b)} {format(d['mean'], '+' + spec)}"
    if d["paired"]:
        lo, hi = format(d["lo"], "+" + spec), format(d["hi"], "+" + spec)
        return f"{head} [{lo}, {hi}], paired over {d['n']} seeds"

    def side(s: dict) -> str:
        half = f" ± {format(s['ci95'], spec)}" if s["ci95"] is not None else ""
        return f"{format(s['mean'], spec)}{half} ({s['n']} seeds)"

    return f"{head}, unpaired: {side(d['a'])} against {side(d['b'])}"
