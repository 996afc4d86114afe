import json
import re

import numpy as np
import pytest
import torch
from conftest import load_script

from crobo.envs.dmc import TASKS, DMCEnv
from crobo.envs.dmc_experts import (
    EXPERT_DIR,
    TRAIN_STEPS,
    ReacherExpert,
    StateMLP,
    evaluate_expert,
    expert_path,
    load_expert,
    load_mlp_expert,
    save_mlp_expert,
)
from crobo.errors import CheckpointError, ConfigError


def test_scripted_reacher_reaches_the_target():
    returns = evaluate_expert(ReacherExpert(), "reacher/easy", seeds=[0, 1])
    assert np.mean(returns) > 900


def test_mlp_expert_round_trip(tmp_path):
    model = StateMLP(24, 6)
    save_mlp_expert(model, "walker/stand", {"mean_return": 1.0}, root=tmp_path)
    expert = load_mlp_expert("walker/stand", root=tmp_path)
    x = torch.randn(3, 24)
    assert torch.allclose(expert.model(x), model(x))
    with DMCEnv("walker/stand", render=False) as env:
        action = expert.act(env, env.reset().state)
    assert action.shape == (6,) and np.all(np.abs(action) <= 1)


def test_missing_or_corrupt_expert_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="train_dmc_expert.py --task finger/spin"):
        load_mlp_expert("finger/spin", root=tmp_path)
    expert_path("finger/spin", tmp_path).write_bytes(b"not a safetensors file")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_mlp_expert("finger/spin", root=tmp_path)
    with pytest.raises(ConfigError, match="Valid"):
        load_expert("cheetah/walk")


def test_no_expert_for_cheetah_run_names_the_command_that_trains_one(tmp_path, monkeypatch):
    monkeypatch.setattr("crobo.envs.dmc_experts.EXPERT_DIR", tmp_path)  # as before any training
    command = (
        "MUJOCO_GL=egl PYTHONPATH=src python scripts/train_dmc_expert.py --task cheetah/run "
        "--steps 1000000 --action-repeat 2"
    )
    with pytest.raises(CheckpointError) as err:
        load_expert("cheetah/run")
    assert "there is no expert for cheetah/run" in str(err.value)
    assert str(err.value).endswith(command) and "resume" in str(err.value)
    with pytest.raises(CheckpointError, match=re.escape(f"--export-root {tmp_path / 'x'}") + "$"):
        load_mlp_expert("cheetah/run", root=tmp_path / "x")


def test_every_learned_task_has_a_training_length():
    assert set(TRAIN_STEPS) == set(TASKS) - {"reacher/easy"}


def test_the_expert_trainer_runs_cheetah_run_on_state():
    pytest.importorskip("gymnasium")  # the `rl` extra; stable-baselines3 is imported in main()
    trainer = load_script("train_dmc_expert")
    args = trainer.parse_args(["--task", "cheetah/run"])
    assert args.steps is None and args.action_repeat == 2  # --steps: TRAIN_STEPS["cheetah/run"]
    env = trainer.StateEnv("cheetah/run", args.action_repeat, seed=0)
    try:
        state, _ = env.reset(seed=0)
        assert state.shape == env.observation_space.shape == (17,)
        _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not terminated and not truncated
    finally:
        env.close()


@pytest.mark.parametrize("task", [t for t in TASKS if t != "reacher/easy"])
def test_shipped_expert_matches_its_task_and_record(task):
    path = expert_path(task)
    if not path.is_file():
        pytest.skip(f"no shipped expert for {task} yet (train with scripts/train_dmc_expert.py)")
    info = json.loads(path.with_suffix(".json").read_text())
    assert info["task"] == task and "command" in info and len(info["returns"]) >= 1
    with DMCEnv(task, render=False) as env:
        expert = load_expert(task)
        assert expert.act(env, env.reset().state).shape == (env.action_dim,)
    assert path.stat().st_size < 2_000_000 and path.parent == EXPERT_DIR


def test_reacher_ik_hits_reachable_goals_and_clamps_the_elbow():
    l1 = l2 = 0.12
    rng = np.random.default_rng(0)
    for _ in range(20):
        goal = rng.uniform(-0.2, 0.2, 2)
        if not 0.06 < np.linalg.norm(goal) < 0.23:
            continue
        q1, q2 = ReacherExpert.target_angles(l1, l2, 2.7, goal, np.zeros(2))
        tip = l1 * np.array([np.cos(q1), np.sin(q1)]) + l2 * np.array(
            [np.cos(q1 + q2), np.sin(q1 + q2)]
        )
        np.testing.assert_allclose(tip, goal, atol=1e-6)
    q1, q2 = ReacherExpert.target_angles(l1, l2, 2.7, np.array([0.01, 0.0]), np.zeros(2))
    assert abs(q2) == pytest.approx(2.7)  # too near the base: fold as far as the elbow goes


def test_scripted_reacher_reaches_targets_near_the_base():
    # seeds whose target lies within ~6 cm of the base; Jacobian-transpose control stalled on them
    returns = evaluate_expert(ReacherExpert(), "reacher/easy", seeds=[20002, 20004])
    assert min(returns) > 900


def test_the_trainer_refuses_to_overwrite_an_expert_of_another_action_repeat(tmp_path):
    pytest.importorskip("gymnasium")  # the `rl` extra; the refusal comes before SAC is imported
    trainer = load_script("train_dmc_expert")
    shipped = tmp_path / "experts"
    shipped.mkdir()
    record = json.loads(expert_path("finger/spin").with_suffix(".json").read_text())
    (shipped / "finger_spin.json").write_text(json.dumps({**record, "action_repeat": 1}))
    before = (shipped / "finger_spin.json").read_bytes()
    work = tmp_path / "work"
    argv = ["--task", "finger/spin", "--steps", "10", "--action-repeat", "2"]
    with pytest.raises(SystemExit, match="trained at action repeat 1; this run trains at 2") as e:
        trainer.main(argv + ["--export-root", str(shipped), "--work-dir", str(work)])
    assert "--export-root runs/dmc_experts/candidates" in str(e.value)
    assert (shipped / "finger_spin.json").read_bytes() == before and not work.exists()
    (shipped / "finger_spin.json").write_text("{not json")
    with pytest.raises(SystemExit, match="cannot read the exported expert's record"):
        trainer.main(argv + ["--export-root", str(shipped), "--work-dir", str(work)])
