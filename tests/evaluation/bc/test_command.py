import json
import os
from pathlib import Path

import pytest
from conftest import run_cli

from crobo.errors import ConfigError, CroboError, DataError
from crobo.evaluation.bc.command import main

HERE = Path(__file__).resolve().parent


def test_tiny_end_to_end_run_through_the_cli(reacher_demos, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PYTHONPATH", str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "bc"
    args = [
        "--suite",
        "dmc",
        "--tasks",
        "reacher/easy",
        "--encoders",
        "py:standin_encoder:make",
        "--demos",
        str(reacher_demos.parent),
        "--out",
        str(out),
        "--budget",
        "quick",
        "--max-demos",
        "2",
        "--epochs",
        "4",
        "--eval-every",
        "2",
        "--rollouts",
        "2",
        "--seeds",
        "0",
        "--workers",
        "2",
    ]
    run_cli("eval", "bc", *args)
    run = json.loads(
        (out / "runs" / "reacher_easy" / "py_standin_encoder_make" / "seed0.json").read_text()
    )
    assert [u for u, _ in run["curve"]] == [3, 4]  # CortexBench: after 0-based epoch 2, the last
    assert run["peak"] == max(s for _, s in run["curve"]) and run[
        "normalized_peak"
    ] == pytest.approx(run["peak"] / 10)
    assert run["feature_frames_encoded"] == 60 and run["rollout_frames_encoded"] == 2 * 2 * 30
    assert run["settings"]["env"]["size"] == 32 and run["extra"]["input_dim"] == 96
    assert (out / "curves_reacher_easy.png").stat().st_size > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["table"]["py:standin_encoder:make"]["reacher/easy"]["n"] == 1
    assert "| model | reacher/easy |" in (out / "summary.md").read_text()
    assert main(args) == 0  # again, in this process: the finished run is kept, not retrained
    assert "kept" in capsys.readouterr().out
    with pytest.raises(ConfigError, match="other settings"):
        main([a if a != "4" else "6" for a in args])  # --epochs 6 into the same --out


def test_bad_inputs_give_clear_errors(reacher_demos, tmp_path):
    base = ["--encoders", "state", "--out", str(tmp_path / "o")]
    proc = run_cli(
        "eval",
        "bc",
        *base,
        "--tasks",
        "reacher/easy",
        "--demos",
        str(tmp_path / "none"),
        check=False,
    )
    assert proc.returncode == 1 and "no demonstrations of reacher/easy found" in proc.stderr
    with pytest.raises(DataError, match="holds demos of reacher/easy, not walker/stand"):
        main(base + ["--tasks", "walker/stand", "--demos", str(reacher_demos)])
    with pytest.raises(ConfigError, match="Valid: walker/stand"):
        main(base + ["--tasks", "reacher/hard"])
    with pytest.raises(ConfigError, match="Valid: dmc, kitchen"):
        main(base + ["--suite", "atari", "--tasks", "pong"])
    with pytest.raises(ConfigError, match="applies to the dmc suite"):
        main(base + ["--suite", "kitchen", "--tasks", "light_on", "--pickle-action-repeat", "2"])
    assert not (tmp_path / "o").exists()  # every refusal above left no --out folder behind


def test_a_refused_encoder_leaves_no_out_folder(reacher_demos, tmp_path):
    out = tmp_path / "o"
    args = ["--tasks", "reacher/easy", "--demos", str(reacher_demos), "--out", str(out)]
    with pytest.raises(CroboError):
        main(args + ["--encoders", "state", "runs/does-not-exist"])
    assert not out.exists()
