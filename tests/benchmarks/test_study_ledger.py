"""The family study's ledger: entries round-trip under their key; a stale or broken entry is
refused with its path named, and left on disk as it was."""

import json
import sys

import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_stages import Ledger, Progress, recipe_key, shown  # noqa: E402


def test_ledger_round_trip_and_seconds(tmp_path):
    ledger = Ledger(tmp_path / "runs")
    assert ledger.get("crobo_cpu_s0", "k") is None and ledger.seconds() == 0.0
    ledger.put("crobo_cpu_s0", "k", {"positions_r2": 0.5}, 120.0)
    ledger.put("controls", "c", {"ceiling": {}}, 30.0)
    assert ledger.get("crobo_cpu_s0", "k") == {"positions_r2": 0.5}
    assert ledger.seconds() == 150.0


def test_median_seconds_of_named_entries(tmp_path):
    ledger = Ledger(tmp_path)
    assert ledger.median_seconds({"a"}) is None
    for name, sec in (("a", 100.0), ("b", 1000.0), ("c", 1200.0), ("controls", 5000.0)):
        ledger.put(name, "k", {}, sec)
    assert ledger.median_seconds({"a", "b", "c"}) == 1000.0  # a resumed run (100 s) barely counts
    assert ledger.median_seconds({"a", "b"}) == 550.0
    assert ledger.median_seconds({"controls", "missing"}) == 5000.0
    assert ledger.names() == {"a", "b", "c", "controls"}


def test_eta_sums_each_kind_of_stage_at_its_own_pace(capsys):
    # 2 render stages, 12 run stages (2 runs of 6) with a ledger prior of 200 s a run stage
    # from two runs measured earlier (12 stages)
    progress = Progress(totals={"data": 2, "run": 12}, prior={"run": (200.0, 12)})
    progress.begin("data")
    progress.stage("render pre", 1200.0)  # one slow render must not make every run stage slow
    assert progress.eta() == 1200.0 + 12 * 200.0
    progress.ledger("data", 1)
    progress.begin("run")
    progress.ledger("a_s0", 6)  # done in an earlier run of the command: no time of its own
    assert progress.eta() == 6 * 200.0
    # measured now: one long stage joins the prior's 12 instead of pricing the 5 short ones left
    progress.stage("b_s0: pre-train", 600.0)
    assert progress.eta() == pytest.approx(5 * (600.0 + 12 * 200.0) / 13)
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("[study 9/14] b_s0: pre-train: 10.0 min") and "ETA 0.32 h" in line
    for name in ("probe", "gain", "curvature", "curvature iscc", "bc"):
        progress.stage(f"b_s0: {name}", 20.0)
    assert progress.eta() == 0.0
    with pytest.raises(ValueError, match="controls"):
        progress.begin("controls")


def test_recipe_key_depends_on_every_part():
    base = recipe_key(scale={"seeds": 3}, preset="crobo_cpu", overrides=("a=1",), seed=0)
    assert base == recipe_key(scale={"seeds": 3}, preset="crobo_cpu", overrides=["a=1"], seed=0)
    assert base != recipe_key(scale={"seeds": 3}, preset="crobo_cpu", overrides=("a=1",), seed=1)
    assert base != recipe_key(scale={"seeds": 2}, preset="crobo_cpu", overrides=("a=1",), seed=0)


@pytest.mark.parametrize("text", ["{not json", '{"metrics": {}}', "[1, 2]"])
def test_broken_entry_is_refused_and_kept(tmp_path, text):
    path = tmp_path / "mae_s1.json"
    path.write_text(text)
    with pytest.raises(SystemExit, match="mae_s1.json.*unreadable"):
        Ledger(tmp_path).get("mae_s1", "k")
    assert path.read_text() == text


def test_entry_under_another_key_is_refused(tmp_path):
    Ledger(tmp_path).put("mae_s1", "old", {"positions_r2": 0.1}, 1.0)
    before = (tmp_path / "mae_s1.json").read_text()
    with pytest.raises(SystemExit, match="recipe key old.*delete the entry"):
        Ledger(tmp_path).get("mae_s1", "new")
    assert json.loads((tmp_path / "mae_s1.json").read_text()) == json.loads(before)


def test_printed_commands_cut_long_video_lists():
    videos = [f"data/v{i:03d}.mp4" for i in range(128)]
    line = shown(["eval", "recon", "--videos", *videos, "--out", "r", "--force"])
    assert line == (
        "eval recon --videos data/v000.mp4 data/v001.mp4 data/v002.mp4 ... (125 more) "
        "--out r --force"
    )
    short = ["eval", "straightness", "--videos", "a.mp4", "b.mp4", "--frames", "24"]
    assert shown(short) == " ".join(short)
