import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli, run_cli_here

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
    proc = run_cli_here(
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
    with pytest.raises(ConfigError, match="Valid: kitchen, dmc, dmc_official, all"):
        main(base + ["--suite", "atari", "--tasks", "pong"])
    with pytest.raises(ConfigError, match="applies to the dmc and dmc_official suites"):
        main(base + ["--suite", "kitchen", "--tasks", "light_on", "--pickle-action-repeat", "2"])
    assert not (tmp_path / "o").exists()  # every refusal above left no --out folder behind


def test_a_refused_encoder_leaves_no_out_folder(reacher_demos, tmp_path):
    out = tmp_path / "o"
    args = ["--tasks", "reacher/easy", "--demos", str(reacher_demos), "--out", str(out)]
    with pytest.raises(CroboError):
        main(args + ["--encoders", "state", "runs/does-not-exist"])
    assert not out.exists()


def test_suites_and_tasks_are_chosen_in_the_papers_order(tmp_path):
    from crobo.evaluation.bc.command import choose_suites, parse_args

    def chosen(*extra):
        args = parse_args(["--encoders", "state", "--out", str(tmp_path), *extra])
        return {name: tasks for name, (_, tasks) in choose_suites(args).items()}

    everything = chosen("--suite", "all")
    assert list(everything) == ["kitchen", "dmc"]
    assert everything["kitchen"][0] == "knob1_on" and len(sum(everything.values(), [])) == 9
    mixed = chosen("--suite", "dmc,kitchen", "--tasks", "reacher/easy", "sdoor_open")
    assert mixed == {"kitchen": ["sdoor_open"], "dmc": ["reacher/easy"]}
    with pytest.raises(ConfigError, match="Valid: knob1_on"):
        chosen("--suite", "all", "--tasks", "kettle")
    with pytest.raises(ConfigError, match="--steps applies"):
        chosen("--suite", "dmc", "--steps", "10")
    with pytest.raises(ConfigError, match="Valid: kitchen, dmc, dmc_official, all"):
        chosen("--suite", "kitchen,atari")


def test_cheetah_run_runs_only_when_named(tmp_path):
    from crobo.evaluation.bc.command import choose_suites, parse_args

    def chosen(*extra):
        args = parse_args(["--encoders", "state", "--out", str(tmp_path), *extra])
        return {name: tasks for name, (_, tasks) in choose_suites(args).items()}

    paper = ["walker/stand", "walker/walk", "reacher/easy", "finger/spin"]
    assert chosen() == {"dmc": paper}  # the default suite, dmc
    assert chosen("--suite", "all")["dmc"] == paper  # the paper's nine, no cheetah/run
    assert chosen("--tasks", "cheetah/run") == {"dmc": ["cheetah/run"]}
    named = chosen("--suite", "all", "--tasks", "cheetah/run", "walker/stand", "light_on")
    assert named == {"kitchen": ["light_on"], "dmc": ["walker/stand", "cheetah/run"]}
    official = paper[:3] + ["cheetah/run", "finger/spin"]  # eval_run.sh's five, in its order
    assert chosen("--suite", "dmc_official") == {"dmc_official": official}
    with pytest.raises(ConfigError, match="suites dmc and dmc_official both run walker/stand"):
        chosen("--suite", "dmc,dmc_official")


@pytest.mark.slow
def test_two_suites_in_one_command(reacher_demos, tmp_path, monkeypatch):
    # ~40 s: 2 kitchen demos recorded at 32 px, then a tiny run of each suite.
    monkeypatch.setenv("PYTHONPATH", str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    root = tmp_path / "demos"
    for camera in ("left_cap2", "right_cap2"):
        folder = root / f"sdoor_open_{camera}"
        args = ["--camera", camera, "--episodes", "1", "--size", "32", "--out", folder]
        run_cli("demos", "kitchen", "sdoor_open", *args)
    os.symlink(reacher_demos, root / "reacher_easy")
    out = tmp_path / "bc"
    run_cli(
        "eval", "bc", "--suite", "all", "--tasks", "sdoor_open", "reacher/easy",
        "--encoders", "py:standin_encoder:make", "--demos", root, "--out", out,
        "--budget", "quick", "--max-demos", "1", "--steps", "4", "--epochs", "2",
        "--eval-every", "2", "--rollouts", "1", "--seeds", "0", "--workers", "0",
    )  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert summary["tasks"] == ["sdoor_open", "reacher/easy"]
    assert summary["table"]["py:standin_encoder:make"]["sdoor_open"]["n"] == 2  # 2 cameras
    assert "| model | Sdoor | reacher/easy |" in (out / "summary.md").read_text()
    assert "action_repeat 2" in " ".join(summary["notes"])


class _StillExpert:
    """Holds the arm still; stands in for the kitchen experts (the planned ones take minutes)."""

    def __init__(self, env, cache=None) -> None:
        self.env = env

    def reset(self) -> None:
        pass

    def act(self) -> np.ndarray:
        return np.zeros(9)


@pytest.mark.slow
def test_nine_tasks_three_encoders_and_compare(tmp_path, monkeypatch, video_folder):
    # The "Done when" path at toy size (13 min on 2 shared cores at load 8): one
    # still-arm demo per kitchen task and camera (kept as if successful: the path is tested,
    # not the experts), one 30-step expert demo per DMC task, a tiny crobo run; then eval bc
    # --suite all with state, a random ViT and that run, and crobo compare --bc on its output.
    from crobo.envs.kitchen import CAMERAS, TASKS
    from crobo.evaluation.bc import dmc_demos, kitchen_demos
    from crobo.evaluation.command import compare_main as compare

    record_episode = kitchen_demos.record_episode

    def kept(env, expert, seed):
        episode = record_episode(env, expert, seed)
        episode.success = True
        return episode

    monkeypatch.setattr("crobo.envs.kitchen.experts.make_expert", _StillExpert)
    monkeypatch.setattr(kitchen_demos, "record_episode", kept)
    root = tmp_path / "demos"
    for task in TASKS:
        for camera in CAMERAS:
            kitchen_demos.record(
                task, camera, 1, root / f"{task}_{camera}", size=32, progress=False
            )
    for task in ("walker/stand", "walker/walk", "reacher/easy", "finger/spin"):
        dmc_demos.record(task, 1, root / task.replace("/", "_"), size=32, max_steps=30)
    run = tmp_path / "run"
    run_cli("pretrain", "--config", "tiny_test", f"data.path={video_folder}", f"run.out_dir={run}")

    out = tmp_path / "bc"
    encoders = ["state", "random:tiny", str(run)]
    args = ["--suite", "all", "--encoders", *encoders, "--demos", str(root), "--out", str(out)]
    tiny = ["--max-demos", "1", "--steps", "2", "--epochs", "2", "--eval-every", "2"]
    assert main([*args, "--budget", "quick", *tiny, "--rollouts", "1", "--seeds", "0"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["tasks"]) == 9 and summary["tasks"][0] == "knob1_on"
    assert all(len(summary["table"][spec]) == 9 for spec in ("state", "random:tiny"))
    header = "| Knob | Light | Sdoor | Ldoor | Micro | walker/stand | walker/walk | reacher/easy |"
    assert header in (out / "summary.md").read_text()

    report = tmp_path / "report"
    argv = ["--encoders", str(run), "random:tiny", "--analyses", "none", "--bc", str(out)]
    assert compare([*argv, "--out", str(report)]) == 0
    doc = (report / "report.html").read_text()
    assert all(name in doc for name in ("Ldoor", "Micro", "finger/spin"))
