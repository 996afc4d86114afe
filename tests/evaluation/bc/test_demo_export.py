"""`crobo demos export` with crobo's writer on tiny demo folders (no simulator runs; DMC loads
reacher/easy once for its control timestep): what the LeRobot v3.0 dataset holds, that crobo's
`data.source: lerobot` reads it back, and the refusals. LeRobotDataset loading it is
tests/integrations/test_lerobot_export.py (slow, .venv-lerobot)."""

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli_here
from demo_folders import dmc_folder, kitchen_folder, level

from crobo.data.lerobot import LeRobotSource
from crobo.data.lerobot_writer import V3Writer
from crobo.data.sources import DataConfig, build_source
from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.demo_export import OWNER, export, pick_writer
from crobo.evaluation.bc.demos import NpzDemo

pq = pytest.importorskip("pyarrow.parquet")
pytest.importorskip("av")

LEFT, RIGHT = "observation.images.left_cap2", "observation.images.right_cap2"


def _kitchen(tmp_path: Path) -> list[Path]:
    return [
        kitchen_folder(tmp_path / "left", "left_cap2", 0),
        kitchen_folder(tmp_path / "right", "right_cap2", 1),
    ]


def _info(root: Path) -> dict:
    return json.loads((root / "meta" / "info.json").read_text())


def _frames(root: Path) -> dict:
    return pq.read_table(root / "data" / "chunk-000" / "file-000.parquet").to_pydict()


def test_kitchen_cameras_become_one_dataset_crobo_reads_back(tmp_path: Path) -> None:
    folders = _kitchen(tmp_path)
    done = export(folders, tmp_path / "ds", writer="crobo")
    root = Path(done["out"])
    info = _info(root)
    assert info["codebase_version"] == "v3.0" and info["fps"] == 12
    assert info["total_episodes"] == 2 and info["total_frames"] == 12
    features = info["features"]
    assert features[LEFT]["dtype"] == features[RIGHT]["dtype"] == "video"
    assert features[LEFT]["shape"] == [64, 64, 3]
    assert features["observation.state"]["shape"] == features["action"]["shape"] == [9]
    assert features["next.reward"]["shape"] == [1]
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pydict()
    assert tasks["task"] == ["slide the cabinet door open"]  # the env plugin's task_description

    rows = _frames(root)
    assert rows["episode_index"] == [0] * 6 + [1] * 6 and rows["index"] == list(range(12))
    assert rows["frame_index"] == list(range(6)) * 2
    assert rows["timestamp"] == pytest.approx([k / 12 for k in range(6)] * 2)
    demos = [NpzDemo.open(folders[0] / f"episode_{e:06d}.npz").load() for e in range(2)]
    actions = np.concatenate([d.actions for d in demos])  # (12, 9)
    np.testing.assert_array_equal(np.array(rows["action"], np.float32), actions)
    np.testing.assert_array_equal(
        np.array(rows["observation.state"], np.float32), np.concatenate([d.proprio for d in demos])
    )
    assert rows["next.reward"] == [0.0] * 4 + [1.0] * 2 + [0.0] * 4 + [1.0] * 2  # solved steps

    stats = json.loads((root / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(stats["action"]["mean"], actions.mean(0), rtol=1e-6)
    np.testing.assert_allclose(stats["action"]["std"], actions.std(0), rtol=1e-5)
    assert stats["action"]["count"] == [12] and np.shape(stats[LEFT]["mean"]) == (3, 1, 1)
    assert stats[LEFT]["mean"][0][0][0] == pytest.approx(
        np.mean([level(e, t) for e in range(2) for t in range(6)]) / 255, abs=0.01
    )
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert episodes["stats/action/count"] == [[6], [6]]
    assert episodes[f"videos/{RIGHT}/from_timestamp"] == [0.0, 0.5]

    # crobo's data.source: lerobot: every (episode, camera) clip, its frames from its own range
    source = LeRobotSource(root)
    assert sorted((c.episode, c.camera) for c in source.clips) == [
        (e, cam) for e in (0, 1) for cam in (LEFT, RIGHT)
    ]
    for i, clip in enumerate(source.clips):
        camera = 0 if clip.camera == LEFT else 1
        want = {level(clip.episode, t, camera): t for t in range(6)}
        for frame, later in source.read(i, np.random.default_rng(i), 4, (1, 3)):
            got = [min(want, key=lambda v: abs(v - f.mean())) for f in (frame, later)]
            assert all(abs(f.mean() - g) < 3 for f, g in zip((frame, later), got))
            assert 1 <= want[got[1]] - want[got[0]] <= 3
    assert len(build_source(DataConfig(source="lerobot", path=str(root)))) == 4


def test_dmc_keys_match_the_env_plugin_and_the_state_is_asked_for(tmp_path: Path) -> None:
    folder = dmc_folder(tmp_path / "reacher")
    root = Path(export([folder], tmp_path / "ds", writer="crobo")["out"])
    info = _info(root)
    assert info["fps"] == 25  # 1 / (0.02 s x action repeat 2)
    assert info["total_frames"] == 5 + 6 and info["robot_type"] == "reacher"
    videos = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    assert videos == ["observation.image"]  # crobo_dmc's pixels are one array, not a dict
    assert "observation.state" not in info["features"]  # CortexBench's DMC policies see none
    rows = _frames(root)
    rewards = np.concatenate([NpzDemo.open(p).load().rewards for p in sorted(folder.glob("*.npz"))])
    np.testing.assert_array_equal(np.array(rows["next.reward"], np.float32), rewards)
    assert LeRobotSource(root).clips[1].frames == 6

    with_state = Path(export([folder], tmp_path / "ds2", writer="crobo", with_state=True)["out"])
    assert _info(with_state)["features"]["observation.state"]["shape"] == [6]
    assert np.shape(_frames(with_state)["observation.state"]) == (11, 6)


def test_a_non_empty_out_is_refused_unless_forced_and_only_a_dataset_is_replaced(tmp_path):
    folders = _kitchen(tmp_path)
    out = tmp_path / "ds"
    export(folders, out, writer="crobo", count=1)
    with pytest.raises(ConfigError, match="is not empty; pass --force"):
        export(folders, out, writer="crobo")
    assert _info(out)["total_episodes"] == 1  # untouched
    export(folders, out, writer="crobo", force=True)
    assert _info(out)["total_episodes"] == 2
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a LeRobot dataset"):
        export(folders, other, writer="crobo", force=True)
    assert (other / "keep.txt").read_text() == "mine"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _info(Path(export(folders, empty, writer="crobo")["out"]))["total_episodes"] == 2


def test_an_export_that_fails_half_way_leaves_no_dataset(tmp_path: Path, monkeypatch) -> None:
    folders = _kitchen(tmp_path)
    out = tmp_path / "ds"
    real, calls = V3Writer.add_episode, []

    def fail_on_the_second(self, frames, columns=None):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as a Ctrl-C between two episodes
        return real(self, frames, columns)

    monkeypatch.setattr(V3Writer, "add_episode", fail_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        export(folders, out, writer="crobo")
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["left", "right"]  # no partial folder
    # a dataset already there, with --force: kept as it was
    monkeypatch.setattr(V3Writer, "add_episode", real)
    export(folders, out, writer="crobo", count=1)
    before = (out / "meta" / "info.json").read_text()
    calls.clear()
    monkeypatch.setattr(V3Writer, "add_episode", fail_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        export(folders, out, writer="crobo", force=True)
    assert (out / "meta" / "info.json").read_text() == before
    assert len(LeRobotSource(out)) == 2  # one episode, two cameras


def test_a_killed_exports_staging_folder_goes_with_the_next_export(tmp_path: Path) -> None:
    folders = _kitchen(tmp_path)
    out = tmp_path / "ds"
    dead = tmp_path / ".ds.partial-dead"  # as kill -9 leaves it: its process is gone
    (dead / "dataset").mkdir(parents=True)
    (dead / OWNER).write_text("999999999")
    old = tmp_path / ".ds.partial-old"  # from before owner.pid was written
    old.mkdir()
    running = tmp_path / ".ds.partial-running"  # an export still writing: kept
    running.mkdir()
    (running / OWNER).write_text(str(os.getpid()))
    other = tmp_path / ".other.partial-x"  # another --out's: kept
    other.mkdir()
    export(folders, out, writer="crobo", count=1)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == [
        ".ds.partial-running",
        ".other.partial-x",
    ]
    assert len(LeRobotSource(out)) == 2


def test_missing_and_corrupt_demo_folders_are_one_line_errors(tmp_path: Path) -> None:
    missing = tmp_path / "nothing"
    r = run_cli_here("demos", "export", missing, "--out", tmp_path / "ds", check=False)
    assert r.returncode == 1 and str(missing) in r.stderr and len(r.stderr.splitlines()) == 1
    bad_index = kitchen_folder(tmp_path / "bad_index", "left_cap2", 0)
    (bad_index / "index.json").write_text("{not json")
    r = run_cli_here("demos", "export", bad_index, "--out", tmp_path / "ds", check=False)
    assert r.returncode == 1 and str(bad_index / "index.json") in r.stderr
    assert len(r.stderr.splitlines()) == 1
    corrupt = kitchen_folder(tmp_path / "corrupt", "left_cap2", 0)
    (corrupt / "episode_000001.npz").write_bytes(b"garbage")  # found on the second episode
    r = run_cli_here(
        "demos", "export", corrupt, "--out", tmp_path / "ds", "--writer", "crobo", check=False
    )
    assert r.returncode == 1 and str(corrupt / "episode_000001.npz") in r.stderr
    assert len(r.stderr.splitlines()) == 1 and not (tmp_path / "ds").exists()


def test_folders_of_other_settings_or_episodes_are_refused(tmp_path: Path) -> None:
    left = kitchen_folder(tmp_path / "left", "left_cap2", 0)
    same_camera = kitchen_folder(tmp_path / "left_again", "left_cap2", 0)
    with pytest.raises(DataError, match="same camera"):
        export([left, same_camera], tmp_path / "ds", writer="crobo")
    longer = kitchen_folder(tmp_path / "right", "right_cap2", 1, episodes=3)
    with pytest.raises(DataError, match=r"\[2, 3\] episodes; pass --episodes"):
        export([left, longer], tmp_path / "ds", writer="crobo")
    index = json.loads((longer / "index.json").read_text())
    index["episodes"][1]["seed"] = 7
    (longer / "index.json").write_text(json.dumps(index))
    with pytest.raises(DataError, match="different seeds"):
        export([left, longer], tmp_path / "ds", writer="crobo", count=2)
    index["settings"]["size"] = 32
    (longer / "index.json").write_text(json.dumps(index))
    with pytest.raises(DataError, match="same settings"):
        export([left, longer], tmp_path / "ds", writer="crobo", count=2)
    with pytest.raises(ConfigError, match="--with-state is for DMC"):
        export([left], tmp_path / "ds", writer="crobo", with_state=True)
    assert not (tmp_path / "ds").exists()


@pytest.mark.skipif(importlib.util.find_spec("lerobot") is not None, reason="lerobot installed")
def test_the_writer_is_crobos_where_lerobot_is_not_installed() -> None:
    assert pick_writer("auto") == "crobo"
    with pytest.raises(ConfigError, match="pip install 'lerobot==0.6.1'"):
        pick_writer("lerobot")


def test_the_command_is_listed_with_its_help() -> None:
    listed = run_cli_here("demos", "--help")
    assert "export" in listed.stdout
    helped = run_cli_here("demos", "export", "--help", check=False)
    assert "LeRobotDataset(repo_id, root=OUT)" in " ".join(helped.stdout.split())


def test_a_forced_export_whose_last_rename_fails_puts_the_old_dataset_back(tmp_path, monkeypatch):
    folders = _kitchen(tmp_path)
    out = tmp_path / "ds"
    export(folders, out, writer="crobo", count=1)
    before = (out / "meta" / "info.json").read_text()
    real = Path.rename

    def refuse_the_new_one(self, target):
        if self.name == "dataset":  # the staged dataset moving to --out
            raise OSError("disk full")
        return real(self, target)

    monkeypatch.setattr(Path, "rename", refuse_the_new_one)
    with pytest.raises(OSError, match="disk full"):
        export(folders, out, writer="crobo", force=True)
    assert (out / "meta" / "info.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "left", "right"]
