"""The planning expert: MPPI on simulator copies, deterministic replay, the plan cache."""

import numpy as np
import pytest

from crobo.envs.kitchen import make
from crobo.envs.kitchen.experts import EXPERTS, make_expert, run_episode
from crobo.envs.kitchen.plan_cache import PlanCache
from crobo.envs.kitchen.planner import (
    PlannedExpert,
    PlannerConfig,
    Rollouts,
    plan_episode,
    scripted_actions,
)
from crobo.errors import ConfigError, DataError

TINY = PlannerConfig(samples=2, horizon=3, passes=1)


@pytest.fixture(scope="module")
def ldoor():
    env = make("ldoor_open", seed=0, size=16)
    yield env
    env.close()


def test_rollouts_restore_the_saved_state(ldoor):
    ldoor.reset(seed=4)
    rollouts = Rollouts(ldoor)
    rollouts.save()
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 9))
    first = rollouts.cost(actions)
    assert rollouts.cost(actions) == first  # same start, same actions: same outcome
    assert rollouts.cost(np.zeros((5, 9))) != first
    assert rollouts.steps == 15
    assert ldoor.t == 0 and ldoor.data.time == 0.0  # the env itself did not move


def test_a_plan_replays_exactly_in_another_env(ldoor):
    warm = scripted_actions(ldoor, 2)
    result = plan_episode(ldoor, 2, TINY, warm)
    assert result.actions.shape == (50, 9) and np.all(np.abs(result.actions) <= 1.0)
    assert result.sim_steps == TINY.budget() and result.passes == 1  # the warm start fails
    with make("ldoor_open", seed=0, size=16) as other:
        other.reset(seed=2)
        for action in result.actions:
            other.step(action)
        assert other.solved_steps == result.solved_steps
        assert other.task_progress() == pytest.approx(result.progress, abs=1e-12)


def test_a_warm_start_that_succeeds_is_kept():
    with make("sdoor_open", seed=0, size=16) as env:
        warm = scripted_actions(env, 0)
        result = plan_episode(env, 0, TINY, warm)
    assert result.success and result.passes == 0 and result.sim_steps == 0
    np.testing.assert_array_equal(result.actions, warm)


def test_planning_is_a_function_of_the_seed(ldoor):
    warm = scripted_actions(ldoor, 3)
    a = plan_episode(ldoor, 3, TINY, warm)
    b = plan_episode(ldoor, 3, TINY, warm)
    np.testing.assert_array_equal(a.actions, b.actions)


def test_plan_cache_round_trip_and_refusals(tmp_path, ldoor):
    cache = PlanCache(tmp_path)
    ldoor.reset(seed=5)
    expert = PlannedExpert(ldoor, TINY, cache)
    stored = cache.load("ldoor_open", 5, TINY)
    np.testing.assert_array_equal(stored.actions, expert.result.actions)
    assert cache.load("ldoor_open", 5, PlannerConfig(samples=3, horizon=3, passes=1)) is None
    assert cache.load("ldoor_open", 6, TINY) is None
    again = PlannedExpert(ldoor, TINY, cache)  # found, not planned again
    assert again.result.sim_steps == expert.result.sim_steps
    cache.path("ldoor_open", 5).write_bytes(b"broken")
    with pytest.raises(DataError, match="seed_000005.npz"):
        cache.load("ldoor_open", 5, TINY)


def test_bad_planner_settings_are_config_errors():
    with pytest.raises(ConfigError, match="samples"):
        PlannerConfig(samples=0)
    with pytest.raises(ConfigError, match="noise"):
        PlannerConfig(noise=0.0)
    assert PlannerConfig().times(10).passes == 10 * PlannerConfig().passes


def test_the_doors_are_planned_the_rest_scripted(ldoor):
    assert {t for t, kind in EXPERTS.items() if kind == "planned"} == {"ldoor_open", "micro_open"}
    ldoor.reset(seed=1)
    assert isinstance(make_expert(ldoor, config=TINY), PlannedExpert)


# Seeds the default planner solved when docs/kitchen.md was measured (a regression test of
# the expert, not a rate); about 1-2 minutes each on the loaded 2-core machine.
@pytest.mark.slow
@pytest.mark.parametrize("task, seed", [("ldoor_open", 0), ("micro_open", 0)])
def test_planned_expert_solves(task, seed):
    with make(task, seed=0, size=16) as env:
        assert run_episode(env, seed)
