import json

import pytest

from crobo.evaluation.bc.summary import plot_curves, summarize, write_summary


def fake_runs():
    runs = []
    for enc, peaks in {"a": [90.0, 92.0, 94.0], "b": [50.0]}.items():
        for p in peaks:
            runs.append(
                {
                    "encoder_spec": enc,
                    "task": "reacher/easy",
                    "normalized_peak": p,
                    "curve": [[5, p * 5], [10, p * 10]],
                }
            )
    runs.append(
        {
            "encoder_spec": "a",
            "task": "walker/stand",
            "normalized_peak": 60.0,
            "curve": [[5, 1.0], [10, 600.0]],
        }
    )
    return runs


def test_table_rows_are_encoders_and_cells_mean_ci(tmp_path):
    table = summarize(fake_runs(), ["reacher/easy", "walker/stand"], ["a", "b"])
    cell = table["a"]["reacher/easy"]
    assert cell["mean"] == pytest.approx(92.0) and cell["n"] == 3
    assert cell["ci95"] == pytest.approx(4.302653 * 2.0 / 3**0.5, rel=1e-5)
    assert table["a"]["mean"]["mean"] == pytest.approx(76.0) and "mean" not in table["b"]
    write_summary(
        tmp_path, table, ["reacher/easy", "walker/stand"], ["budget quick"], "normalized score"
    )
    md = (tmp_path / "summary.md").read_text()
    assert "| model | reacher/easy | walker/stand | mean |" in md
    assert (
        "| a | 92.0 ± 5.0 (n=3) | 60.0 (n=1) | 76.0 |" in md and "| b | 50.0 (n=1) | - | - |" in md
    )
    assert json.loads((tmp_path / "summary.json").read_text())["notes"] == ["budget quick"]


def test_curve_plot_is_written(tmp_path):
    runs = [r for r in fake_runs() if r["task"] == "reacher/easy"]
    by_enc = {e: [r for r in runs if r["encoder_spec"] == e] for e in ("a", "b")}
    plot_curves(
        "reacher/easy", by_enc, tmp_path / "c.png", "epoch", lambda s: s / 10, "normalized score"
    )
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"


def test_nine_task_table_uses_the_paper_names_and_order(tmp_path):
    tasks = ["knob1_on", "light_on", "sdoor_open", "ldoor_open", "micro_open", "walker/stand"]
    runs = [{"encoder_spec": "a", "task": t, "normalized_peak": 50.0} for t in tasks]
    table = summarize(runs, tasks, ["a"], mean=False)  # success % and DMC scores: no mean
    write_summary(tmp_path, table, tasks, [], "kitchen: success %; dmc: normalized score")
    md = (tmp_path / "summary.md").read_text()
    assert "| model | Knob | Light | Sdoor | Ldoor | Micro | walker/stand |" in md
    assert "mean" not in table["a"]
