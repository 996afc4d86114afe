"""The family study end to end at toy size: every stage, the JSON's contract, the report, a
second run that reuses every finished stage, and a stage of another recipe made again."""

import json
import os
import subprocess
import sys

import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_stages import recipe_key  # noqa: E402

KEYS = ("positions_r2", "grid_colour_acc", "count_acc", "motion_r2", "curvature_deg")


def _study(tmp_path, *extra, work="work"):
    return subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "family_study.py"), "--toy",
         "--work", str(tmp_path / work), "--results", str(tmp_path / "out"),
         "--docs", str(tmp_path / "docs"), "--methods", "crobo_cpu,mask90", *extra],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip


# 188 s of an 18-minute quick run on the slowest 2-core VM seen: slow, so `scripts/test.sh`
# stays near 15 minutes there; the study's refusals of stale stages are quick tests in
# test_study_ledger.py
@pytest.mark.slow
def test_family_study_toy_end_to_end_and_resumes(tmp_path):
    proc = _study(tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    study = json.loads((tmp_path / "out" / "family_study.json").read_text())
    assert set(study) >= {"recipe", "controls", "runs"}
    for role in ("ceiling", "random", "pixels"):
        m = study["controls"][role]
        assert all(k in m for k in KEYS), (role, sorted(m))
        assert "context_gain" not in m
        assert 0.0 <= m["curvature_deg"] <= 180.0
    assert set(study["controls"]["state"]["bc"]) == {"reacher/easy", "sdoor_open"}
    assert set(study["runs"]) == {"crobo_cpu", "mask90"}
    (run,) = study["runs"]["crobo_cpu"]
    assert all(run[k] is not None for k in (*KEYS, "context_gain"))
    assert run["seed"] == 0 and set(run["bc"]) == {"reacher/easy", "sdoor_open"}
    assert 0 < run["pretrain_cores_used"] <= os.cpu_count() + 0.5
    assert "pre-training used" in proc.stdout
    assert study["runs"]["mask90"] == study["runs"]["crobo_cpu"]  # the recipe is the 90% run
    report = (tmp_path / "docs" / "STUDY.md").read_text()
    assert "CroBo (Crop)" in report and "Crop > Time > Time+Crop" in report
    assert (tmp_path / "docs" / "study_positions.png").stat().st_size > 1000
    again = _study(tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    stages = [ln for ln in again.stdout.splitlines() if ln.startswith("[study ")]
    assert stages and all("reused" in ln for ln in stages), stages
    assert "$ crobo" not in again.stdout
    # Not in the ledger, the run's stages are served from the work folder, each under the recipe
    # kept beside it; one made by another recipe (here: other probe settings) is made again.
    entry = tmp_path / "out" / "family_study_runs" / "crobo_cpu_s0.json"
    entry.unlink()
    record = tmp_path / "work" / "runs" / "crobo_cpu_s0" / "probe.recipe.json"
    kept = json.loads(record.read_text())
    assert kept["recipe"]["config"]["model"]["mask_count"] == "masked_floor"  # as measured
    other = {**kept["recipe"], "measure": ["eval probe", "--probe", "ridge"]}
    record.write_text(json.dumps({"key": recipe_key(**other), "recipe": other}))
    rerun = _study(tmp_path)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "$ crobo eval probe --encoder" in rerun.stdout and "$ crobo pretrain" not in rerun.stdout
    assert "crobo_cpu_s0: probe: made by another recipe (measure" in rerun.stdout
    assert (record.parent / f"probe.stale-{recipe_key(**other)}" / "results.json").exists()
    assert json.loads(record.read_text()) == kept and entry.exists()
    # Another machine: no work folder (videos, checkpoints), only the ledger beside the results.
    elsewhere = _study(tmp_path, work="elsewhere")
    assert elsewhere.returncode == 0, elsewhere.stderr[-3000:]
    assert "$ crobo" not in elsewhere.stdout and not (tmp_path / "elsewhere").exists()
    redo = json.loads((tmp_path / "out" / "family_study.json").read_text())
    assert redo["runs"] == study["runs"] and redo["complete"] and redo["pending"] == []
    assert set(redo["machines"]) == {"controls", "crobo_cpu_s0"}
    assert all(m["auto_precision"] in ("bf16", "fp32") for m in redo["machines"].values())
    assert "Measured on:" in (tmp_path / "docs" / "STUDY.md").read_text()
    # An entry measured under another recipe is refused, and left as it was.
    stale = json.loads(entry.read_text())
    stale["key"] = "0" * 16
    entry.write_text(json.dumps(stale))
    refused = _study(tmp_path, work="elsewhere")
    assert refused.returncode != 0 and "crobo_cpu_s0.json" in refused.stderr
    assert "delete the entry" in refused.stderr
    assert json.loads(entry.read_text()) == stale
    # Stopped before the run: the JSON and the report say what is still to measure.
    entry.unlink()
    part = _study(tmp_path, "--stop-after", "1e-9")
    assert part.returncode == 0, part.stderr[-3000:]
    partial = json.loads((tmp_path / "out" / "family_study.json").read_text())
    assert not partial["complete"] and partial["pending"] == ["crobo_cpu_s0"]
    assert partial["runs"] == {} and "Part-way" in (tmp_path / "docs" / "STUDY.md").read_text()
    # --report-only measures nothing: the same partial report from the ledger alone, no work
    # folder made, and with no ledger at all it refuses.
    (tmp_path / "docs" / "STUDY.md").unlink()
    only = _study(tmp_path, "--report-only", work="nowhere")
    assert only.returncode == 0, only.stderr[-3000:]
    assert "$ crobo" not in only.stdout and not (tmp_path / "nowhere").exists()
    assert json.loads((tmp_path / "out" / "family_study.json").read_text()) == partial
    assert "Part-way" in (tmp_path / "docs" / "STUDY.md").read_text()
    empty = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "family_study.py"), "--toy", "--report-only",
         "--work", str(tmp_path / "w2"), "--results", str(tmp_path / "none"),
         "--docs", str(tmp_path / "d2")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert empty.returncode != 0 and "no controls in the ledger" in empty.stderr
