import json
import pickle

import numpy as np
import pytest

from crobo.errors import CheckpointError, ConfigError, DataError
from crobo.evaluation.bc.dmc import DMCSuite
from crobo.evaluation.bc.dmc_demos import load_demos, main, record


def test_recorded_demos_are_aligned_and_indexed(reacher_demos):
    index = json.loads((reacher_demos / "index.json").read_text())
    assert index["task"] == "reacher/easy" and index["settings"]["size"] == 32
    assert [e["seed"] for e in index["episodes"]] == [0, 1, 2]
    ep = load_demos(reacher_demos)[0].load()
    assert ep.frames.shape == (30, 32, 32, 3) and ep.frames.dtype == np.uint8
    assert ep.actions.shape == (30, 2) and ep.rewards.shape == (30,) and ep.states.shape == (30, 6)
    assert ep.physics.shape == (30, 4)
    assert index["episodes"][0]["return"] == pytest.approx(float(ep.rewards.sum()))


def test_resume_keeps_finished_episodes_and_refuses_other_settings(tmp_path):
    out = tmp_path / "d"
    record("reacher/easy", 1, out, size=16, max_steps=5)
    first = (out / "episode_0000.npz").stat().st_mtime_ns
    index = record("reacher/easy", 2, out, size=16, max_steps=5)
    assert len(index["episodes"]) == 2 and (out / "episode_0000.npz").stat().st_mtime_ns == first
    with pytest.raises(ConfigError, match="another --out"):
        record("reacher/easy", 2, out, size=32, max_steps=5)


def test_the_index_lists_each_episode_as_soon_as_it_is_written(tmp_path, monkeypatch):
    # a SIGTERM skips `finally`: each finished episode must already be in index.json
    from crobo.evaluation.bc import dmc_demos

    out, seen = tmp_path / "d", []
    real = dmc_demos._record_job

    def job(args):
        index = out / "index.json"
        seen.append(json.loads(index.read_text())["episodes"] if index.is_file() else [])
        return real(args)

    monkeypatch.setattr(dmc_demos, "_record_job", job)
    record("reacher/easy", 2, out, size=16, max_steps=5)
    assert [[e["file"] for e in s] for s in seen] == [[], ["episode_0000.npz"]]


def test_missing_and_corrupt_demos_are_clear_errors(tmp_path, reacher_demos):
    with pytest.raises(DataError, match="not found"):
        load_demos(tmp_path / "nothing")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "index.json").write_text((reacher_demos / "index.json").read_text())
    (broken / "episode_0000.npz").write_bytes(b"garbage")
    refs = load_demos(broken, 1)
    with pytest.raises(DataError, match="cannot read demonstration .*episode_0000.npz"):
        refs[0].load()
    with pytest.raises(DataError, match="episode_0001.npz is missing"):
        load_demos(broken, 2)
    with pytest.raises(DataError, match="3 demonstrations, 5 are needed"):
        load_demos(reacher_demos, 5)


def test_cortexbench_pickle_is_read(tmp_path):
    rng = np.random.default_rng(0)
    paths = [
        {
            "images": rng.integers(0, 255, (7, 24, 24, 3), dtype=np.uint8),
            "actions": rng.uniform(-1, 1, (7, 2)),
            "rewards": np.full(7, 0.5),
            "env_infos": {"internal_state": rng.normal(size=(7, 4))},
        }
        for _ in range(2)
    ]
    path = tmp_path / "dmc_reacher_easy-v1.pickle"
    path.write_bytes(pickle.dumps(paths))
    refs = load_demos(path)
    assert len(refs) == 2 and refs[0].key != refs[1].key
    ep = refs[1].load()
    np.testing.assert_array_equal(ep.frames, paths[1]["images"])
    assert ep.actions.dtype == np.float32 and ep.physics.shape == (7, 4)
    demo_set = DMCSuite().open_demos("reacher/easy", tmp_path, 2)
    assert demo_set.env["size"] == 24 and demo_set.expert_return == pytest.approx(3.5)
    assert demo_set.env["action_repeat"] == 2  # CortexBench's, by default
    assert (
        DMCSuite(pickle_action_repeat=1)
        .open_demos("reacher/easy", tmp_path, 2)
        .env["action_repeat"]
        == 1
    )
    path.write_bytes(pickle.dumps({"not": "a list"}))
    with pytest.raises(DataError, match="list of path dicts"):
        load_demos(path)


def test_demos_of_a_task_without_an_expert_name_the_training_command(tmp_path, monkeypatch):
    monkeypatch.setattr("crobo.envs.dmc_experts.EXPERT_DIR", tmp_path / "experts")  # none trained
    out = tmp_path / "cheetah_run"
    with pytest.raises(CheckpointError, match="there is no expert for cheetah/run") as err:
        main(["cheetah/run", "--episodes", "1", "--out", str(out)])
    assert "python scripts/train_dmc_expert.py --task cheetah/run --steps" in str(err.value)
    assert not out.exists()  # refused before anything was written


def test_a_folder_recorded_by_one_expert_is_not_extended_by_another(tmp_path, monkeypatch):
    from safetensors.torch import load_file, save_file

    from crobo.envs.dmc_experts import EXPERT_DIR, expert_path

    experts = tmp_path / "experts"
    experts.mkdir()
    weights = expert_path("walker/stand", experts)
    weights.write_bytes(expert_path("walker/stand", EXPERT_DIR).read_bytes())
    monkeypatch.setattr("crobo.envs.dmc_experts.EXPERT_DIR", experts)
    out = tmp_path / "walker_stand"
    first = record("walker/stand", 1, out, size=16, max_steps=3)
    assert first["expert"].startswith("walker/stand:mlp:")
    assert record("walker/stand", 1, out, size=16, max_steps=3) == first  # same expert: resumes

    tensors = load_file(str(weights))  # the expert retrained: same file name, other weights
    tensors["net.0.bias"] = tensors["net.0.bias"] + 0.5
    save_file(tensors, str(weights))
    before = (out / "index.json").read_bytes()
    with pytest.raises(ConfigError, match="recorded by expert walker/stand:mlp:.*mix two") as err:
        record("walker/stand", 2, out, size=16, max_steps=3)
    assert first["expert"] in str(err.value) and "another --out" in str(err.value)
    assert (out / "index.json").read_bytes() == before and (out / "episode_0000.npz").is_file()
