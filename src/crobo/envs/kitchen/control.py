"""End-effector pose control for the kitchen Franka by damped least squares on MuJoCo Jacobians.

`pose_action` turns a desired pose of the `end_effector` site (between the fingertips) into
the environment's normalised joint-velocity action: the pose error is scaled into a per-step
Cartesian displacement, mapped to arm joint displacements with the damped pseudo-inverse of
the site Jacobian (`mj_jacSite`), with a null-space pull toward the start posture, and divided
by the displacement a full action produces in one step (2 rad/s x 0.08 s).
"""

from __future__ import annotations

import numpy as np

N_ARM = 7
SITE = "end_effector"


def rotation_error(r_des: np.ndarray, r_cur: np.ndarray) -> np.ndarray:
    """(3,) world-frame rotation vector that turns orientation `r_cur` into `r_des` (3x3 each)."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (r_des @ r_cur.T).reshape(-1))
    if quat[0] < 0:  # the short way round
        quat = -quat
    sin_half = np.linalg.norm(quat[1:])
    if sin_half < 1e-9:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(sin_half, quat[0])
    return quat[1:] / sin_half * angle


def site_pose(model, data, site: str = SITE) -> tuple[np.ndarray, np.ndarray]:
    """(3,) position and (3, 3) orientation of a site in the world frame."""
    s = data.site(site)
    return s.xpos.copy(), s.xmat.reshape(3, 3).copy()


def pose_action(model, data, pos: np.ndarray, rot: np.ndarray, fingers: float,
                posture: np.ndarray, dt: float, action_scale: float, *,
                gain: float = 0.9, max_move: float = 0.08, max_turn: float = 0.35,
                rot_weight: float = 0.5, damping: float = 0.05, null_gain: float = 0.1) -> np.ndarray:
    """(9,) normalised joint-velocity action that moves the end effector toward (pos, rot).

    Args:
        pos, rot: desired site position (3,) and orientation (3, 3), world frame.
        fingers: desired opening of each finger in metres (0 closed, 0.04 open).
        posture: (7,) arm joint positions the null space is pulled toward.
        dt, action_scale: control step in seconds and rad/s of a full action.
        gain: fraction of the pose error to remove per step.
        max_move, max_turn: per-step caps on the Cartesian displacement (m) and turn (rad).
        rot_weight: weight of orientation rows against position rows (m per rad).
        damping: damping of the least-squares inverse.
        null_gain: per-step pull of the posture in the null space.
    """
    import mujoco

    cur_pos, cur_rot = site_pose(model, data)
    move = gain * (pos - cur_pos)
    norm = np.linalg.norm(move)
    if norm > max_move:
        move *= max_move / norm
    turn = gain * rotation_error(rot, cur_rot)
    norm = np.linalg.norm(turn)
    if norm > max_turn:
        turn *= max_turn / norm
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, data.site(SITE).id)
    jac = np.vstack([jacp[:, :N_ARM], rot_weight * jacr[:, :N_ARM]])  # (6, 7)
    twist = np.concatenate([move, rot_weight * turn])                  # (6,)
    jjt = jac @ jac.T + damping**2 * np.eye(6)
    pinv = jac.T @ np.linalg.inv(jjt)                                  # (7, 6)
    q = data.qpos[:N_ARM]
    dq = pinv @ twist + (np.eye(N_ARM) - pinv @ jac) @ (null_gain * (posture - q))
    arm = dq / (action_scale * dt)
    peak = np.max(np.abs(arm))
    if peak > 1.0:  # keep the direction, not per-joint clipping
        arm /= peak
    finger = (fingers - data.qpos[N_ARM:N_ARM + 2]) / (action_scale * dt)
    return np.clip(np.concatenate([arm, finger]), -1.0, 1.0)
