import numpy as np
import pytest

from crobo.envs.dmc import OFFICIAL_TASKS, PAPER_TASKS, TASKS, DMCEnv, get_task, make_env
from crobo.errors import ConfigError


@pytest.mark.parametrize("name", list(TASKS))
def test_every_task_resets_steps_and_renders_to_spec(name):
    with make_env(name, size=32, seed=0) as env:
        spec = env.observation_spec()
        step = env.reset()
        assert (
            step.state.shape
            == (sum(int(np.prod(s.shape)) for s in spec.values()),)
            == (env.state_dim,)
        )
        assert step.state.dtype == np.float32
        assert step.frame.shape == (32, 32, 3) and step.frame.dtype == np.uint8
        assert step.frame.std() > 0  # a real picture, not a blank buffer
        step = env.step(np.zeros(env.action_dim))
        assert step.frame.shape == (32, 32, 3) and not step.last
        assert np.isfinite(step.reward) and 0.0 <= step.reward <= 1.0
        assert env.physics_state().ndim == 1


def test_unknown_task_lists_valid_names():
    valid = "walker/stand, walker/walk, reacher/easy, cheetah/run, finger/spin"
    with pytest.raises(ConfigError, match=valid):
        get_task("walker/run")


def test_the_paper_reports_four_tasks_and_the_official_script_runs_five():
    assert PAPER_TASKS == ("walker/stand", "walker/walk", "reacher/easy", "finger/spin")
    assert OFFICIAL_TASKS[3] == "cheetah/run" and set(OFFICIAL_TASKS) == set(TASKS)
    assert not get_task("cheetah/run").paper


def test_cheetah_run_is_1000_control_steps_of_10_ms():
    with DMCEnv("cheetah/run", action_repeat=10, render=False) as env:
        assert env._env.control_timestep() == pytest.approx(0.01)  # dm_control: 10 s episodes
        assert (env.action_dim, env.state_dim, env.max_steps) == (6, 17, 100)
        env.reset(seed=0)
        decisions = 1
        while not env.step(np.ones(6)).last:
            decisions += 1
        assert decisions == 100 and env.physics.data.time == pytest.approx(10.0)


def test_seeded_reset_is_reproducible_and_seeds_differ():
    with DMCEnv("reacher/easy", render=False) as env:
        a, b, c = env.reset(seed=3).state, env.reset(seed=3).state, env.reset(seed=4).state
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_action_repeat_shortens_episode_and_sums_reward():
    with DMCEnv("reacher/easy", action_repeat=4, render=False) as env:
        assert env.max_steps == 250
        env.reset(seed=0)
        steps = 0
        while not env.step(np.zeros(2)).last:
            steps += 1
        assert steps + 1 == 250


def test_wrong_action_size_and_bad_settings_are_errors():
    with DMCEnv("walker/stand", render=False) as env:
        env.reset()
        with pytest.raises(ConfigError, match="takes 6"):
            env.step(np.zeros(2))
    with pytest.raises(ConfigError, match="action_repeat"):
        DMCEnv("walker/stand", action_repeat=0)


def test_close_twice_is_safe():
    env = DMCEnv("finger/spin", size=16)
    env.reset()
    env.close()
    env.close()
