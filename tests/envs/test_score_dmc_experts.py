"""scripts/score_dmc_experts.py --promote ships a candidate only when it reaches its target."""

import json
import shutil

import pytest
from conftest import load_script

from crobo.envs.dmc_experts import expert_path


@pytest.fixture
def scorer():
    return load_script("score_dmc_experts")


@pytest.fixture
def folders(tmp_path, monkeypatch):
    """A candidates folder holding the shipped walker/stand expert, and a stand-in shipped
    folder holding a placeholder pair that a promotion replaces."""
    candidates, shipped = tmp_path / "candidates", tmp_path / "shipped"
    candidates.mkdir()
    shipped.mkdir()
    for suffix in (".safetensors", ".json"):
        shutil.copyfile(
            expert_path("walker/stand").with_suffix(suffix), candidates / f"walker_stand{suffix}"
        )
        (shipped / f"walker_stand{suffix}").write_text("the shipped one")
    monkeypatch.setattr("crobo.envs.dmc_experts.EXPERT_DIR", shipped)
    return candidates, shipped


def test_a_candidate_at_its_target_is_shipped_with_its_score(scorer, folders, capsys):
    candidates, shipped = folders
    argv = ["--tasks", "walker/stand", "--episodes", "2", "--root", str(candidates)]
    assert scorer.main([*argv, "--promote"]) == 0
    assert "promoted:" in capsys.readouterr().out
    weights = (candidates / "walker_stand.safetensors").read_bytes()
    assert (shipped / "walker_stand.safetensors").read_bytes() == weights
    info = json.loads((shipped / "walker_stand.json").read_text())
    held = info["held_out_action_repeat_2"]
    assert held["seeds"] == [20000, 20001] and held["mean_return"] >= 900
    assert not list(shipped.glob("*.tmp"))


def test_a_candidate_below_its_target_leaves_the_shipped_one(scorer, folders, monkeypatch, capsys):
    candidates, shipped = folders
    monkeypatch.setitem(scorer.TARGET, "walker/stand", 10_000)
    argv = ["--tasks", "walker/stand", "--episodes", "2", "--root", str(candidates), "--promote"]
    assert scorer.main(argv) == 0
    assert "not promoted:" in capsys.readouterr().out
    assert (shipped / "walker_stand.safetensors").read_text() == "the shipped one"
    assert (shipped / "walker_stand.json").read_text() == "the shipped one"
    with pytest.raises(SystemExit):  # promoting the shipped folder onto itself is refused
        scorer.main(["--tasks", "walker/stand", "--root", str(shipped), "--promote"])
