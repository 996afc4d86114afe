import numpy as np
import pytest

from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.core import Evaluator, Schedule, train_and_evaluate, training_data
from crobo.evaluation.bc.dmc import DMCSuite
from crobo.evaluation.bc.features import load_featurizer
from crobo.evaluation.bc.policy import PolicySpec


def test_eval_points_every_n_and_the_last():
    assert Schedule("epoch", 100, 5, 256).eval_points() == list(range(5, 101, 5))
    assert Schedule("step", 7, 3, 32).eval_points() == [3, 6, 7]
    # CortexBench: 0-based epoch index 5, 10, ..., 95 and the last = after 6, 11, ..., 96, 100.
    cortexbench = Schedule("epoch", 100, 5, 256, eval_offset=1).eval_points()
    assert cortexbench == [*range(6, 97, 5), 100] and len(cortexbench) == 20
    with pytest.raises(ConfigError):
        Schedule("minute", 1, 1, 1)


@pytest.mark.parametrize(
    "schedule", [Schedule("epoch", 30, 10, 64), Schedule("step", 600, 200, 32)]
)
def test_training_fits_a_linear_map_and_evaluates_on_schedule(schedule):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(512, 8)).astype(np.float32)
    y = (x @ rng.normal(size=(8, 2)) * 0.3).astype(np.float32)
    import torch

    def evaluate(policy):  # score = negative MSE on the training set, in eval mode
        with torch.no_grad():
            return -float(((policy(torch.from_numpy(x)) - torch.from_numpy(y)) ** 2).mean())

    curve = train_and_evaluate(
        x, y, PolicySpec(8, 2, (64, 64)), schedule, seed=0, evaluate=evaluate, log=lambda s: None
    )
    assert [u for u, _ in curve] == schedule.eval_points()
    assert curve[-1][1] > -0.05 and curve[-1][1] > curve[0][1] - 1e-6


def test_action_size_mismatch_is_a_clear_error(reacher_demos):
    suite = DMCSuite()
    demos = suite.open_demos("reacher/easy", reacher_demos, 2)
    with pytest.raises(DataError, match="walker/stand takes 6"):
        training_data(suite, "walker/stand", load_featurizer("state"), demos, None)
    x, y = training_data(suite, "reacher/easy", load_featurizer("state"), demos, None)
    assert x.shape == (60, 18) and y.shape == (60, 2)


def test_in_process_rollouts_are_seeded(reacher_demos):
    suite = DMCSuite()
    demos = suite.open_demos("reacher/easy", reacher_demos, 1)
    spec = suite.policy_spec(3 * 32, 2)
    from crobo.evaluation.bc.policy import build_policy

    policy = build_policy(spec).eval()
    with Evaluator(suite, load_featurizer("py:standin_encoder:make"), workers=0) as ev:
        a = ev.evaluate("reacher/easy", demos.env, policy, spec, [1000, 1001])
        b = ev.evaluate("reacher/easy", demos.env, policy, spec, [1000, 1001])
        assert a == b and ev.frames_encoded == 2 * 2 * 30


def test_dmc_suite_follows_cortexbench():
    from crobo.envs.dmc import DEFAULT_ACTION_REPEAT
    from crobo.evaluation.bc.policy import build_policy

    suite = DMCSuite()
    assert suite.budget("paper").schedule.eval_points()[:2] == [6, 11]
    assert suite.normalize(1000.0) == 100.0 and suite.normalize(431.0) == pytest.approx(43.1)
    head = build_policy(suite.policy_spec(1152, 6))[-1]
    assert head.weight.abs().max() < 0.01  # mjrl's BatchNormMLP: last layer x 1e-2 at init
    assert DEFAULT_ACTION_REPEAT == 2 and suite.pickle_action_repeat == 2
