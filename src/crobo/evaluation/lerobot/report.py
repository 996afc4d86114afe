"""One row of the "two harnesses, one answer" table: lerobot-eval's and crobo's per-episode
results side by side, how many episodes are equal, each harness's figure with its interval, and
the row as markdown. Pure: no lerobot, no simulator."""

from __future__ import annotations

import numpy as np

from crobo.evaluation.bc.stats import mean_ci, wilson

HEADER = (
    "| task | camera | encoder | demos | train steps | episodes (seeds) | lerobot-eval | "
    "crobo rollout | episodes equal | demos s | export s | train s | lerobot-eval s | crobo s |"
)
RULE = "|" + " --- |" * (HEADER.count("|") - 1)
STAGES = ("demos", "export", "train", "lerobot_eval", "crobo_rollout")


def lerobot_episodes(suite: str, info: dict) -> list[dict]:
    """lerobot-eval's eval_info.json as one dict per episode, crobo's keys: kitchen
    {"success", "solved_steps"} (its sum_rewards counts solved steps), DMC {"return"}."""
    tasks = info.get("per_task", [])
    if len(tasks) != 1:
        raise ValueError(f"eval_info.json has {len(tasks)} tasks; one is expected")
    metrics = tasks[0]["metrics"]
    if suite == "dmc":
        return [{"return": float(r)} for r in metrics["sum_rewards"]]
    return [
        {"success": bool(s), "solved_steps": int(round(r))}
        for s, r in zip(metrics["successes"], metrics["sum_rewards"], strict=True)
    ]


def figure(suite: str, episodes: list[dict]) -> dict:
    """Kitchen: success rate and its Wilson 95% interval; DMC: mean return and its t 95%
    interval."""
    n = len(episodes)
    if suite == "dmc":
        ci = mean_ci([e["return"] for e in episodes])
        return {"mean_return": ci.mean, "half_width": ci.half_width, "n": n}
    k = sum(bool(e["success"]) for e in episodes)
    low, high = wilson(k, n)
    return {"successes": k, "n": n, "rate": k / n, "wilson95": [low, high]}


def compare(suite: str, lerobot: list[dict], crobo: list[dict], seeds: list[int]) -> dict:
    """Episode i of both harnesses (seed seeds[i]) side by side; equal means every field equal
    (kitchen: success and solved steps; DMC: the return, exactly)."""
    if not len(lerobot) == len(crobo) == len(seeds):
        raise ValueError(
            f"lerobot-eval has {len(lerobot)} episodes, crobo {len(crobo)}, seeds {len(seeds)}"
        )
    keys = ["return"] if suite == "dmc" else ["success", "solved_steps"]
    rows = []
    for seed, a, b in zip(seeds, lerobot, crobo, strict=True):
        row = {"seed": seed, **{f"lerobot_{k}": a[k] for k in keys}}
        row |= {f"crobo_{k}": b[k] for k in keys}
        row["equal"] = all(a[k] == b[k] for k in keys)
        rows.append(row)
    out = {
        "episodes": rows,
        "equal": sum(r["equal"] for r in rows),
        "n": len(rows),
        "lerobot": figure(suite, lerobot),
        "crobo": figure(suite, crobo),
    }
    if suite == "dmc":  # continuous rewards may differ in the last bits (float64 sum order)
        diff = np.abs(np.subtract([e["return"] for e in lerobot], [e["return"] for e in crobo]))
        out["max_abs_return_difference"] = float(diff.max())
    return out


def figure_text(fig: dict) -> str:
    if "mean_return" in fig:
        return f"{fig['mean_return']:.1f} ± {fig['half_width']:.1f}"
    low, high = fig["wilson95"]
    rate = f"{fig['successes']}/{fig['n']} = {100 * fig['rate']:.0f}%"
    return f"{rate} [{100 * low:.0f}, {100 * high:.0f}]"


def seconds_text(seconds: float | None) -> str:
    return "cached" if seconds is None else f"{seconds:.0f}"


def markdown_row(row: dict) -> str:
    """The row's settings, both figures, k/N equal and each stage's wall time (seconds; "cached"
    when the stage's output was there before this harness timed it)."""
    spec, result = row["spec"], row["result"]
    first = spec["seed"]
    cells = [
        spec["task"],
        spec.get("camera") or "-",
        f"`{spec['encoder']}`",
        str(spec["demos"]),
        str(spec["steps"]),
        f"{spec['episodes']} ({first}-{first + spec['episodes'] - 1})",
        figure_text(result["lerobot"]),
        figure_text(result["crobo"]),
        f"{result['equal']}/{result['n']}",
        *(seconds_text(row["seconds"].get(stage)) for stage in STAGES),
    ]
    return "| " + " | ".join(cells) + " |"


def table(rows: list[dict]) -> str:
    return "\n".join([HEADER, RULE, *(markdown_row(r) for r in rows)])
