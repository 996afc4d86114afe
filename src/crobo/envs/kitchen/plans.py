"""The scripted expert's plans, as data: how to hold each task's object and how to move it.

A `Plan` says where the middle of the finger pads goes relative to the object's interaction
site, with which hand orientation, from where the hand comes in, whether the fingers close,
and how the hand follows the object (`crobo.envs.kitchen.experts.ScriptedExpert` runs them).
Each task has a few candidates, tried in order in a private rehearsal of the episode; most are
variants of one base plan (`dataclasses.replace`), so the table reads as "the base, and what
each variant changes".
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

OPEN = 0.04  # finger opening (m each) with the fingers apart
CLOSED = 0.0

# Hand frame columns (x, y, z) of the end-effector site: z points out of the fingers, the
# fingers open along y. FACING_WALL points the hand at the kitchen (+y), fingers along world x.
FACING_WALL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
HALF_TURN = np.diag([-1.0, -1.0, 1.0])  # hand frame rolled half a turn about its pointing axis


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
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
    rot = axis_rotation(rot[:, 1], pitch) @ rot
    return axis_rotation(rot[:, 2], roll) @ rot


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


# The fingers, a little open, straddle the knob's bar with the hand pointing along the knob's
# axis (tipped down a little); then the fast wrist joint turns the hand, and the bar with it, a
# quarter turn (~0.15 rad per step, where a finger pushing one end of the bar managed ~0.06).
# `roll` pre-turns the fingers toward the bar's sides; `flip` lets the arm use whichever of the
# two equivalent rolls it reaches sooner.
KNOB = Plan(
    rot=hand(0.0, -0.3),
    contact=(0.0, 0.0, 0.0),
    approach=0.06,
    fingers_in=0.03,
    grasp=False,
    lead=-0.4,
    stop=-1.57,
    flip=True,
)

# Closed fingers beside the switch lever near its pivot, on the side it swings away from.
LIGHT = Plan(
    rot=hand(0.0, 0.0),
    contact=(0.05, 0.045, -0.005),
    approach=0.1,
    fingers_in=CLOSED,
    grasp=False,
    lead=-0.8,
    stop=-0.7,
)

# Closed fingers on the left of the sliding door's handle, pushing it right.
SLIDE = Plan(
    rot=hand(0.0, -0.3),
    contact=(-0.05, 0.0, 0.0),
    approach=0.1,
    fingers_in=CLOSED,
    grasp=False,
    lead=0.1,
    stop=0.44,
)

# Fingers close around the lower half of the door handle and pull it along the door's arc,
# the hand keeping its orientation (as for the microwave). The handle leaves the arm's reach at
# about -0.85 rad, short of the -1.01 rad the solved band needs (docs/kitchen.md).
LEFT_DOOR = Plan(
    rot=hand(0.0, 0.0),
    contact=(0.0, 0.0, -0.1),
    approach=0.06,
    fingers_in=OPEN,
    grasp=True,
    lead=-1.0,
    stop=-1.5,
    turn_hand=False,
    squeeze=0.03,
    depth=0.03,
    gain=1.0,
)

# Fingers close around the upper part of the handle (the arm gets there ~3 steps sooner than to
# its middle); the hand keeps its orientation while it follows the door's arc, so as the door
# turns the handle presses on a finger instead of sliding out. A far lead pulls fast but on
# some desk shifts makes the arm's IK jump and lose the handle at -0.2..-0.4 rad; the variants
# with a near target (all joints at full speed toward it, or a short lead) keep it there. The
# handle is held by friction only (its collision shape is ~1 cm proud of the door), so the rest
# is plan variety.
MICROWAVE = Plan(
    rot=hand(0.1, -0.3),
    contact=(0.0, 0.0, 0.05),
    approach=0.05,
    fingers_in=OPEN,
    grasp=True,
    lead=-0.8,
    stop=-1.5,
    turn_hand=False,
    squeeze=0.03,
    depth=0.03,
    gain=1.0,
)

# Candidate plans per task, tried in order in a private rehearsal (see ScriptedExpert).
PLANS: dict[str, tuple[Plan, ...]] = {
    "knob1_on": (
        KNOB,
        replace(KNOB, rot=hand(0.0, -0.5, 0.4)),
        replace(KNOB, rot=hand(-0.3, -0.3, 0.4)),
    ),
    "light_on": (
        LIGHT,
        replace(LIGHT, rot=hand(0.0, -0.2), contact=(0.055, 0.045, -0.005)),
        replace(LIGHT, rot=hand(0.0, -0.2), contact=(0.05, 0.045, 0.01)),
    ),
    "sdoor_open": (SLIDE, replace(SLIDE, rot=hand(0.0, -0.5), lead=0.15)),
    "ldoor_open": (
        LEFT_DOOR,
        replace(
            LEFT_DOOR,
            rot=hand(0.0, 0.4),
            contact=(0.0, 0.0, -0.09),
            approach=0.08,
            lead=-0.8,
            depth=0.025,
        ),
    ),
    "micro_open": (
        MICROWAVE,
        replace(MICROWAVE, rot=hand(0.2, -0.3)),
        replace(MICROWAVE, contact=(0.0, 0.0, 0.0), depth=0.015),
        replace(MICROWAVE, lead=-0.25, gain=10.0, full_speed=True),
        replace(MICROWAVE, lead=-0.15, gain=10.0, full_speed=True),
        replace(MICROWAVE, lead=-0.4, gain=2.0),
        replace(MICROWAVE, lead=-0.25, gain=3.0),
        replace(MICROWAVE, approach=0.03, lead=-0.6, gain=1.5),
    ),
}
