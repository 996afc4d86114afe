"""Arm control for the kitchen Franka: inverse kinematics on MuJoCo Jacobians, joint servoing.

`solve_ik` finds arm joint positions for a desired pose of the `end_effector` site (between
the fingertips) by damped least squares on `mj_jacSite`, on a scratch `MjData` so the live
simulation is untouched. The orientation can be matched fully, or only one axis of the hand
(for a vertical handle the fingers must be horizontal, but the hand may pitch freely), which
keeps the solutions natural and reachable. `joint_action` turns joint targets into the
environment's normalised joint-velocity action.

The environment's actions become position-servo targets relative to the current joint
positions, so gravity makes the arm settle short of every target by (gravity torque / servo
gain); left alone, that sag is a steady pose error of a few centimetres. `joint_action` adds
it back as a feed-forward term (`qfrc_bias / kp`), which only an expert that knows the model
can do; a learned policy sees the same kind of actions.
"""

from __future__ import annotations

import numpy as np

N_ARM = 7
SITE = "end_effector"
# The model's `end_effector` site sits at the base of the finger pads; the pads reach 5 cm
# further out along the hand's z axis. Poses here are of the point between the middle of
# the pads (the "tool point"), where a handle is held or a switch is pushed.
TOOL = 0.03
# Joint travel (rad) per control step at a full action, measured in this model: the servos'
# force limits and joint damping, not the action scale, cap the speed. IK spreads motion by it.
STEP_SPEED = np.array([0.067, 0.056, 0.083, 0.072, 0.086, 0.088, 0.091])


# Relative torque limits of the arm's servos (87 Nm shoulder and elbow, 12 Nm wrist).
STRENGTH = np.array([1.0, 1.0, 1.0, 1.0, 0.14, 0.14, 0.14])


def travel_steps(q_from: np.ndarray, q_to: np.ndarray) -> float:
    """Control steps the slowest joint needs to go from `q_from` to `q_to` (both (7,))."""
    return float(np.max(np.abs(q_to - q_from) / STEP_SPEED))


AXES = {"x": 0, "y": 1, "z": 2}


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


def orientation_error(r_des: np.ndarray, r_cur: np.ndarray, align: str | None) -> np.ndarray:
    """(3,) rotation vector toward `r_des`: the full rotation (`align` None) or only the one
    that brings hand axis `align` ('x', 'y' or 'z') onto the same axis of `r_des`."""
    if align is None:
        return rotation_error(r_des, r_cur)
    k = AXES[align]
    cur, des = r_cur[:, k], r_des[:, k]
    cross = np.cross(cur, des)
    sin = np.linalg.norm(cross)
    if sin < 1e-9:
        return np.zeros(3)
    return cross / sin * np.arctan2(sin, float(cur @ des))


def site_pose(model, data, site: str = SITE) -> tuple[np.ndarray, np.ndarray]:
    """(3,) position and (3, 3) orientation of a site in the world frame."""
    s = data.site(site)
    return s.xpos.copy(), s.xmat.reshape(3, 3).copy()


def tool_pose(model, data) -> tuple[np.ndarray, np.ndarray]:
    """(3,) tool point (mid finger pads) and (3, 3) hand orientation, world frame."""
    pos, rot = site_pose(model, data)
    return pos + TOOL * rot[:, 2], rot


def solve_ik(
    model,
    scratch,
    q_start: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    *,
    align: str | None = None,
    iters: int = 60,
    rot_weight: float = 0.3,
    damping: float = 0.03,
    step_cap: float = 0.3,
    posture: np.ndarray | None = None,
    null_gain: float = 0.05,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Arm joint positions that put the tool point and hand at (pos, rot), by damped least squares.

    Args:
        scratch: an MjData of the same model (its object joints should match the scene).
        q_start: (7,) first guess.
        pos, rot: desired site position (3,) and orientation (3, 3).
        align: match the full orientation (None) or only one hand axis ('x', 'y', 'z').
        rot_weight: metres per radian when position and orientation errors are traded.
        posture: (7,) the null space pulls toward it (default `q_start`), so the solution stays
            a natural configuration near the start instead of a twisted one.
        weights: (7,) how freely each joint moves (default: by speed, for the fastest motion;
            `STRENGTH` when pushing or pulling, so the strong shoulder and elbow do the work
            instead of the weak wrist).

    Returns:
        (7,) joint positions (within limits) and the remaining position error in metres.
    """
    import mujoco

    lo, hi = model.jnt_range[:N_ARM, 0], model.jnt_range[:N_ARM, 1]
    q = np.clip(np.asarray(q_start, dtype=np.float64).copy(), lo, hi)
    ref = q.copy() if posture is None else np.asarray(posture, dtype=np.float64)
    w = (
        (STEP_SPEED / STEP_SPEED.max()) ** 2
        if weights is None
        else np.asarray(weights, dtype=np.float64)
    )
    sid = model.site(SITE).id
    bid = model.site(SITE).bodyid[0]
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    err = np.inf
    for k in range(iters):
        scratch.qpos[:N_ARM] = q
        mujoco.mj_kinematics(model, scratch)
        mujoco.mj_comPos(model, scratch)
        cur_rot = scratch.site_xmat[sid].reshape(3, 3)
        tool = scratch.site_xpos[sid] + TOOL * cur_rot[:, 2]
        e_pos = pos - tool
        e_rot = orientation_error(rot, cur_rot, align)
        err = float(np.linalg.norm(e_pos))
        if err < 1e-3 and np.linalg.norm(e_rot) < 1e-2:
            break
        mujoco.mj_jac(model, scratch, jacp, jacr, tool, bid)
        jac = np.vstack([jacp[:, :N_ARM], rot_weight * jacr[:, :N_ARM]])  # (6, 7)
        twist = np.concatenate([e_pos, rot_weight * e_rot])  # (6,)
        # Weighted damped pseudo-inverse: minimises sum(dq^2 / w).
        wjt = w[:, None] * jac.T  # (7, 6)
        pinv = wjt @ np.linalg.inv(jac @ wjt + damping**2 * np.eye(6))  # (7, 6)
        # The posture pull leaks into the task through the damping; the last quarter of the
        # iterations go without it, so the pose error converges.
        pull = null_gain if k < 0.75 * iters else 0.0
        dq = pinv @ twist + (np.eye(N_ARM) - pinv @ jac) @ (pull * (ref - q))
        peak = np.max(np.abs(dq))
        if peak > step_cap:
            dq *= step_cap / peak
        q = np.clip(q + dq, lo, hi)
    return q, err


def solve_ik_restarts(
    model,
    scratch,
    q_start: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    rng: np.random.Generator,
    *,
    align: str | None = None,
    restarts: int = 24,
    tol: float = 0.005,
    iters: int = 150,
    then: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, float, float]:
    """`solve_ik` from `q_start` and from `restarts` perturbed starts (near `q_start` first,
    then anywhere in the joint ranges); returns the reachable solution with the best
    `motion_cost` (quick to reach along a joint-space line that keeps the hand near the
    straight path), else the closest miss. With `then` (a later pose, e.g. the hand at the
    end of a knob's turn) the cost also counts the steps from the solution to that pose, so a
    solution with a wrist joint already near its limit is not picked.

    Returns:
        (7,) joint positions, the remaining position error (m) and the solution's cost (steps;
        inf for a miss)."""
    lo, hi = model.jnt_range[:N_ARM, 0], model.jnt_range[:N_ARM, 1]
    best_q, best_err = solve_ik(model, scratch, q_start, pos, rot, align=align, iters=iters)
    found = [best_q] if best_err <= tol else []
    for k in range(restarts):
        if k < restarts // 2:
            q0 = np.clip(q_start + rng.normal(0.0, 0.4, N_ARM), lo, hi)
        else:
            q0 = rng.uniform(lo, hi)
        q, err = solve_ik(model, scratch, q0, pos, rot, align=align, iters=iters, posture=q_start)
        if err <= tol:
            found.append(q)
        elif not found and err < best_err:
            best_q, best_err = q, err
    if not found:
        return best_q, best_err, np.inf

    def cost(c: np.ndarray) -> float:
        total = motion_cost(model, scratch, q_start, c)
        if then is not None:
            q_then, err = solve_ik(model, scratch, c, then[0], then[1], align=align, iters=iters)
            total += travel_steps(c, q_then) + (100.0 if err > tol else 0.0)
        return total

    costs = [cost(c) for c in found]
    k = int(np.argmin(costs))
    return found[k], 0.0, costs[k]


DETOUR_COST = 30.0  # control steps per metre the hand strays from the straight path


def motion_cost(model, scratch, q_from: np.ndarray, q_to: np.ndarray) -> float:
    """Steps to move the arm from `q_from` to `q_to` in joint space, plus a charge for how far
    the tool point strays from the straight line on the way (a wild swing hits furniture)."""
    import mujoco

    sid = model.site(SITE).id
    points = []
    for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
        scratch.qpos[:N_ARM] = q_from + frac * (q_to - q_from)
        mujoco.mj_kinematics(model, scratch)
        points.append(scratch.site_xpos[sid].copy())
    start, end = points[0], points[-1]
    line = end - start
    length = max(float(np.linalg.norm(line)), 1e-9)
    detour = 0.0
    for p in points[1:-1]:
        along = float((p - start) @ line) / length
        detour = max(detour, float(np.linalg.norm(p - start - along * line / length)))
    return travel_steps(q_from, q_to) + DETOUR_COST * detour


def joint_action(
    model,
    data,
    q_goal: np.ndarray,
    fingers: float,
    dt: float,
    action_scale: float,
    gain: float = 1.0,
    synchronized: bool = False,
) -> np.ndarray:
    """(9,) normalised action that drives the arm toward joint positions `q_goal` (7,) as fast
    as the servos allow (each joint clipped on its own), with gravity sag fed forward, and
    each finger toward opening `fingers` (m). `gain` > 1 asks for more than the remaining
    distance, since the servos only cover part of a commanded step within the step.
    `synchronized` slows the joints with less to go so that all arrive together: the arm then
    follows the straight joint-space line (whose hand path `motion_cost` checked) instead of
    swinging wide while the slowest joint catches up."""
    sag = data.qfrc_bias[:N_ARM] / model.actuator_gainprm[:N_ARM, 0]  # (7,) rad
    move = gain * (q_goal - data.qpos[:N_ARM])  # (7,) rad
    steps = float(np.max(np.abs(move) / STEP_SPEED))
    if synchronized and steps > 1.0:
        # A full action moves joint j by about STEP_SPEED[j] per step: give each its share.
        arm = move / (steps * STEP_SPEED) + sag / (action_scale * dt)
    else:
        arm = (move + sag) / (action_scale * dt)
    finger = (fingers - data.qpos[N_ARM : N_ARM + 2]) / (action_scale * dt)
    return np.clip(np.concatenate([arm, finger]), -1.0, 1.0)
