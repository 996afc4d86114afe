"""The LeRobot env plugin plugins/lerobot_env_crobo (`--env.type=crobo_kitchen` / `crobo_dmc`).

The quick tests read the plugin's files for what LeRobot's discovery relies on, without
importing LeRobot or the plugin, and check that the plugin refuses to load without LeRobot in
one line. The slow ones run real LeRobot 0.6.1 in .venv-lerobot (scripts/setup_lerobot_env.sh):
the env types through LeRobot's config parsing and make_env, and for reacher/easy and
sdoor_open a crobo policy trained by lerobot-train, scored by lerobot-eval and by crobo's own
rollout of the same seeds, episode by episode.
"""

import ast
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from lerobot_harness import LEROBOT_BIN, REPO, last_json, lerobot_env, run, train_command

PLUGIN = REPO / "plugins" / "lerobot_env_crobo"
PACKAGE = PLUGIN / "src" / "lerobot_env_crobo"
HELPER = Path(__file__).with_name("lerobot_crobo_envs.py")
KITCHEN_TASKS = ["knob1_on", "light_on", "sdoor_open", "ldoor_open", "micro_open"]
DMC_TASKS = ["walker/stand", "walker/walk", "reacher/easy", "cheetah/run", "finger/spin"]


def test_plugin_follows_lerobots_naming_conventions():
    """LeRobot imports distributions whose metadata Name starts with 'lerobot_env_'
    (register_third_party_plugins): the name must be the package's, with underscores. The
    configs register crobo_kitchen and crobo_dmc and name this package's gymnasium ids, which
    its __init__ registers."""
    name = re.search(r'^name = "(.+)"$', (PLUGIN / "pyproject.toml").read_text(), re.M)[1]
    assert name == PACKAGE.name and name.startswith("lerobot_env_") and "-" not in name
    tree = ast.parse((PACKAGE / "configs.py").read_text())
    registered = {}
    for node in tree.body:
        for d in getattr(node, "decorator_list", []):
            if isinstance(d, ast.Call) and getattr(d.func, "attr", "") == "register_subclass":
                registered[d.args[0].value] = node.name
    assert registered == {
        "crobo_kitchen": "CroboKitchenEnvConfig",
        "crobo_dmc": "CroboDMCEnvConfig",
    }
    constants = {
        t.id: node.value
        for node in tree.body
        if isinstance(node, ast.Assign)
        for t in node.targets
        if isinstance(t, ast.Name)
    }
    assert ast.literal_eval(constants["PACKAGE"]) == name
    init = (PACKAGE / "__init__.py").read_text()
    for module, cls in (("kitchen", "CroboKitchenEnv"), ("dmc", "CroboDMCEnv")):
        assert f'"{name}.{module}:{cls}"' in init  # the gymnasium entry points
        body = ast.parse((PACKAGE / f"{module}.py").read_text()).body
        defined = {n.name for n in body if isinstance(n, ast.ClassDef)}
        assert cls in defined


def test_plugin_without_lerobot_says_what_to_install():
    """In crobo's own environment (no LeRobot), importing the plugin fails in one line that
    names the package to install, before crobo or a simulator is imported."""
    env = {**os.environ, "PYTHONPATH": str(PLUGIN / "src")}
    probe = "import importlib.util, sys; sys.exit(importlib.util.find_spec('lerobot') is not None)"
    if subprocess.run([sys.executable, "-c", probe], env=env).returncode:
        pytest.skip("LeRobot is installed in this environment")
    proc = subprocess.run(
        [sys.executable, "-c", "import lerobot_env_crobo"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("ModuleNotFoundError: lerobot_env_crobo is a LeRobot plugin")
    assert "pip install 'lerobot==0.6.1'" in last


needs_lerobot = pytest.mark.skipif(
    not (LEROBOT_BIN / "lerobot-eval").exists(),
    reason="no .venv-lerobot with lerobot 0.6.1 (bash scripts/setup_lerobot_env.sh)",
)


@pytest.mark.slow
@needs_lerobot
def test_env_types_through_lerobots_parser_and_make_env(tmp_path):
    """draccus parses --type=crobo_kitchen / crobo_dmc into the plugin's configs; make_env
    builds 2-env vector envs whose seeded first observation is crobo's own env's, with the keys,
    dtypes and shapes the policy features promise; bad names list the valid ones."""
    got = last_json(run([str(LEROBOT_BIN / "python"), str(HELPER), "envs"], lerobot_env(tmp_path)))
    print(json.dumps(got, indent=1))
    assert {"crobo_kitchen", "crobo_dmc", "pusht"} <= set(got["registered"])
    assert got["parsed_kitchen"] == [
        "CroboKitchenEnvConfig",
        "ldoor_open",
        ["left_cap2", "right_cap2"],
    ]
    assert got["parsed_dmc"] == ["CroboDMCEnvConfig", "walker/walk", 500]
    kitchen, dmc = got["kitchen"], got["dmc"]
    assert kitchen["gym_id"] == "lerobot_env_crobo/CroboKitchen-v0"
    assert kitchen["policy_features"] == {
        "action": ["ACTION", [9]],
        "observation.state": ["STATE", [9]],
        "observation.images.left_cap2": ["VISUAL", [3, 32, 32]],
        "observation.images.right_cap2": ["VISUAL", [3, 32, 32]],
    }
    assert kitchen["observation"] == {
        "observation.images.left_cap2": ["torch.float32", [2, 3, 32, 32]],
        "observation.images.right_cap2": ["torch.float32", [2, 3, 32, 32]],
        "observation.state": ["torch.float32", [2, 9]],
    }
    assert kitchen["max_episode_steps"] == 50 and kitchen["render_fps"] == 12
    assert kitchen["reward"] == [0.0, 0.0] and kitchen["done"] == [False, False]
    assert dmc["gym_id"] == "lerobot_env_crobo/CroboDMC-v0"
    assert dmc["policy_features"] == {
        "action": ["ACTION", [2]],
        "observation.image": ["VISUAL", [3, 32, 32]],
    }
    assert dmc["observation"] == {"observation.image": ["torch.float32", [2, 3, 32, 32]]}
    assert dmc["max_episode_steps"] == 500 and dmc["render_fps"] == 25  # 1 / (0.02 s x 2)
    assert [kitchen["vector_env"], dmc["vector_env"]] == ["SyncVectorEnv", "AsyncVectorEnv"]
    replay = got["expert_replay"]  # crobo's scripted expert, replayed through make_env's env
    assert replay["steps_equal"] == replay["steps_compared"] == 51  # the reset and 50 steps
    assert replay["crobo_success"] == replay["lerobot_final_success"] == [True, True]
    assert all(n > 5 for n in replay["crobo_solved_steps"])
    for env in (kitchen, dmc):
        assert env["reset_info_is_success"] == [False, False] and env["step_info_has_is_success"]
        assert env["render_shape"] == [32, 32, 3]
        assert env["same_start_as_crobo"]
    bad = got["bad"]
    assert "open_fridge" in bad["kitchen_task"]
    assert all(t in bad["kitchen_task"] for t in KITCHEN_TASKS)
    assert "'default'" in bad["kitchen_camera"] and "left_cap2, right_cap2" in bad["kitchen_camera"]
    assert all(t in bad["dmc_task"] for t in DMC_TASKS)
    for missing in (bad["kitchen_without_mujoco"], bad["dmc_without_mujoco"]):
        assert "needs mujoco: pip install 'crobo[sim]'" in missing and "\n" not in missing


def train_and_eval(
    tmp_path: Path, env_args: list[str], helper_args: list[str], seed: int, episodes: int
):
    """A dataset recorded in the plugin env, lerobot-train --policy.type=crobo for a few steps,
    lerobot-eval of `episodes` episodes from --seed, one env at a time (--eval.batch_size=1: in
    a batch of n the head's matmuls on (n, I) round differently from crobo's (1, I), ~3e-8, and
    the trajectories drift apart; see docs/lerobot.md), and crobo's rollout of the same seeds:
    (eval_info.json, crobo's answer)."""
    env = lerobot_env(tmp_path)
    py = str(LEROBOT_BIN / "python")
    root, out, scored = tmp_path / "ds", tmp_path / "train", tmp_path / "eval"
    t0 = time.perf_counter()
    written = last_json(run([py, str(HELPER), "write", "--root", str(root), *helper_args], env))
    assert written["frames"] == 40
    run(train_command(root, out, "crobo-test/env", 20, 8), env)
    pretrained = out / "checkpoints" / "last" / "pretrained_model"
    t1 = time.perf_counter()
    run(
        [
            str(LEROBOT_BIN / "lerobot-eval"),
            f"--policy.path={pretrained}",
            *env_args,
            f"--eval.n_episodes={episodes}",
            "--eval.batch_size=1",
            f"--seed={seed}",
            f"--output_dir={scored}",
        ],
        env,
    )
    t2 = time.perf_counter()
    info = json.loads((scored / "eval_info.json").read_text())
    crobo = last_json(
        run(
            [py, str(HELPER), "rollout", "--policy", str(pretrained), "--seed", str(seed),
             "--episodes", str(episodes), *helper_args],
            env,
        )
    )  # fmt: skip
    print(
        f"data + train {t1 - t0:.0f} s, lerobot-eval {t2 - t1:.0f} s, "
        f"crobo rollout {time.perf_counter() - t2:.0f} s"
    )
    print("lerobot-eval", json.dumps(info["per_task"][0]["metrics"]), "crobo", json.dumps(crobo))
    assert len(info["per_task"]) == 1 and info["overall"]["n_episodes"] == episodes
    assert len(info["per_task"][0]["metrics"]["video_paths"]) == episodes
    assert all(Path(p).is_file() for p in info["per_task"][0]["metrics"]["video_paths"])
    return info, crobo


@pytest.mark.slow
@needs_lerobot
def test_lerobot_eval_on_reacher_equals_crobos_rollout(tmp_path):
    """reacher/easy: lerobot-eval's per-episode returns are crobo's own rollout's, bit for bit
    (the simulator is deterministic per seed), and so is the mean; is_success stays False."""
    info, crobo = train_and_eval(
        tmp_path,
        ["--env.type=crobo_dmc", "--env.task=reacher/easy", "--env.image_size=64"],
        ["--env", "dmc", "--task", "reacher/easy", "--size", "64", "--frames", "20"],
        seed=1000,  # crobo eval bc's DMC rollout seeds are 1000, 1001, ...
        episodes=2,  # 500 decisions each, ~55 ms apiece on 2 CPU cores (render + ViT)
    )
    metrics = info["per_task"][0]["metrics"]
    assert crobo["seeds"] == [1000, 1001]
    assert metrics["sum_rewards"] == crobo["returns"]
    assert info["overall"]["avg_sum_reward"] == crobo["mean_return"]
    assert metrics["successes"] == [False] * 2
    assert len(set(crobo["returns"])) > 1  # the seeds differ, so a mix-up would show


@pytest.mark.slow
@needs_lerobot
def test_lerobot_eval_on_sdoor_open_equals_crobos_rollout(tmp_path):
    """sdoor_open (left_cap2): lerobot-eval's per-episode successes and solved-step counts
    (its sum_rewards) are crobo's own rollout's on the same seeds (crobo's kitchen seeds)."""
    seed = 100_000  # crobo eval bc's first rollout seed for run seed 0 at evaluation 0
    info, crobo = train_and_eval(
        tmp_path,
        ["--env.type=crobo_kitchen", "--env.task=sdoor_open", "--env.image_size=64"],
        ["--env", "kitchen", "--task", "sdoor_open", "--size", "64", "--frames", "20"],
        seed=seed,
        episodes=4,
    )
    metrics = info["per_task"][0]["metrics"]
    assert crobo["seeds"] == [seed + i for i in range(4)]
    assert metrics["successes"] == crobo["successes"]
    assert metrics["sum_rewards"] == [float(n) for n in crobo["solved_steps"]]
