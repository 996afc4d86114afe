"""The LeRobot policy plugin plugins/lerobot_policy_crobo (`--policy.type=crobo`).

The quick test reads the plugin's files for what lerobot's discovery relies on, without
importing lerobot. The slow one runs real lerobot 0.6.1 in .venv-lerobot
(scripts/setup_lerobot_env.sh): a synthetic LeRobotDataset, lerobot-train on it, and
select_action from the saved policy.
"""

import ast
import json
import re
import time
from pathlib import Path

import pytest
from lerobot_harness import LEROBOT_BIN, REPO, last_json, lerobot_env, run, train_command

PLUGIN = REPO / "plugins" / "lerobot_policy_crobo"
PACKAGE = PLUGIN / "src" / "lerobot_policy_crobo"
HELPER = Path(__file__).with_name("lerobot_synthetic.py")
LOSS = re.compile(r"step:(\S+) .*?\bloss:([0-9.]+)")


def test_plugin_follows_lerobots_naming_conventions():
    """lerobot imports distributions whose metadata Name starts with 'lerobot_policy_'
    (register_third_party_plugins), then resolves <X>Config's module configuration_<t> to
    modeling_<t>.<X>Policy and processor_<t>.make_<t>_pre_post_processors."""
    name = re.search(r'^name = "(.+)"$', (PLUGIN / "pyproject.toml").read_text(), re.M)[1]
    assert name == PACKAGE.name and name.startswith("lerobot_policy_")  # underscores, not dashes
    defined = {}
    for module in ("configuration_crobo", "modeling_crobo", "processor_crobo"):
        tree = ast.parse((PACKAGE / f"{module}.py").read_text())
        defined[module] = {n.name: n for n in tree.body if hasattr(n, "name")}
    config = defined["configuration_crobo"]["CroboConfig"]
    registered = [
        d.args[0].value
        for d in config.decorator_list
        if isinstance(d, ast.Call) and getattr(d.func, "attr", "") == "register_subclass"
    ]
    assert registered == ["crobo"]
    assert "CroboPolicy" in defined["modeling_crobo"]
    assert "make_crobo_pre_post_processors" in defined["processor_crobo"]


@pytest.mark.slow
@pytest.mark.skipif(
    not (LEROBOT_BIN / "lerobot-train").exists(),
    reason="no .venv-lerobot with lerobot 0.6.1 (bash scripts/setup_lerobot_env.sh)",
)
def test_lerobot_train_and_select_action(tmp_path):
    """lerobot-train --policy.type=crobo on a synthetic dataset: the logged loss falls, and the
    saved policy gives actions of the dataset's shape through its saved processors."""
    env = lerobot_env(tmp_path)
    py = str(LEROBOT_BIN / "python")
    root, out = tmp_path / "ds", tmp_path / "train"
    t0 = time.perf_counter()
    written = last_json(
        run([py, str(HELPER), "write", "--root", str(root), "--episodes", "4", "--frames", "20"],
            env)
    )  # fmt: skip
    assert written["frames"] == 80
    proc = run(train_command(root, out, "crobo-test/point", 80, 16, "--log_freq=20"), env)
    log = proc.stdout + proc.stderr
    losses = [float(v) for _, v in LOSS.findall(log)]
    print("losses", losses, f"({time.perf_counter() - t0:.0f} s with the dataset)")
    assert len(losses) >= 3, log[-3000:]
    assert losses[-1] < 0.5 * losses[0], losses
    pretrained = out / "checkpoints" / "last" / "pretrained_model"
    saved = json.loads((pretrained / "config.json").read_text())
    assert saved["type"] == "crobo" and saved["encoder"] == "random:tiny/16@64"
    assert saved["normalization_mapping"]["VISUAL"] == "IDENTITY"
    got = last_json(
        run([py, str(HELPER), "check", "--root", str(root), "--policy", str(pretrained)], env)
    )
    print(got)
    assert got["action_shape"] == [8, 2]
    assert got["image_dtype"] == "torch.float32" and 0 <= got["image_range"][0] < 1
    assert got["head_in_dim"] == 192 + 2  # ViT-Ti [CLS] ++ the 2-D state
    assert got["visual_norm"] == "IDENTITY"
    assert got["mean_pool_inputs_shape"] == [8, 192 + 2]
    assert got["uint8_max_abs_diff"] < 1e-4
    assert "normalised twice" in got["visual_mean_std_refused"]
    assert got["mean_abs_error"] < got["mean_abs_action"]  # better than predicting zero
