"""Kinematics helpers of the kitchen expert: IK on MuJoCo Jacobians, orientation errors, actions."""

import mujoco
import numpy as np
import pytest

from crobo.envs.kitchen import make
from crobo.envs.kitchen.control import (
    STEP_SPEED,
    joint_action,
    orientation_error,
    rotation_error,
    solve_ik,
    tool_pose,
    travel_steps,
)


def _rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_rotation_error_is_the_rotation_vector():
    np.testing.assert_allclose(rotation_error(_rot_z(0.3), np.eye(3)), [0, 0, 0.3], atol=1e-9)
    # Aligning only the z axis ignores a turn about z.
    np.testing.assert_allclose(orientation_error(_rot_z(0.3), np.eye(3), "z"), 0.0, atol=1e-9)


def test_ik_reaches_a_pose_the_arm_can_take():
    env = make("light_on", seed=0, size=16)
    m, d = env.model, env.data
    scratch = mujoco.MjData(m)
    scratch.qpos[:] = d.qpos
    q_true = d.qpos[:7] + np.array([0.2, -0.1, 0.15, 0.2, -0.2, 0.1, 0.3])
    scratch.qpos[:7] = q_true
    mujoco.mj_kinematics(m, scratch)
    pos, rot = tool_pose(m, scratch)
    q, err = solve_ik(m, scratch, d.qpos[:7].copy(), pos, rot, iters=500)
    assert err < 2e-3
    scratch.qpos[:7] = q
    mujoco.mj_kinematics(m, scratch)
    got_pos, got_rot = tool_pose(m, scratch)
    assert np.linalg.norm(got_pos - pos) < 2e-3
    assert np.linalg.norm(rotation_error(rot, got_rot)) < 0.05
    assert np.all(q >= m.jnt_range[:7, 0]) and np.all(q <= m.jnt_range[:7, 1])


def test_joint_action_moves_toward_the_goal_within_the_box():
    env = make("light_on", seed=0, size=16)
    goal = env.data.qpos[:7] + 0.3
    action = joint_action(env.model, env.data, goal, 0.04, env.dt, 2.0)
    assert action.shape == (9,) and np.all(np.abs(action) <= 1.0)
    before = env.data.qpos[:7].copy()
    env.step(action)
    assert np.all(np.abs(goal - env.data.qpos[:7]) < np.abs(goal - before))
    assert travel_steps(before, goal) == pytest.approx(float(np.max(0.3 / STEP_SPEED)))
