"""The family study's ledger: entries round-trip under their key; a stale or broken entry is
refused with its path named, and left on disk as it was."""

import json
import sys

import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_stages import Ledger, recipe_key, shown  # noqa: E402


def test_ledger_round_trip_and_seconds(tmp_path):
    ledger = Ledger(tmp_path / "runs")
    assert ledger.get("crobo_cpu_s0", "k") is None and ledger.seconds() == 0.0
    ledger.put("crobo_cpu_s0", "k", {"positions_r2": 0.5}, 120.0)
    ledger.put("controls", "c", {"ceiling": {}}, 30.0)
    assert ledger.get("crobo_cpu_s0", "k") == {"positions_r2": 0.5}
    assert ledger.seconds() == 150.0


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
