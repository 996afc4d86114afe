"""Franka Kitchen single-task environments (R3M protocol) and their scripted experts."""

import mujoco
import numpy as np
import pytest

from crobo.envs.kitchen import CAMERAS, OBJECT_JOINTS, TASKS, make
from crobo.envs.kitchen.env import HORIZON
from crobo.envs.kitchen.experts import run_episode
from crobo.envs.kitchen.plans import HALF_TURN, PLANS, hand
from crobo.envs.kitchen.r3m import MAX_START_CONTACTS, START_QPOS, quat_to_xyz_angles
from crobo.envs.kitchen.scripted import ScriptedExpert
from crobo.errors import ConfigError, CroboError


@pytest.fixture(scope="module")
def envs():
    made = {task: make(task, seed=0, size=48) for task in TASKS}
    yield made
    for env in made.values():
        env.close()


def test_registry_lists_valid_names_on_unknown_task():
    with pytest.raises(ConfigError) as err:
        make("kettle_push")
    for name in TASKS:
        assert name in str(err.value)


def test_unknown_camera_lists_cameras(envs):
    with pytest.raises(ConfigError, match="left_cap2"):
        envs["light_on"].render("overhead")


@pytest.mark.parametrize("task", list(TASKS))
def test_reset_and_render_both_cameras(envs, task):
    env = envs[task]
    proprio = env.reset(seed=1)
    assert proprio.shape == (9,) and np.all(np.isfinite(proprio))
    for camera in CAMERAS:
        image = env.render(camera)
        assert image.shape == (48, 48, 3) and image.dtype == np.uint8
        assert image.std() > 5.0  # a scene, not a blank frame


def test_cameras_see_different_views(envs):
    env = envs["micro_open"]
    env.reset(seed=0)
    assert (
        np.abs(env.render("left_cap2").astype(int) - env.render("right_cap2").astype(int)).mean()
        > 10
    )


def test_full_size_render():
    with make("knob1_on", seed=0) as env:
        assert env.render().shape == (256, 256, 3)


@pytest.mark.parametrize("task", list(TASKS))
def test_solved_rule_on_hand_set_states(envs, task):
    env = envs[task]
    env.reset(seed=2)
    start = env.object_qpos()
    assert not env.is_solved()  # every task starts unsolved
    solved = start.copy()
    solved[OBJECT_JOINTS.index(env.task.joint)] = env.task.goal
    env.set_object_qpos(solved)
    assert env.is_solved()
    # Within 0.15 x range of the goal still counts, beyond it does not.
    lo, hi = env.model.joint(env.task.joint).range
    near = solved.copy()
    near[OBJECT_JOINTS.index(env.task.joint)] -= np.sign(env.task.goal) * 0.1 * (hi - lo)
    env.set_object_qpos(near)
    assert env.is_solved()
    far = solved.copy()
    far[OBJECT_JOINTS.index(env.task.joint)] -= np.sign(env.task.goal) * 0.2 * (hi - lo)
    env.set_object_qpos(far)
    assert not env.is_solved()
    # Disturbing another object breaks it: its goal is where it started.
    other = solved.copy()
    k = (OBJECT_JOINTS.index(env.task.joint) + 1) % len(OBJECT_JOINTS)
    lo_k, hi_k = env.model.joint(OBJECT_JOINTS[k]).range
    other[k] = lo_k if abs(start[k] - lo_k) > abs(start[k] - hi_k) else hi_k
    env.set_object_qpos(other)
    assert not env.is_solved()


def test_success_needs_more_than_five_solved_steps(envs):
    env = envs["sdoor_open"]
    env.reset(seed=0)
    solved = env.object_qpos()
    solved[OBJECT_JOINTS.index("slide_cabinet")] = 0.44
    env.set_object_qpos(solved)
    for step in range(6):
        assert env.step(np.zeros(9)).solved
        assert env.success == (step + 1 > 5)
    assert env.solved_steps == 6


def test_start_pose_is_r3m_key_1_with_fingers_open(envs):
    env = envs["light_on"]
    proprio = env.reset(seed=3)
    np.testing.assert_allclose(proprio, START_QPOS, atol=0.05 * 0.5 * 5.8)  # noise bound
    assert np.all(proprio[7:] > 0.035)  # fingers open (R3M's key 1: 0.04)


def test_kettle_stays_in_the_world_when_the_desk_moves(envs):
    env = envs["light_on"]
    kettle = env.model.joint("kettle").qposadr[0]
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        assert np.any(env.desk_shift != 0)
        np.testing.assert_allclose(env.data.qpos[kettle : kettle + 3], env.model.key_qpos[0][23:26])


def test_desk_redraw_keeps_only_starts_with_at_most_four_contacts(envs):
    env = envs["light_on"]
    redrawn = 0
    for seed in range(12):
        env.reset(seed=seed)
        assert env.data.ncon <= MAX_START_CONTACTS
        redrawn += env.start_draws > 1
        # A desk raised by 1 cm pushes the stove into the kettle: the rule rejects it.
        assert env.desk_shift[2] < 0.01
    assert redrawn > 0  # the rule fires (about half the draws raise the desk)


def test_solved_test_counts_the_kettle(envs):
    env = envs["sdoor_open"]
    env.reset(seed=0)
    solved = env.object_qpos()
    solved[OBJECT_JOINTS.index("slide_cabinet")] = 0.44
    env.set_object_qpos(solved)
    assert env.is_solved()
    kettle = env.model.joint("kettle").qposadr[0]
    env.data.qpos[kettle + 3 : kettle + 7] = [np.cos(0.6), np.sin(0.6), 0.0, 0.0]  # tipped 1.2 rad
    mujoco.mj_forward(env.model, env.data)
    assert not env.is_solved()  # beyond 0.15 x 6.28 rad of R3M's kettle hinge


def test_kettle_angles_match_three_hinges_about_x_y_z():
    angles = np.array([0.3, -0.4, 1.1])
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in enumerate(angles):  # Rx(a) Ry(b) Rz(c): each hinge turns the next
        q = np.zeros(4)
        vec = np.zeros(3)
        vec[axis] = 1.0
        mujoco.mju_axisAngle2Quat(q, vec, angle)
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, quat, q)
        quat = out
    np.testing.assert_allclose(quat_to_xyz_angles(quat), angles, atol=1e-9)


def test_action_is_a_velocity_of_two_pi_per_unit(envs):
    env = envs["knob1_on"]
    env.reset(seed=0)
    before = env.proprio
    action = np.zeros(9)
    action[0] = 0.1
    env.step(action)
    expected = before[0] + 0.1 * 2 * np.pi * env.dt  # R3M's vel_range +-4 pi / 2
    assert env.data.ctrl[0] == pytest.approx(expected)


def test_reset_is_seeded_and_randomised(envs):
    env = envs["light_on"]
    a = env.reset(seed=5)
    desk_a = env.model.body("desk").pos.copy()
    b = env.reset(seed=5)
    assert np.array_equal(a, b) and np.array_equal(desk_a, env.model.body("desk").pos)
    c = env.reset(seed=6)
    assert not np.allclose(a, c)
    shift = env.model.body("desk").pos - np.array([-0.1, 0.75, 0.0])
    assert np.all(np.abs(shift) <= 0.1) and np.any(shift != 0)


def test_actions_are_clipped_and_horizon_enforced(envs):
    env = envs["knob1_on"]
    env.reset(seed=0)
    env.step(np.full(9, 5.0))
    big = env.proprio
    env.reset(seed=0)
    env.step(np.ones(9))
    assert np.allclose(big, env.proprio)
    with pytest.raises(CroboError, match="9 values"):
        env.step(np.zeros(7))
    for _ in range(HORIZON - 1):
        result = env.step(np.zeros(9))
    assert result.done
    with pytest.raises(CroboError, match="over"):
        env.step(np.zeros(9))


def test_every_task_has_plans():
    assert set(PLANS) == set(TASKS)


def test_expert_opens_the_sliding_door(envs):
    env = envs["sdoor_open"]
    expert = None
    for seed in (0, 1):
        env.reset(seed=seed)
        expert = expert or ScriptedExpert(env)
        assert run_episode(env, seed, expert)
        assert env.task_progress() > 0.374


# Seeds on which the (rehearsed) scripted expert succeeded when docs/kitchen.md was measured: a
# regression test of the expert, not a rate (the rates are in the docs). The microwave's
# scripted expert is the warm start of its planned one. The default run plays each task's first
# seed (about 25 s on a 2-core CPU without AMX); every seed runs in the slow test.
EXPERT_SEEDS = {
    "knob1_on": (0, 6, 14),
    "light_on": (1, 2, 3),
    "sdoor_open": (0, 1, 2),
    "micro_open": (3, 6, 12),  # 12: a full-speed plan, found in rehearsal
}


def _play(task: str, seeds: tuple[int, ...]) -> None:
    """One expert, rehearsed on the first seed's scene, plays every seed (as a recording does)."""
    with make(task, seed=0, size=16) as env:
        expert = None
        for seed in seeds:
            env.reset(seed=seed)
            expert = expert or ScriptedExpert(env)
            assert run_episode(env, seed, expert), f"{task} seed {seed}"


@pytest.mark.parametrize("task", EXPERT_SEEDS)
def test_scripted_expert_solves_each_task(task):
    _play(task, EXPERT_SEEDS[task][:1])


@pytest.mark.slow
@pytest.mark.parametrize("task", EXPERT_SEEDS)
def test_scripted_expert_solves_each_task_on_every_recorded_seed(task):
    _play(task, EXPERT_SEEDS[task])


def test_first_plan_without_rehearsal_is_the_first_candidate(envs):
    env = envs["light_on"]
    env.reset(seed=0)
    assert ScriptedExpert(env, rehearse=False).plan is PLANS["light_on"][0]


def test_privileged_state_holds_joints_and_the_desk_shift(envs):
    env = envs["sdoor_open"]
    shifts = []
    for seed in (0, 1):
        env.reset(seed=seed)
        state = env.state()
        assert state.shape == (21,)
        np.testing.assert_array_equal(state[:9], env.proprio)
        np.testing.assert_array_equal(state[9:18], env.object_qpos())
        assert np.all(np.abs(state[18:]) <= 0.1)
        shifts.append(state[18:])
    assert not np.allclose(shifts[0], shifts[1])  # the desk moves between episodes


def test_hand_roll_turns_about_the_pointing_axis():
    base, rolled = hand(0.2, -0.3), hand(0.2, -0.3, 0.5)
    np.testing.assert_allclose(rolled[:, 2], base[:, 2], atol=1e-12)  # same pointing axis
    assert float(rolled[:, 1] @ base[:, 1]) == pytest.approx(np.cos(0.5))
    flipped = base @ HALF_TURN  # the same hold with the fingers swapped
    np.testing.assert_allclose(flipped[:, 2], base[:, 2], atol=1e-12)
    np.testing.assert_allclose(flipped[:, 1], -base[:, 1], atol=1e-12)
    np.testing.assert_allclose(flipped @ flipped.T, np.eye(3), atol=1e-12)
