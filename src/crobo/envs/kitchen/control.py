"""End-effector pose control for the kitchen Franka by damped least squares on MuJoCo Jacobians.

`pose_action` turns a desired pose of the `end_effector` site (between the fingertips) into
the environment's normalised joint-velocity action: the pose error is scaled into a per-step
Cartesian displacement, mapped to arm joint displacements with the damped pseudo-inverse of
the site Jacobian (`mj_jacSite`), with a null-space pull toward the start posture, and divided
by the displacement a full action produces in one step (2 rad/s x 0.08 s).

The environment's actions become position-servo targets relative to the current joint
positions, so gravity makes the arm settle short of every target by (gravity torque / servo
gain); left alone, that sag is a steady pose error of a few centimetres. The controller adds
it back as a feed-forward term (`qfrc_bias / kp`), which only an expert that knows the model
can do; a learned policy sees the same actions.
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
    sag = data.qfrc_bias[:N_ARM] / model.actuator_gainprm[:N_ARM, 0]  # (7,) rad
    arm = (dq + sag) / (action_scale * dt)
    finger = (fingers - data.qpos[N_ARM:N_ARM + 2]) / (action_scale * dt)
    return np.clip(np.concatenate([arm, finger]), -1.0, 1.0)


def solve_ik(model, scratch, q_start: np.ndarray, pos: np.ndarray, rot: np.ndarray, *,
             iters: int = 60, rot_weight: float = 0.3, damping: float = 0.03,
             step_cap: float = 0.3, posture: np.ndarray | None = None,
             null_gain: float = 0.05) -> tuple[np.ndarray, float]:
    """Arm joint positions that put the end effector at (pos, rot), by damped least squares.

    Runs on `scratch` (an MjData of the same model whose object joints match the scene), so the
    live simulation is untouched. Joints are clipped to their limits after every iteration;
    the null space pulls toward `posture` (default `q_start`) so that the solution stays a
    natural arm configuration near the start instead of a twisted one.

    Returns:
        (7,) joint positions and the remaining position error in metres.
    """
    import mujoco

    lo, hi = model.jnt_range[:N_ARM, 0], model.jnt_range[:N_ARM, 1]
    q = np.clip(q_start.astype(np.float64).copy(), lo, hi)
    ref = q.copy() if posture is None else np.asarray(posture, dtype=np.float64)
    sid = model.site(SITE).id
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    err = np.inf
    for _ in range(iters):
        scratch.qpos[:N_ARM] = q
        mujoco.mj_kinematics(model, scratch)
        mujoco.mj_comPos(model, scratch)
        cur_pos = scratch.site_xpos[sid]
        cur_rot = scratch.site_xmat[sid].reshape(3, 3)
        e_pos = pos - cur_pos
        err = float(np.linalg.norm(e_pos))
        e_rot = rotation_error(rot, cur_rot)
        if err < 1e-3 and np.linalg.norm(e_rot) < 1e-2:
            break
        mujoco.mj_jacSite(model, scratch, jacp, jacr, sid)
        jac = np.vstack([jacp[:, :N_ARM], rot_weight * jacr[:, :N_ARM]])  # (6, 7)
        twist = np.concatenate([e_pos, rot_weight * e_rot])                # (6,)
        pinv = jac.T @ np.linalg.inv(jac @ jac.T + damping**2 * np.eye(6))  # (7, 6)
        dq = pinv @ twist + (np.eye(N_ARM) - pinv @ jac) @ (null_gain * (ref - q))
        peak = np.max(np.abs(dq))
        if peak > step_cap:
            dq *= step_cap / peak
        q = np.clip(q + dq, lo, hi)
    return q, err


def joint_action(model, data, q_goal: np.ndarray, fingers: float, dt: float,
                 action_scale: float) -> np.ndarray:
    """(9,) normalised action that drives the arm toward joint positions `q_goal` (7,) as fast
    as the servos allow (each joint clipped on its own), with gravity sag fed forward."""
    sag = data.qfrc_bias[:N_ARM] / model.actuator_gainprm[:N_ARM, 0]  # (7,) rad
    arm = (q_goal - data.qpos[:N_ARM] + sag) / (action_scale * dt)
    finger = (fingers - data.qpos[N_ARM:N_ARM + 2]) / (action_scale * dt)
    return np.clip(np.concatenate([arm, finger]), -1.0, 1.0)


def solve_ik_restarts(model, scratch, q_start: np.ndarray, pos: np.ndarray, rot: np.ndarray,
                      rng: np.random.Generator, restarts: int = 8, tol: float = 0.005,
                      iters: int = 150) -> tuple[np.ndarray, float]:
    """`solve_ik` from `q_start`, and if that misses by more than `tol`, from random joint
    configurations too; returns the reachable solution closest to `q_start` (else the best)."""
    lo, hi = model.jnt_range[:N_ARM, 0], model.jnt_range[:N_ARM, 1]
    best_q, best_err = solve_ik(model, scratch, q_start, pos, rot, iters=iters, posture=q_start)
    if best_err <= tol:
        return best_q, best_err
    found = []
    for _ in range(restarts):
        q0 = rng.uniform(lo, hi)
        q, err = solve_ik(model, scratch, q0, pos, rot, iters=iters, posture=q0, null_gain=0.0)
        if err <= tol:
            found.append(q)
        elif err < best_err:
            best_q, best_err = q, err
    if found:
        q = min(found, key=lambda c: float(np.max(np.abs(c - q_start))))
        return q, 0.0
    return best_q, best_err
