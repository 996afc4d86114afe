"""The LeRobot env plugin plugins/lerobot_env_crobo (`--env.type=crobo_kitchen` / `crobo_dmc`).

The quick tests read the plugin's files for what LeRobot's discovery relies on, without
importing LeRobot or the plugin, and check that the plugin refuses to load without LeRobot in
one line. The slow ones run real LeRobot 0.6.1 in .venv-lerobot (scripts/setup_lerobot_env.sh):
the env types through LeRobot's config parsing and make_env, and for reacher/easy and
sdoor_open a tiny row of scripts/lerobot_agreement.py: a crobo policy trained by lerobot-train
on crobo's exported expert demos, scored by lerobot-eval and by crobo's own rollout of the same
seeds, episode by episode.
"""

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from lerobot_harness import LEROBOT_BIN, REPO, agreement_row, last_json, lerobot_env, run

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


def agree(tmp_path: Path, *args: str) -> dict:
    """A tiny row of scripts/lerobot_agreement.py: 2 expert demos, lerobot-train
    --policy.type=crobo for 20 steps on a random ViT-Ti/16 at 64 px, lerobot-eval one env at a
    time (--eval.batch_size=1: in a batch of n the head's matmuls on (n, I) round differently
    from crobo's (1, I), ~3e-8, and the trajectories drift apart; see docs/lerobot.md), and
    crobo's rollout of the same seeds: its row.json, after checks of lerobot-eval's own files."""
    common = [
        "--encoder",
        "random:tiny/16@64",
        "--demos",
        "2",
        "--steps",
        "20",
        "--batch-size",
        "8",
    ]
    row = agreement_row(tmp_path, *args, *common)
    print(json.dumps(row["seconds"]), json.dumps(row["result"]))
    info = json.loads((Path(row["paths"]["lerobot_eval"]) / "eval_info.json").read_text())
    episodes = row["spec"]["episodes"]
    assert len(info["per_task"]) == 1 and info["overall"]["n_episodes"] == episodes
    assert len(info["per_task"][0]["metrics"]["video_paths"]) == episodes
    assert all(Path(p).is_file() for p in info["per_task"][0]["metrics"]["video_paths"])
    assert all(isinstance(row["seconds"][s], float) for s in row["seconds"])  # every stage ran
    return row


@pytest.mark.slow
@needs_lerobot
def test_lerobot_eval_on_reacher_equals_crobos_rollout(tmp_path):
    """reacher/easy: lerobot-eval's per-episode returns are crobo's own rollout's, bit for bit
    (the simulator is deterministic per seed), and so is the mean."""
    row = agree(
        tmp_path,
        *["--task", "reacher/easy", "--demo-steps", "20"],  # 20 frames a demo; eval is 500 steps
        *["--episodes", "2"],  # 500 decisions each, ~55 ms apiece on 2 CPU cores (render + ViT)
    )
    result = row["result"]
    assert [e["seed"] for e in result["episodes"]] == [1000, 1001]  # crobo eval bc's DMC seeds
    assert result["equal"] == result["n"] == 2
    assert result["max_abs_return_difference"] == 0.0
    assert row["lerobot_overall"]["avg_sum_reward"] == result["crobo"]["mean_return"]
    assert len({e["crobo_return"] for e in result["episodes"]}) > 1  # a seed mix-up would show


@pytest.mark.slow
@needs_lerobot
def test_lerobot_eval_on_sdoor_open_equals_crobos_rollout(tmp_path):
    """sdoor_open (left_cap2): lerobot-eval's per-episode successes and solved-step counts
    (its sum_rewards) are crobo's own rollout's on the same seeds (crobo's kitchen seeds)."""
    row = agree(tmp_path, "--task", "sdoor_open", "--camera", "left_cap2", "--episodes", "4")
    result = row["result"]
    assert [e["seed"] for e in result["episodes"]] == [100_000 + i for i in range(4)]
    assert result["equal"] == result["n"] == 4
    assert result["lerobot"]["successes"] == result["crobo"]["successes"]
