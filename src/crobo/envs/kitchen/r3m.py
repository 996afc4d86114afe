"""What R3M's kitchen fixes beyond the model: start pose, action scale, limits, kettle joints.

R3M's evaluation branch installs mj_envs v0.0.5, whose `relay_kitchen/__init__.py` makes every
`kitchen_<task>-v3` a `KitchenFrankaRandomDesk` (`relay_kitchen/kitchen_multitask_v2.py`). The
numbers below are read from that release (github.com/vikashplus/robohive, tag v0.0.5; mj_envs
was later renamed RoboHive) and its `franka_sim` / `furniture_sim` submodules. The arm, its
servos and the furniture joints are the same as in gymnasium-robotics' kitchen; the start pose,
the action scale and the kettle's joints are not, so they are kept here as data.
"""

from __future__ import annotations

import numpy as np

# Model key 1 of `relay_kitchen/assets/franka_kitchen.xml` ("obtained from one of the RPL
# demonstrations"), which `KitchenBase._setup` makes the initial state: the 7 arm joints and
# the 2 fingers, open (0.04 m each), and their velocities at that instant.
START_QPOS = np.array(
    [0.101020992, -1.76349747, 1.88974607, -2.4766171, 0.325189114, 0.82909441, 1.62463629]
    + [0.039976038, 0.0399791002]
)
START_QVEL = np.array(
    [-0.0124094905, 0.000307730486, 0.0210558046, -0.0211170651, 0.0128676305]
    + [0.0264535546, -0.00749515183, -0.000134369839, 0.000250969693]
)

# `relay_kitchen/assets/franka_kitchen.config`: every actuator has vel_range (-4 pi/2, 4 pi/2),
# and `robot/robot.py` (act_mode "vel") maps a normalised action a to the velocity
# mid + a * half-range = 2 pi a (rad/s; m/s for the fingers), integrates it over one step from
# the joint's current position and clips the target to pos_range.
ACTION_SCALE = 4 * np.pi / 2
POS_RANGE = np.array(
    [
        [-2.9671, 2.9671],
        [-1.8326, 1.8326],
        [-2.9671, 2.9671],
        [-3.1416, 0.0],
        [-2.9671, 2.9671],
        [-1.66, 2.1817],
        [-2.9671, 2.9671],
        [0.0, 0.04],
        [0.0, 0.04],
    ]
)

# R3M's kettle is body `kettle0`, a child of the world (so it stays put when the desk moves),
# with six limited joints that `KitchenFrankaFixed.OBJ_JNT_NAMES` counts among the 15 object
# joints of the solved test: slides Tx (-1.25, 1.75), Ty (-1.5, 1.5), Tz (-0.1, 2.9) and hinges
# Rx, Ry, Rz (-3.14, 3.14). This model has a free joint instead; its pose is read as the same
# six coordinates (position, then intrinsic x-y-z angles) and judged with these ranges.
KETTLE_COORDS: tuple[str, ...] = ("kettle_x", "kettle_y", "kettle_z", "kettle_rx", "kettle_ry")
KETTLE_COORDS += ("kettle_rz",)
KETTLE_SPAN = np.array([3.0, 3.0, 3.0, 6.28, 6.28, 6.28])

# `KitchenFrankaRandomDesk.reset` redraws the desk shift `while ncon > 4` (the kettle's resting
# contacts are 4 in R3M's model).
MAX_START_CONTACTS = 4


def quat_to_xyz_angles(quat: np.ndarray) -> np.ndarray:
    """(3,) angles (a, b, c) with R = Rx(a) Ry(b) Rz(c) for a unit quaternion (w, x, y, z):
    the rotation three hinges about x, then y, then z of one body make (R3M's kettle)."""
    w, x, y, z = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
    # R[0, 2] = sin(b); R[1, 2] = -sin(a) cos(b); R[2, 2] = cos(a) cos(b);
    # R[0, 1] = -cos(b) sin(c); R[0, 0] = cos(b) cos(c).
    r02 = 2 * (x * z + w * y)
    r12 = 2 * (y * z - w * x)
    r22 = 1 - 2 * (x * x + y * y)
    r01 = 2 * (x * y - w * z)
    r00 = 1 - 2 * (y * y + z * z)
    return np.array(
        [np.arctan2(-r12, r22), np.arcsin(np.clip(r02, -1.0, 1.0)), np.arctan2(-r01, r00)]
    )
