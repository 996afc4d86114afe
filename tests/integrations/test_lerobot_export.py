"""`crobo demos export` against LeRobot itself, in .venv-lerobot (scripts/setup_lerobot_env.sh):
real expert demos (Franka Kitchen sdoor_open from both cameras, DMC reacher/easy) exported by
LeRobot's writer and by crobo's, each loaded with `LeRobotDataset(repo_id, root=...)` and
compared frame by frame with the demo files, read by crobo's `data.source: lerobot`, and the
crobo-written kitchen dataset trained on by `lerobot-train` (its stats.json in use). The quick
suite checks crobo's writer alone (tests/evaluation/bc/test_demo_export.py)."""

import json
from pathlib import Path

import numpy as np
import pytest
from lerobot_harness import LEROBOT_BIN, last_json, lerobot_env, run, train_command

from crobo.data.lerobot import LeRobotSource

HELPER = Path(__file__).with_name("lerobot_export_check.py")
KITCHEN = {"observation.images.left_cap2", "observation.images.right_cap2"}


def _check(tmp_path: Path, name: str, folders: list[Path]) -> dict:
    cmd = [str(LEROBOT_BIN / "python"), str(HELPER), "--out", str(tmp_path), "--name", name]
    return last_json(run([*cmd, *map(str, folders)], lerobot_env(tmp_path), timeout=900))


@pytest.mark.slow  # ~80 s here: recording, four exports, LeRobot decoding every frame, 2 steps
@pytest.mark.skipif(
    not (LEROBOT_BIN / "python").exists(), reason="no .venv-lerobot (scripts/setup_lerobot_env.sh)"
)
def test_exported_demos_load_in_lerobot_and_in_crobo(tmp_path: Path) -> None:
    from crobo.evaluation.bc import dmc_demos, kitchen_demos

    kitchen = [tmp_path / "sdoor_left", tmp_path / "sdoor_right"]
    for folder, camera in zip(kitchen, ("left_cap2", "right_cap2")):
        kitchen_demos.record("sdoor_open", camera, 2, folder, size=64, progress=False)
    reacher = tmp_path / "reacher"
    dmc_demos.record("reacher/easy", 2, reacher, size=64, max_steps=30)

    results = {
        "kitchen": _check(tmp_path, "sdoor", kitchen),
        "dmc": _check(tmp_path, "reacher", [reacher]),
    }
    print(json.dumps(results))
    for suite, by_writer in results.items():
        for writer, got in by_writer.items():
            where = f"{suite} {writer}: {got}"
            assert got["writer"] == writer and got["episodes"] == 2, where
            assert got["frame_index_ok"] and got["timestamps_ok"], where
            diff = got["max_abs_diff"]
            # float32 columns written and read back exactly; AV1 at crf 30 on 64 px frames
            assert diff["action"] == diff["observation.state"] == diff["next.reward"] == 0, where
            assert diff["pixels"] < 0.03, where
            assert got["stats_action_mean_diff"] < 1e-6, where
            assert {"action", "next.reward"} <= set(got["stats_keys"]), where
        assert by_writer["crobo"]["layout"] == by_writer["lerobot"]["layout"], suite
        if suite == "kitchen":
            assert got["frames"] == 100 and got["fps"] == 12, where
            assert set(got["camera_keys"]) == KITCHEN and "observation.state" in got["features"]
            assert got["tasks"] == ["slide the cabinet door open"]
        else:
            assert got["frames"] == 60 and got["fps"] == 25, where
            assert got["camera_keys"] == ["observation.image"]
            assert "observation.state" not in got["features"] and got["tasks"] == ["reacher/easy"]

    # crobo's reader on LeRobot's own export: every (episode, camera), frames like the demos'
    lerobot_kitchen = Path(results["kitchen"]["lerobot"]["root"])
    source = LeRobotSource(lerobot_kitchen)
    assert len(source) == 4 and {c.camera for c in source.clips} == KITCHEN
    [(frame, _)] = source.read(0, np.random.default_rng(0), 1, None)
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert len(LeRobotSource(results["dmc"]["lerobot"]["root"])) == 2

    # lerobot-train on crobo's export: the dataset's stats normalise the policy's action
    crobo_kitchen = Path(results["kitchen"]["crobo"]["root"])
    out = tmp_path / "train"
    cmd = train_command(crobo_kitchen, out, "crobo-test/sdoor_crobo", 2, 4)
    run(cmd, lerobot_env(tmp_path), timeout=900)
    saved = json.loads((out / "checkpoints/last/pretrained_model/config.json").read_text())
    assert set(saved["input_features"]) == KITCHEN | {"observation.state"}  # not next.reward
    assert saved["output_features"]["action"]["shape"] == [9]
