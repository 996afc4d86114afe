"""`crobo demos kitchen` end to end, and loading crobo demo folders and R3M pickles."""

import json
import pickle

import numpy as np
import pytest
from conftest import run_cli, run_cli_here

from crobo.errors import DataError
from crobo.evaluation.bc.demos import read_index
from crobo.evaluation.bc.kitchen_files import load_demos, r3m_pickle_path


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("kitchen_demos")
    proc = run_cli(
        "demos",
        "kitchen",
        "sdoor_open",
        "--camera",
        "right_cap2",
        "--episodes",
        "2",
        "--out",
        out,
        "--size",
        "32",
    )
    assert "2 successful sdoor_open demos" in proc.stdout
    return out


def test_cli_records_successful_episodes(demo_dir):
    index = read_index(demo_dir)
    assert index["task"] == "sdoor_open" and index["camera"] == "right_cap2"
    assert index["crobo_version"] and "successful" in index["kept"]
    assert len(index["episodes"]) == 2
    seeds = [e["seed"] for e in index["episodes"]]
    assert len(set(seeds)) == 2 and index["next_seed"] > max(seeds)
    episodes = load_demos(demo_dir)
    for ep, entry in zip(episodes, index["episodes"]):
        assert ep.frames.shape == (50, 32, 32, 3) and ep.frames.dtype == np.uint8
        assert ep.proprio.shape == (50, 9) and ep.actions.shape == (50, 9)
        assert np.all(np.abs(ep.actions) <= 1.0)
        assert ep.success and ep.solved.sum() > 5 and ep.seed == entry["seed"]
        assert ep.frames.std() > 5.0
    assert not any(p.name.endswith(".tmp") for p in demo_dir.iterdir())


def test_cli_resumes_and_keeps_finished_episodes(demo_dir):
    before = {p.name: p.read_bytes() for p in demo_dir.glob("episode_*.npz")}
    run_cli(
        "demos",
        "kitchen",
        "sdoor_open",
        "--camera",
        "right_cap2",
        "--episodes",
        "3",
        "--out",
        demo_dir,
        "--size",
        "32",
    )
    index = read_index(demo_dir)
    assert len(index["episodes"]) == 3
    for name, data in before.items():
        assert (demo_dir / name).read_bytes() == data
    assert len(load_demos(demo_dir, count=3)) == 3


def test_cli_refuses_other_settings(demo_dir):
    proc = run_cli(
        "demos",
        "kitchen",
        "sdoor_open",
        "--camera",
        "left_cap2",
        "--episodes",
        "2",
        "--out",
        demo_dir,
        "--size",
        "32",
        check=False,
    )
    assert proc.returncode == 1 and "right_cap2" in proc.stderr


def test_cli_unknown_task_lists_names(tmp_path):
    proc = run_cli_here("demos", "kitchen", "kettle", "--out", tmp_path, check=False)
    assert proc.returncode == 1 and "micro_open" in proc.stderr and "ldoor_open" in proc.stderr


def test_corrupt_or_missing_files_name_the_file(tmp_path):
    index = {
        "format": "crobo-demos",
        "version": 1,
        "suite": "kitchen",
        "episodes": [{"file": "episode_000000.npz", "seed": 0}],
    }
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(DataError, match="episode_000000.npz"):
        load_demos(tmp_path)
    (tmp_path / "episode_000000.npz").write_bytes(b"not a zip file")
    with pytest.raises(DataError, match="episode_000000.npz"):
        load_demos(tmp_path)
    with pytest.raises(DataError, match="needed"):
        load_demos(tmp_path, count=5)
    (tmp_path / "index.json").write_text("{broken")
    with pytest.raises(DataError, match="index.json"):
        load_demos(tmp_path)
    with pytest.raises(DataError, match="no demonstrations"):
        load_demos(tmp_path / "nowhere")


def _r3m_paths(n: int, t: int = 6) -> list[dict]:
    rng = np.random.default_rng(0)
    return [
        {
            "observations": rng.normal(size=(t, 39)),
            "actions": rng.uniform(-1, 1, (t, 9)),
            "rewards": rng.normal(size=t),
            "images": rng.integers(0, 255, (t, 8, 8, 3), dtype=np.uint8),
        }
        for _ in range(n)
    ]


def test_r3m_pickles_load_from_file_and_release_root(tmp_path):
    paths = _r3m_paths(3)
    file = r3m_pickle_path(tmp_path, "micro_open", "left_cap2")
    file.parent.mkdir(parents=True)
    file.write_bytes(pickle.dumps(paths))
    episodes = load_demos(tmp_path, count=2, task="micro_open", camera="left_cap2")
    assert len(episodes) == 2
    np.testing.assert_allclose(episodes[1].proprio, paths[1]["observations"][:, :9], rtol=1e-6)
    np.testing.assert_allclose(episodes[1].actions, paths[1]["actions"], rtol=1e-6)
    assert np.array_equal(episodes[0].frames, paths[0]["images"])
    assert episodes[0].success is None and "kitchen_micro_open-v3.pickle[0]" in episodes[0].source
    assert len(load_demos(file)) == 3
    with pytest.raises(DataError, match="task and camera"):
        load_demos(tmp_path)
    with pytest.raises(DataError, match="needed"):
        load_demos(file, count=25)


def test_bad_r3m_pickles_name_the_file(tmp_path):
    bad = tmp_path / "kitchen_light_on-v3.pickle"
    bad.write_bytes(b"\x80\x04garbage")
    with pytest.raises(DataError, match="kitchen_light_on-v3.pickle"):
        load_demos(bad)
    bad.write_bytes(pickle.dumps({"not": "a list"}))
    with pytest.raises(DataError, match="list of path dicts"):
        load_demos(bad)
    bad.write_bytes(pickle.dumps([{"actions": np.zeros((2, 9))}]))
    with pytest.raises(DataError, match=r"pickle\[0\]"):
        load_demos(bad)
    (tmp_path / "final_paths_multiview_rb_200").mkdir()
    with pytest.raises(DataError, match="missing"):
        load_demos(tmp_path, task="light_on", camera="left_cap2")


class _IdleExpert:
    """Never moves: every episode fails (stands in for an expert that cannot do its task)."""

    def __init__(self, env):
        self.env = env

    def reset(self):
        pass

    def act(self):
        return np.zeros(9)


@pytest.fixture
def idle_expert(monkeypatch):
    from crobo.envs.kitchen import experts

    monkeypatch.setattr(experts, "make_expert", lambda env, cache=None: _IdleExpert(env))
    monkeypatch.setattr(experts, "expert_name", lambda expert: "idle")


def test_recording_gives_up_when_the_expert_keeps_failing(tmp_path, idle_expert):
    from crobo.evaluation.bc import kitchen_demos

    with pytest.raises(DataError, match="failed too often"):
        kitchen_demos.record("light_on", "left_cap2", 1, tmp_path, size=16, max_attempts=1)
    index = read_index(tmp_path)
    assert index["episodes"] == [] and index["rejected_seeds"] == [0] and index["next_seed"] == 1


def test_recording_stops_early_when_no_seed_succeeds(tmp_path, monkeypatch, idle_expert):
    from crobo.evaluation.bc import kitchen_demos

    monkeypatch.setattr(kitchen_demos, "NO_SUCCESS_LIMIT", 2)
    with pytest.raises(DataError, match="failed on all of the first 2 seeds"):
        kitchen_demos.record("light_on", "left_cap2", 25, tmp_path, size=16, progress=False)
    index = read_index(tmp_path)
    assert index["rejected_seeds"] == [0, 1]  # 2 tries, not the 260 budget
    assert index["episodes"] == [] and index["expert"] == "idle"


def test_score_prints_the_expert_success_and_writes_nothing(tmp_path):
    proc = run_cli(
        "demos",
        "kitchen",
        "sdoor_open",
        "--score",
        "--seeds",
        "0-1",
        "--no-plan-cache",
        cwd=tmp_path,
    )
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert {k: result[k] for k in ("task", "episodes", "success")} == {
        "task": "sdoor_open",
        "episodes": 2,
        "success": 2,
    }
    assert result["seeds"] == "0-1" and "ScriptedExpert" in result["expert"]
    assert "seed 1: success (2/2" in proc.stderr  # a progress line per episode
    assert list(tmp_path.iterdir()) == []  # no demonstrations written


@pytest.mark.parametrize(
    "args, message",
    [
        (["--score"], "--seeds"),
        (["--score", "--seeds", "5-2"], "A <= B"),
        (["--score", "--seeds", "a-b"], "A-B"),
        (["--score", "--seeds", "0-1", "--out", "x"], "no --out"),
        (["--seeds", "0-1", "--out", "x"], "for --score"),
        ([], "--out"),
    ],
)
def test_score_and_record_arguments_are_checked(tmp_path, args, message):
    proc = run_cli_here("demos", "kitchen", "light_on", *args, check=False, cwd=tmp_path)
    assert proc.returncode == 1 and message in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_planned_episode_that_replays_differently_stops_the_recording(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from crobo.envs.kitchen import experts
    from crobo.errors import CroboError
    from crobo.evaluation.bc import kitchen_demos

    class Claims(_IdleExpert):  # says its plan succeeds, then does nothing
        result = SimpleNamespace(success=True)

    monkeypatch.setattr(experts, "make_expert", lambda env, cache=None: Claims(env))
    monkeypatch.setattr(experts, "expert_name", lambda expert: "claims")
    with pytest.raises(CroboError, match="not deterministic"):
        kitchen_demos.record("light_on", "left_cap2", 1, tmp_path, size=16, progress=False)
    assert read_index(tmp_path)["episodes"] == []
