"""BC outputs people read: a learning-curve PNG per task and the summary table (paper layout)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from crobo.evaluation.bc.stats import mean_ci


def plot_curves(
    task: str, runs_by_encoder: dict[str, list[dict]], path: Path, unit: str, normalize, ylabel: str
) -> None:
    """Score vs epoch/step: a line per encoder (mean over seeds) and a band (min..max over
    seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for encoder, runs in runs_by_encoder.items():
        xs = [u for u, _ in runs[0]["curve"]]
        scores = np.array(
            [[normalize(s) for _, s in r["curve"]] for r in runs if len(r["curve"]) == len(xs)]
        )
        ax.plot(xs, scores.mean(0), marker="o", ms=3, label=f"{encoder} (n={len(scores)})")
        if len(scores) > 1:
            ax.fill_between(xs, scores.min(0), scores.max(0), alpha=0.2)
    ax.set_xlabel(unit)
    ax.set_ylabel(ylabel)
    ax.set_title(task)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


# The paper's column names for the kitchen tasks (its DMC columns are the task names).
PAPER_LABELS = {
    "knob1_on": "Knob",
    "light_on": "Light",
    "sdoor_open": "Sdoor",
    "ldoor_open": "Ldoor",
    "micro_open": "Micro",
}


def summarize(runs: list[dict], tasks: list[str], encoders: list[str], mean: bool = True) -> dict:
    """Per (encoder, task): mean and 95% CI of the normalized peak over runs; plus the mean over
    the tasks when there are several and `mean` (off when the tasks mix suites' scores)."""
    table: dict = {}
    for enc in encoders:
        row = {}
        for task in tasks:
            peaks = [
                r["normalized_peak"] for r in runs if r["encoder_spec"] == enc and r["task"] == task
            ]
            if peaks:
                ci = mean_ci(peaks)
                row[task] = {"mean": ci.mean, "ci95": ci.half_width, "n": ci.n, "peaks": peaks}
        if mean and len(tasks) > 1 and len(row) == len(tasks):
            row["mean"] = {"mean": float(np.mean([row[t]["mean"] for t in tasks])), "n": len(tasks)}
        table[enc] = row
    return table


def table_cells(table: dict, tasks: list[str]) -> tuple[list[str], list[list[str]]]:
    """Column names (the tasks in the paper's names, + mean when the table has one) and one row
    of cell texts per encoder: mean ± 95% CI (n)."""
    keys = tasks + (["mean"] if any("mean" in row for row in table.values()) else [])
    cols = [PAPER_LABELS.get(k, k) for k in keys]
    rows = []
    for enc, row in table.items():
        cells = []
        for c in keys:
            cell = row.get(c)
            if cell is None:
                cells.append("-")
            elif c == "mean":
                cells.append(f"{cell['mean']:.1f}")
            else:
                cells.append(
                    f"{cell['mean']:.1f} ± {cell['ci95']:.1f} (n={cell['n']})"
                    if cell["n"] > 1
                    else f"{cell['mean']:.1f} (n=1)"
                )
        rows.append([enc, *cells])
    return cols, rows


def write_summary(out: Path, table: dict, tasks: list[str], notes: list[str], metric: str) -> None:
    """summary.json and summary.md: rows = encoders, columns = tasks (+ mean), cells = mean ± CI."""
    (out / "summary.json").write_text(
        json.dumps({"tasks": tasks, "table": table, "notes": notes, "metric": metric}, indent=1)
        + "\n"
    )
    cols, rows = table_cells(table, tasks)
    lines = ["| model | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    text = (
        f"{metric[:1].upper()}{metric[1:]} (peak over evaluations, mean ± 95% CI over runs)\n\n"
        + "\n".join(lines)
    )
    text += "\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    (out / "summary.md").write_text(text)
