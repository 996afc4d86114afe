"""Scripted experts for the kitchen tasks: reach the handle, then move it with the object.

Each task has a few candidate plans (`crobo.envs.kitchen.plans`: data, no per-task code). The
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
succeeds there (see `ScriptedExpert`). Measured success rates are in docs/kitchen.md.
"""

from __future__ import annotations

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
from crobo.envs.kitchen.env import KitchenEnv
from crobo.envs.kitchen.plans import CLOSED, HALF_TURN, PLANS, Plan, axis_rotation
from crobo.envs.kitchen.r3m import ACTION_SCALE

GRIP_STEPS = 3  # control steps the fingers get to close on a handle
APPROACH_TOL = 0.12  # rad: the approach hands over to the insert this close to the pre-contact pose
INSERT_TOL = 0.012  # m: the insert is done this close to the contact point
# Phase time-outs: the approach hands over after this many steps even short of APPROACH_TOL
# (the slowest reach from the start pose takes ~27), the insert after this many short of
# INSERT_TOL (a handle the fingers cannot quite reach is then grasped where they are).
APPROACH_MAX_STEPS = 25
INSERT_MAX_STEPS = 8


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
        turn = axis_rotation(axis, self.env.task.goal - q)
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
            turn = axis_rotation(axis, delta)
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
            if np.max(np.abs(q - goal)) < APPROACH_TOL or self._phase_steps > APPROACH_MAX_STEPS:
                self._next("insert")
        elif self.phase == "insert":
            goal = self._q_contact
            pos, _ = tool_pose(m, d)
            if (
                np.linalg.norm(pos - self._contact) < INSERT_TOL
                or self._phase_steps > INSERT_MAX_STEPS
            ):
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
