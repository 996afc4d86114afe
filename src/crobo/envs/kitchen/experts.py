"""Scripted experts for the five kitchen tasks: reach the handle, then move it with the object.

Each task has a few candidate `Plan`s (data, no per-task code): a hand orientation, where the
middle of the finger pads goes relative to the object's interaction site, from where the hand
comes in, whether the fingers close on a handle, and how the hand follows the object. The
expert runs the same phases for every plan:

1. approach: a synchronised joint-space move to an IK solution in front of the contact point
   (`control.solve_ik_restarts`: damped least squares on MuJoCo Jacobians, many starts, the
   solution reached soonest without the hand swinging wide; with `flip`, also for the hand
   rolled half a turn, which holds the same way);
2. insert: to the contact point (beside the knob bar, the switch lever or the sliding door's
   handle; around a door handle);
3. grip: close the fingers (door handles only);
4. follow: every step, IK to the pose the contact point would have a little further along
   the object's own motion (rotated about the hinge axis through its anchor, or shifted along
   the slide), so the hand pushes, drags or (the knob: the wrist turning the hand about the
   knob's axis) turns the object and then holds it at the goal.

Joint targets become the environment's normalised joint-velocity actions in
`control.joint_action` (with the servos' gravity sag fed forward). By default the expert
rehearses the task's plans in a private copy of the episode and acts with the first one that
succeeds there (see `ScriptedExpert`).

Success under the reset randomisation (robot joint noise + desk shift), rehearsed expert,
`MUJOCO_GL=egl PYTHONPATH=src python benchmarks/kitchen_env.py --episodes 50`, measured
2026-12-13 23:22-23:34 UTC on the shared 2-core machine (load average 2.7-3.0):

    seeds 0-19:  knob1_on 20/20  light_on 19/20  sdoor_open 20/20  micro_open 16/20  ldoor_open 0/20
    seeds 0-49:  knob1_on 50/50  light_on 45/50  sdoor_open 46/50  micro_open 33/50  ldoor_open 0/50

(the microwave's plans were chosen on seeds 0-19; on seeds 50-99 it solved 26/50). The
microwave and the left door miss the >= 90% target; docs/kitchen.md says what limits them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crobo.envs.kitchen.control import (
    N_ARM,
    STRENGTH,
    joint_action,
    site_pose,
    solve_ik,
    solve_ik_restarts,
    tool_pose,
)
from crobo.envs.kitchen.env import ACTION_SCALE, KitchenEnv

OPEN = 0.04  # finger opening (m each) with the fingers apart
CLOSED = 0.0
GRIP_STEPS = 3  # control steps the fingers get to close on a handle
APPROACH_TOL = 0.12  # rad: the approach hands over to the insert this close to the pre-contact pose
INSERT_TOL = 0.012  # m: the insert is done this close to the contact point

# Hand frame columns (x, y, z) of the end-effector site: z points out of the fingers, the
# fingers open along y. FACING_WALL points the hand at the kitchen (+y), fingers along world x.
FACING_WALL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
HALF_TURN = np.diag([-1.0, -1.0, 1.0])  # hand frame rolled half a turn about its pointing axis


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` about unit `axis` (Rodrigues)."""
    a = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def hand(yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """(3, 3) hand orientation: FACING_WALL turned by `yaw` about the vertical, then tipped
    about the finger axis by `pitch` (negative: pointing down), then rolled by `roll` about
    its own pointing axis (positive: clockwise as seen from behind the hand). The Franka
    reaches the kitchen's handles far more easily pointing down ~35 deg than level."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ FACING_WALL
    rot = _axis_rotation(rot[:, 1], pitch) @ rot
    return _axis_rotation(rot[:, 2], roll) @ rot


@dataclass(frozen=True)
class Plan:
    """How the expert does one task.

    Args:
        rot: (3, 3) gripper orientation at contact, world frame; None keeps the start
            orientation (for pushes, where it does not matter and turning costs time).
        contact: fingertip point relative to the interaction site (world frame, metres).
        approach: the hand comes in along its pointing axis from this far back (m).
        fingers_in: finger opening while approaching and inserting.
        grasp: close the fingers on the handle before moving it.
        lead: how far ahead of the object joint to command (rad or m, signed toward the goal).
        stop: joint value the command never goes beyond.
        turn_hand: while following a hinge, turn the hand with the object (a grasped
            handle) or keep its orientation and only move the contact point along the arc
            (a push; much faster than turning the wrist).
        squeeze: while following a hinge, aim this far (m) toward the hinge axis. A handle
            pulled along its arc slides out of the fingers, which only hold it by friction;
            pressing it sideways against a finger (the hinge takes the force) adds grip.
        depth: move the contact this far further along the hand's pointing axis (m), e.g.
            to hold a handle deep between the finger pads.
        push: for a hinge, instead of leading along the arc (whose chord cuts inside a short
            lever and slips over its end), aim this far (m) ahead of the contact point where it
            is now, along the arc's tangent.
        come_from: approach from this world direction instead of along the hand's axis, e.g.
            sideways, so the end of the approach already sweeps the lever along.
        strong: while following, move the arm with its strong shoulder and elbow joints
            rather than its fast wrist (pushing against a heavily damped knob).
        flip: also try the hand rolled half a turn about its pointing axis (the same hold,
            the fingers swapped) and use whichever the arm reaches sooner.
        gain: while following, the joints are asked for `gain` x the remaining distance per
            step (the servos cover only part of it); lower for a handle held by friction.
        full_speed: while following, move all joints together along the line to the IK
            target, scaled to the servos' full speed: with a near target (short lead) the
            IK's solution stays on one branch where a far target makes it jump.
    """

    rot: np.ndarray | None
    contact: tuple[float, float, float]
    approach: float
    fingers_in: float
    grasp: bool
    lead: float
    stop: float
    turn_hand: bool = True
    squeeze: float = 0.0
    depth: float = 0.0
    push: float = 0.0
    come_from: tuple[float, float, float] | None = None
    strong: bool = False
    flip: bool = False
    gain: float = 3.0
    full_speed: bool = False


# Candidate plans per task, tried in order in a private rehearsal (see ScriptedExpert).
PLANS: dict[str, tuple[Plan, ...]] = {
    # The fingers, a little open, straddle the knob's bar with the hand pointing along the
    # knob's axis (tipped down a little); then the fast wrist joint turns the hand, and the bar
    # with it, a quarter turn (~0.15 rad per step, where a finger pushing one end of the bar
    # managed ~0.06). `roll` pre-turns the fingers toward the bar's sides; `flip` lets the arm
    # use whichever of the two equivalent rolls it reaches sooner.
    "knob1_on": (
        Plan(hand(0.0, -0.3), (0.0, 0.0, 0.0), 0.06, 0.03, False, -0.4, -1.57, flip=True),
        Plan(hand(0.0, -0.5, 0.4), (0.0, 0.0, 0.0), 0.06, 0.03, False, -0.4, -1.57, flip=True),
        Plan(hand(-0.3, -0.3, 0.4), (0.0, 0.0, 0.0), 0.06, 0.03, False, -0.4, -1.57, flip=True),
    ),
    # Closed fingers beside the switch lever near its pivot, on the side it swings away from.
    "light_on": (
        Plan(hand(0.0, 0.0), (0.05, 0.045, -0.005), 0.1, CLOSED, False, -0.8, -0.7),
        Plan(hand(0.0, -0.2), (0.055, 0.045, -0.005), 0.1, CLOSED, False, -0.8, -0.7),
        Plan(hand(0.0, -0.2), (0.05, 0.045, 0.01), 0.1, CLOSED, False, -0.8, -0.7),
    ),
    # Closed fingers on the left of the sliding door's handle, pushing it right.
    "sdoor_open": (
        Plan(hand(0.0, -0.3), (-0.05, 0.0, 0.0), 0.1, CLOSED, False, 0.1, 0.44),
        Plan(hand(0.0, -0.5), (-0.05, 0.0, 0.0), 0.1, CLOSED, False, 0.15, 0.44),
    ),
    # Fingers close around the lower half of the door handle and pull it along the door's arc,
    # the hand keeping its orientation (as for the microwave). The handle leaves the arm's
    # reach at about -0.85 rad, short of the -1.01 rad the solved band needs (docs/kitchen.md).
    "ldoor_open": (
        Plan(
            hand(0.0, 0.0),
            (0.0, 0.0, -0.1),
            0.06,
            OPEN,
            True,
            -1.0,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=1.0,
        ),
        Plan(
            hand(0.0, 0.4),
            (0.0, 0.0, -0.09),
            0.08,
            OPEN,
            True,
            -0.8,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.025,
            gain=1.0,
        ),
    ),
    # Fingers close around the upper part of the handle (the arm gets there ~3 steps sooner
    # than to its middle); the hand keeps its orientation while it follows the door's arc, so
    # as the door turns the handle presses on a finger instead of sliding out. A far lead
    # pulls fast but on some desk shifts makes the arm's IK jump and lose the handle at
    # -0.2..-0.4 rad; the plans with a near target (moving all joints at full speed toward
    # it, or with a short lead) keep it there. The handle is held by friction only (its
    # collision shape is ~1 cm proud of the door), so the rest is plan variety.
    "micro_open": (
        Plan(
            hand(0.1, -0.3),
            (0.0, 0.0, 0.05),
            0.05,
            OPEN,
            True,
            -0.8,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=1.0,
        ),
        Plan(
            hand(0.2, -0.3),
            (0.0, 0.0, 0.05),
            0.05,
            OPEN,
            True,
            -0.8,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=1.0,
        ),
        Plan(
            hand(0.1, -0.3),
            (0.0, 0.0, 0.0),
            0.05,
            OPEN,
            True,
            -0.8,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.015,
            gain=1.0,
        ),
        Plan(
            hand(0.1, -0.3),
            (0.0, 0.0, 0.05),
            0.05,
            OPEN,
            True,
            -0.25,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=10.0,
            full_speed=True,
        ),
        Plan(
            hand(0.1, -0.3),
            (0.0, 0.0, 0.05),
            0.05,
            OPEN,
            True,
            -0.15,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=10.0,
            full_speed=True,
        ),
        Plan(
            hand(0.1, -0.3),
            (0.0, 0.0, 0.05),
            0.05,
            OPEN,
            True,
            -0.4,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=2.0,
        ),
        Plan(
            hand(0.1, -0.3),
            (0.0, 0.0, 0.05),
            0.05,
            OPEN,
            True,
            -0.25,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=3.0,
        ),
        Plan(
            hand(0.1, -0.3),
            (0.0, 0.0, 0.05),
            0.03,
            OPEN,
            True,
            -0.6,
            -1.5,
            turn_hand=False,
            squeeze=0.03,
            depth=0.03,
            gain=1.5,
        ),
    ),
}


class ScriptedExpert:
    """Closed-loop scripted controller for a `KitchenEnv`; call `reset()` after each env reset.

    With `rehearse` (the default) the expert is an oracle that plans: at reset it runs each of
    the task's candidate plans in a private copy of the episode (same seed, so the same desk
    shift and joint noise) and then acts with the first that succeeds there (else the one
    that got the object closest to its goal). MuJoCo is deterministic, so the real episode
    repeats the rehearsed one.

    Args:
        env: the environment (its task selects the plans).
        plans: candidate plans (default: `PLANS[task]`).
        rehearse: rehearse the candidates; without it the first plan is always used.
    """

    def __init__(
        self, env: KitchenEnv, plans: tuple[Plan, ...] | None = None, rehearse: bool = True
    ) -> None:
        self.env = env
        self.plans = tuple(plans) if plans is not None else PLANS[env.task.name]
        self.rehearse = rehearse and len(self.plans) > 1
        self._private: KitchenEnv | None = None
        self.reset()

    def reset(self) -> None:
        """Choose a plan for the episode the env has just started, and prepare it."""
        self.plan = self._choose() if self.rehearse else self.plans[0]
        self._prepare(self.plan)

    def _choose(self) -> Plan:
        env = self.env
        if self._private is None:
            self._private = KitchenEnv(env.task, size=16)
        best, best_score = self.plans[0], -np.inf
        for plan in self.plans:
            self._private.reset(seed=env.episode_seed)
            trial = ScriptedExpert(self._private, (plan,), rehearse=False)
            for _ in range(self._private.horizon):
                self._private.step(trial.act())
            if self._private.success:
                return plan
            score = self._private.solved_steps - abs(self._private.task_progress() - env.task.goal)
            if score > best_score:
                best, best_score = plan, score
        return best

    def _prepare(self, plan: Plan) -> None:
        """Read the start state: contact pose, its pose in the object body's frame, posture."""
        env = self.env
        m, d = env.model, env.data
        self._joint = m.joint(env.task.joint)
        self._body = self._joint.bodyid[0]
        self._slide = int(self._joint.type[0]) == 2  # mjJNT_SLIDE
        body_pos, body_rot = d.xpos[self._body].copy(), d.xmat[self._body].reshape(3, 3).copy()
        _, start_rot = site_pose(m, d)
        rot = start_rot if plan.rot is None else plan.rot
        site_pos, _ = site_pose(m, d, env.task.site)
        self._contact = site_pos + np.asarray(plan.contact) + plan.depth * rot[:, 2]
        self._rel_pos = body_rot.T @ (self._contact - body_pos)  # contact in the body frame
        back = -rot[:, 2] if plan.come_from is None else np.asarray(plan.come_from, dtype=float)
        self._pre = self._contact + plan.approach * back / np.linalg.norm(back)
        if plan.squeeze and not self._slide:
            anchor, axis = d.xanchor[self._joint.id], d.xaxis[self._joint.id]
            radial = anchor - self._contact
            radial -= axis * float(radial @ axis)  # (3,) toward the hinge, across the axis
            self._rel_pos = self._rel_pos + plan.squeeze * body_rot.T @ (
                radial / np.linalg.norm(radial)
            )
        self._posture = d.qpos[:N_ARM].copy()
        self._scratch = env._mj.MjData(m)
        self._scratch.qpos[:] = d.qpos
        # The restarts are seeded by the episode, so an expert episode is a function of its seed.
        # The fingers are symmetric, so the hand rolled half a turn about its pointing axis
        # holds the same way; whichever roll the arm reaches sooner is used.
        best_cost = np.inf
        for roll in (rot, rot @ HALF_TURN) if plan.flip else (rot,):
            self._rot, self._rel_rot = roll, body_rot.T @ roll
            rng = np.random.default_rng(env.episode_seed)
            then = self._end_pose() if plan.turn_hand and not self._slide else None
            q, err, cost = solve_ik_restarts(
                m, self._scratch, self._posture, self._contact, roll, rng, then=then
            )
            if cost < best_cost or roll is rot:
                best_cost, chosen = cost, (roll, q, err)
        self._rot, self._q_contact, self.reach_error = chosen
        self._rel_rot = body_rot.T @ self._rot
        self._q_pre, _ = solve_ik(
            m,
            self._scratch,
            self._q_contact,
            self._pre,
            self._rot,
            iters=150,
            posture=self._q_contact,
        )
        self.phase = "approach"
        self._phase_steps = 0

    def _end_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact pose with the object joint at its goal (hand turned with the object)."""
        d = self.env.data
        axis, anchor = d.xaxis[self._joint.id], d.xanchor[self._joint.id]
        q = float(d.qpos[self._joint.qposadr[0]])
        turn = _axis_rotation(axis, self.env.task.goal - q)
        body_pos, body_rot = d.xpos[self._body], d.xmat[self._body].reshape(3, 3)
        body_rot = turn @ body_rot
        return anchor + turn @ (
            body_pos - anchor
        ) + body_rot @ self._rel_pos, body_rot @ self._rel_rot

    def _follow_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact pose if the object joint were `lead` further on (capped at `stop`)."""
        d, plan = self.env.data, self.plan
        q = float(d.qpos[self._joint.qposadr[0]])
        cmd = q + plan.lead
        cmd = min(cmd, plan.stop) if plan.lead > 0 else max(cmd, plan.stop)
        delta = cmd - q
        axis, anchor = d.xaxis[self._joint.id], d.xanchor[self._joint.id]
        body_pos, body_rot = d.xpos[self._body], d.xmat[self._body].reshape(3, 3)
        if self._slide:
            turn = np.eye(3)
            body_pos = body_pos + axis * delta
        else:
            turn = _axis_rotation(axis, delta)
            body_pos = anchor + turn @ (body_pos - anchor)
        body_rot = turn @ body_rot
        rot = body_rot @ self._rel_rot if plan.turn_hand else self._rot
        point = body_pos + body_rot @ self._rel_pos
        if plan.push and not self._slide and delta != 0.0:
            # The contact point's position now (delta undone), nudged along the arc's tangent.
            now = anchor + turn.T @ (point - anchor)
            tangent = np.cross(axis, now - anchor) * np.sign(delta)
            point = now + plan.push * tangent / np.linalg.norm(tangent)
        return point, rot

    def act(self) -> np.ndarray:
        """(9,) action for the current state; advances the phase machine."""
        env, plan = self.env, self.plan
        m, d = env.model, env.data
        q = d.qpos[:N_ARM]
        self._phase_steps += 1
        fingers = plan.fingers_in
        if self.phase == "approach":
            goal = self._q_pre
            if np.max(np.abs(q - goal)) < APPROACH_TOL or self._phase_steps > 25:
                self._next("insert")
        elif self.phase == "insert":
            goal = self._q_contact
            pos, _ = tool_pose(m, d)
            if np.linalg.norm(pos - self._contact) < INSERT_TOL or self._phase_steps > 8:
                self._next("grip" if plan.grasp else "follow")
        elif self.phase == "grip":
            goal = self._q_contact
            fingers = CLOSED
            if self._phase_steps >= GRIP_STEPS:
                self._next("follow")
        if self.phase == "follow":
            target, rot = self._follow_pose()
            self._scratch.qpos[:] = d.qpos
            goal, _ = solve_ik(
                m,
                self._scratch,
                q,
                target,
                rot,
                iters=20,
                posture=self._q_contact,
                weights=STRENGTH if plan.strong else None,
            )
            fingers = CLOSED if plan.grasp else plan.fingers_in
        gain = 2.0 if self.phase in ("approach", "insert") else plan.gain
        together = self.phase == "approach" or (self.phase == "follow" and plan.full_speed)
        return joint_action(
            m, d, goal, fingers, env.dt, ACTION_SCALE, gain=gain, synchronized=together
        )

    def _next(self, phase: str) -> None:
        self.phase = phase
        self._phase_steps = 0


def run_episode(env: KitchenEnv, seed: int, expert: ScriptedExpert | None = None) -> bool:
    """Reset `env` with `seed`, run the expert for the full horizon, return the success flag."""
    env.reset(seed=seed)
    if expert is None:
        expert = ScriptedExpert(env)  # its constructor prepares for this episode
    else:
        expert.reset()
    for _ in range(env.horizon):
        env.step(expert.act())
    return env.success
