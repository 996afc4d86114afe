"""The agreement harness's parts that need neither LeRobot nor a simulator: a row's checks and
defaults, where its stages write, the comparison of two harnesses' episodes and the markdown
row. The harness end to end is tests/integrations/test_lerobot_env.py (slow, .venv-lerobot)."""

from pathlib import Path

import pytest

from crobo.errors import ConfigError
from crobo.evaluation.lerobot import report
from crobo.evaluation.lerobot.agreement import Row, check, eval_info, paths
from crobo.evaluation.lerobot.command import main
from crobo.evaluation.lerobot.stages import Progress, tqdm_progress

ENC = "random:tiny-6/8@64"


def test_row_defaults_follow_the_suite():
    """The suite follows from the task; the seed defaults to crobo eval bc's first rollout
    seed; kitchen's camera to left_cap2."""
    dmc = check(Row("reacher/easy", ENC, demos=5, steps=100, episodes=5))
    assert (dmc.suite, dmc.seed, dmc.camera) == ("dmc", 1000, None)
    kitchen = check(Row("sdoor_open", ENC, demos=5, steps=100, episodes=5))
    assert (kitchen.suite, kitchen.seed, kitchen.camera) == ("kitchen", 100_000, "left_cap2")


@pytest.mark.parametrize(
    "change, message",
    [
        ({"task": "open_fridge"}, "neither a Franka Kitchen task (knob1_on"),
        ({"camera": "left_cap2"}, "--camera is for kitchen tasks"),
        ({"task": "sdoor_open", "camera": "default"}, "is not one of left_cap2, right_cap2"),
        ({"task": "sdoor_open", "demo_steps": 10}, "--demo-steps is for DMC tasks"),
        ({"episodes": 0}, "--episodes must be >= 1"),
        ({"encoder": "random:tiny/8"}, "is not random:<size>"),
        ({"encoder": "runs/no/such/run"}, "no such run folder or file"),
        ({"writer": "ffmpeg"}, "--writer 'ffmpeg' is not one of auto, lerobot, crobo"),
    ],
)
def test_bad_rows_are_one_line_errors(change, message):
    row = Row(**({"task": "reacher/easy", "encoder": ENC, "demos": 5, "steps": 100,
                  "episodes": 5} | change))  # fmt: skip
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")) as err:
        check(row)
    assert "\n" not in str(err.value)


def test_bad_row_from_the_command_line_exits_2_in_one_line(capsys):
    argv = ["row", "--cache", "/tmp/x", "--task", "hopper/hop", "--encoder", ENC]
    assert main([*argv, "--demos", "1", "--steps", "1", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lerobot_agreement: error: --task 'hopper/hop'") and "\n" not in err


def test_rows_share_demos_and_training_but_not_evaluations(tmp_path: Path):
    """Demos are shared across demo counts, the dataset and training across evaluations; an
    evaluation is named by its seed and size."""
    a = paths(tmp_path, check(Row("sdoor_open", ENC, demos=5, steps=100, episodes=5)))
    b = paths(tmp_path, check(Row("sdoor_open", ENC, demos=25, steps=100, episodes=5)))
    c = paths(tmp_path, check(Row("sdoor_open", ENC, demos=5, steps=100, episodes=50)))
    d = paths(tmp_path, check(Row("sdoor_open", "random:tiny/8@64", 5, 100, 5)))
    assert a.demos == b.demos == tmp_path / "demos" / "kitchen-sdoor_open-left_cap2-64px-seed0"
    assert a.dataset != b.dataset and a.dataset.name.endswith("-n5")
    assert a.train == c.train and a.lerobot_eval != c.lerobot_eval
    assert a.train != d.train  # another encoder
    assert a.lerobot_eval.parent.name == "eval-seed100000-n5"


def test_one_encoder_typed_three_ways_is_one_run_folder(tmp_path: Path, monkeypatch):
    """A run folder given relative, absolute or with ./ and a trailing slash trains once."""
    (tmp_path / "runs" / "demo" / "pretrain").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    typed = ["runs/demo/pretrain", str(tmp_path / "runs/demo/pretrain"), "./runs/demo/pretrain/"]
    trains = {paths(tmp_path, check(Row("sdoor_open", e, 5, 100, 5))).train for e in typed}
    assert len(trains) == 1
    assert next(iter(trains)).parent.name.startswith(
        "kitchen-sdoor_open-left_cap2-64px-seed0-n5-demo-pretrain-"
    )


def test_compare_counts_equal_episodes_and_states_each_harness_figure():
    seeds = [100_000, 100_001, 100_002]
    lerobot = [
        {"success": True, "solved_steps": 9},
        {"success": False, "solved_steps": 0},
        {"success": False, "solved_steps": 3},
    ]
    crobo = [dict(e) for e in lerobot]
    crobo[2]["solved_steps"] = 4  # same success, other solved steps: not equal
    got = report.compare("kitchen", lerobot, crobo, seeds)
    assert (got["equal"], got["n"]) == (2, 3)
    assert [e["equal"] for e in got["episodes"]] == [True, True, False]
    assert got["lerobot"]["successes"] == 1 and got["lerobot"]["wilson95"][0] > 0
    dmc = report.compare("dmc", [{"return": 96.0}, {"return": 150.0}],
                         [{"return": 96.0}, {"return": 150.0 + 1e-13}], [1000, 1001])  # fmt: skip
    assert dmc["equal"] == 1 and dmc["max_abs_return_difference"] == pytest.approx(1e-13, rel=0.1)
    assert dmc["lerobot"]["mean_return"] == 123.0
    with pytest.raises(ValueError, match="lerobot-eval has 2 episodes, crobo 1"):
        report.compare("dmc", [{"return": 1.0}] * 2, [{"return": 1.0}], [1000, 1001])


def test_lerobot_episodes_read_eval_info():
    info = {"per_task": [{"metrics": {"sum_rewards": [9.0, 0.0], "successes": [True, False]}}]}
    assert report.lerobot_episodes("kitchen", info) == [
        {"success": True, "solved_steps": 9},
        {"success": False, "solved_steps": 0},
    ]
    assert report.lerobot_episodes("dmc", info) == [{"return": 9.0}, {"return": 0.0}]


def test_markdown_row_has_a_cell_per_column():
    spec = {"task": "sdoor_open", "camera": "left_cap2", "encoder": ENC, "demos": 5,
            "steps": 100, "episodes": 4, "seed": 100_000}  # fmt: skip
    result = {"equal": 4, "n": 4, "lerobot": report.figure("kitchen", [{"success": False}] * 4)}
    result["crobo"] = result["lerobot"]
    seconds = {
        "demos": None,
        "export": 12.0,
        "train": 60.4,
        "lerobot_eval": 90,
        "crobo_rollout": 80,
    }
    line = report.markdown_row({"spec": spec, "result": result, "seconds": seconds})
    cells = line[2:-2].split(" | ")
    assert len(cells) == report.HEADER.count("|") - 1 == report.RULE.count("---")
    assert cells[5] == "4 (100000-100003)" and cells[6] == "0/4 = 0% [0, 49]"
    assert cells[8] == "4/4" and cells[9:] == ["cached", "12", "60", "90", "80"]


def test_progress_reads_tqdm_and_shows_an_eta(capsys):
    line = "Stepping through eval batches:  40%|####      | 2/5 [00:30<00:45,  1.5s/it]"
    assert tqdm_progress(line) == (2.0, 5.0) and tqdm_progress("no bar here") is None
    Progress("x", every=0).update(2, 5)
    assert capsys.readouterr().out.startswith("[x] 2/5 (40%) 0s, ETA 0s")


def test_lerobot_eval_is_done_only_with_a_complete_eval_info(tmp_path: Path):
    """A killed lerobot-eval leaves no file or a cut one: the stage runs again."""
    p = paths(tmp_path, check(Row("reacher/easy", ENC, demos=5, steps=100, episodes=5)))
    assert eval_info(p) is None
    p.lerobot_eval.mkdir(parents=True)
    (p.lerobot_eval / "eval_info.json").write_text('{"per_task": [')
    assert eval_info(p) is None
    (p.lerobot_eval / "eval_info.json").write_text('{"per_task": [], "overall": {}}')
    assert eval_info(p) == {"per_task": [], "overall": {}}
