"""The Franka Kitchen BC suite on the BC core: demos, policy inputs, a short run end to end."""

import pickle

import numpy as np
import pytest

from crobo.envs.kitchen.env import ENV_VERSION
from crobo.errors import DataError
from crobo.evaluation.bc.core import Budget, Evaluator, Schedule, run_bc, training_data
from crobo.evaluation.bc.features import load_featurizer
from crobo.evaluation.bc.kitchen import EVAL_SEED_BASE, KitchenSuite, task_folder
from crobo.evaluation.bc.kitchen_demos import record
from crobo.evaluation.bc.kitchen_files import r3m_pickle_path
from crobo.evaluation.bc.policy import build_policy


@pytest.fixture(scope="module")
def demo_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitchen_bc")
    record(
        "sdoor_open",
        "left_cap2",
        1,
        root / task_folder("sdoor_open", "left_cap2"),
        size=32,
        progress=False,
    )
    return root


def test_policy_is_r3m_shaped():
    suite = KitchenSuite()
    spec = suite.policy_spec(32 + 9, 9)
    policy = build_policy(spec)
    assert [type(m).__name__ for m in policy] == [
        "BatchNorm1d",
        "Linear",
        "Tanh",
        "Linear",
        "Tanh",
        "Linear",
    ]
    assert policy[-1].weight.abs().max() < 0.01  # last layer scaled by 1e-2
    assert suite.variants("micro_open") == ("left_cap2", "right_cap2")
    assert suite.eval_seeds(3, 2, 2) == [EVAL_SEED_BASE + 5, EVAL_SEED_BASE + 6]


def test_inputs_are_features_and_joint_positions(demo_root):
    suite = KitchenSuite()
    demos = suite.open_demos("sdoor_open", demo_root, 1, "left_cap2")
    assert demos.env == {"size": 32, "camera": "left_cap2", "env": ENV_VERSION}
    x, y = training_data(
        suite, "sdoor_open", load_featurizer("py:standin_encoder:make"), demos, None
    )
    assert x.shape == (50, 32 + 9) and y.shape == (50, 9)
    np.testing.assert_allclose(x[:, 32:], demos.refs[0].read("proprio")["proprio"])
    with pytest.raises(DataError, match="right_cap2"):
        suite.open_demos("sdoor_open", demo_root, 1, "right_cap2")


def test_short_run_end_to_end(demo_root):
    suite = KitchenSuite()
    demos = suite.open_demos("sdoor_open", demo_root, 1, "left_cap2")
    budget = Budget("test", demos=1, schedule=Schedule("step", 20, 10, 8), rollouts=1, seeds=(0,))
    featurizer = load_featurizer("py:standin_encoder:make")
    with Evaluator(suite, featurizer, workers=0) as evaluator:
        result = run_bc(
            suite, "sdoor_open", featurizer, demos, budget, 0, None, evaluator, log=lambda s: None
        )
    assert [u for u, _ in result.curve] == [10, 20]
    assert all(score in (0.0, 100.0) for _, score in result.curve)
    assert result.rollout_frames_encoded == 2 * 50


def test_r3m_pickles_are_demos(tmp_path):
    rng = np.random.default_rng(0)
    paths = [
        {
            "observations": rng.normal(size=(5, 30)),
            "actions": rng.uniform(-1, 1, (5, 9)),
            "rewards": np.zeros(5),
            "images": rng.integers(0, 255, (5, 16, 16, 3), dtype=np.uint8),
        }
        for _ in range(2)
    ]
    file = r3m_pickle_path(tmp_path, "light_on", "right_cap2")
    file.parent.mkdir(parents=True)
    file.write_bytes(pickle.dumps(paths))
    demos = KitchenSuite().open_demos("light_on", tmp_path, 2, "right_cap2")
    assert demos.env == {"size": 16, "camera": "right_cap2", "env": ENV_VERSION}
    assert len(demos.refs) == 2
    np.testing.assert_allclose(
        demos.refs[1].read("proprio")["proprio"], paths[1]["observations"][:, :9], rtol=1e-6
    )
    assert demos.refs[0].key != demos.refs[1].key


def test_demos_of_an_older_kitchen_are_refused(demo_root, tmp_path):
    import json
    import shutil

    folder = tmp_path / task_folder("sdoor_open", "left_cap2")
    shutil.copytree(demo_root / task_folder("sdoor_open", "left_cap2"), folder)
    index = json.loads((folder / "index.json").read_text())
    del index["settings"]["env"]  # as recorded before the R3M action scale and start pose
    (folder / "index.json").write_text(json.dumps(index))
    with pytest.raises(DataError, match="record it again"):
        KitchenSuite().open_demos("sdoor_open", tmp_path, 1, "left_cap2")
