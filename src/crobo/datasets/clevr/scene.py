"""CLEVR-style scenes for MuJoCo: object sampling, the MJCF model and the camera geometry.

A scene is a handful of spheres, cubes and upright cylinders in CLEVR's eight colours and two
materials (matte rubber, shiny metal) on a gray floor, each pushed with a random velocity along the
floor. Invisible walls (geom group 3, never drawn) keep the objects on the part of the floor the
camera sees, so they bounce off them and off each other.

Camera conventions used by the labels (OpenCV style):
  camera frame: x right, y down, z forward (along the viewing direction);
  pixel (u, v): u grows to the right, v downwards, the top-left corner of the image is (0, 0),
  so pixel column j, row i covers [j, j + 1) x [i, i + 1) and its centre is (j + 0.5, i + 0.5);
  [u, v, 1]^T ~ K @ (R @ p_world + t), with world_to_camera = [[R, t], [0, 1]].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from crobo.envs.gl import load_mujoco

if TYPE_CHECKING:
    import mujoco

# CLEVR's palette (RGB 0-255) and sizes (sphere radius; a cube's half side is radius / sqrt(2),
# so its corner-to-corner extent matches the sphere; a cylinder's radius and half height are
# radius).
COLORS: dict[str, tuple[int, int, int]] = {
    "gray": (87, 87, 87),
    "red": (173, 35, 35),
    "blue": (42, 75, 215),
    "green": (29, 105, 20),
    "brown": (129, 74, 25),
    "purple": (129, 38, 192),
    "cyan": (41, 208, 208),
    "yellow": (255, 238, 51),
}
SHAPES: tuple[str, ...] = ("sphere", "cube", "cylinder")
MATERIALS: tuple[str, ...] = ("rubber", "metal")
SIZES: dict[str, float] = {"small": 0.35, "large": 0.7}

# The floor area objects move on: a trapezoid (counter-clockwise corners, x right, y away from the
# camera) that follows the camera's view of the floor, bounded by invisible walls, so every object
# stays in the picture. Its near edge is wide enough to fill the image, its far edge wider.
ARENA: tuple[tuple[float, float], ...] = ((-2.35, -3.9), (2.35, -3.9), (4.35, 3.0), (-4.35, 3.0))
SPAWN_MARGIN = 0.3  # extra distance from the walls at spawn
MIN_GAP = 0.25  # free space between two objects at spawn
SPEED_RANGE = (1.0, 2.8)  # initial speed along the floor, units/s
CAMERA_POSITION = (0.0, -9.0, 5.6)
CAMERA_LOOKAT = (0.0, 0.4, 0.0)
CAMERA_FOVY = 40.0  # vertical field of view, degrees
CAMERA_NAME = "cam"
PHYSICS_DT = 0.005  # target physics step; the real one divides a frame interval evenly
FRICTION = 0.03  # sliding friction: cubes and cylinders glide for a few seconds
# Contact time constant (s) and damping ratio of object-object and object-wall contacts: below
# critical damping (1) collisions bounce; at 0.15 and below some scenes blew up in trials.
BOUNCE_SOLREF = "0.02 0.3"


@dataclass(frozen=True)
class ObjectSpec:
    """One object as sampled: its attributes and initial state on the floor."""

    shape: str
    color: str
    material: str
    size: str
    xy: tuple[float, float]
    yaw: float  # rotation about the vertical axis, radians
    velocity: tuple[float, float]  # initial velocity along the floor, units/s

    @property
    def radius(self) -> float:
        return SIZES[self.size]

    @property
    def height(self) -> float:
        """Height of the object's centre above the floor when it stands on it."""
        return self.radius / math.sqrt(2) if self.shape == "cube" else self.radius


def sample_objects(
    rng: np.random.Generator, min_objects: int, max_objects: int
) -> list[ObjectSpec]:
    """Draw between min_objects and max_objects non-overlapping objects with random velocities
    (fewer only if 200 tries find no free place for the next one)."""
    count = int(rng.integers(min_objects, max_objects + 1))
    lo, hi = np.min(ARENA, axis=0), np.max(ARENA, axis=0)
    objects: list[ObjectSpec] = []
    while len(objects) < count:
        size = str(rng.choice(list(SIZES)))
        radius = SIZES[size]
        # Rejection sampling in the arena's bounding box; every shape's footprint fits in its
        # radius.
        for _ in range(200):
            xy = rng.uniform(lo, hi)
            if arena_distance(xy) < radius + SPAWN_MARGIN:
                continue
            if all(
                np.hypot(*(xy - np.asarray(o.xy))) > radius + o.radius + MIN_GAP for o in objects
            ):
                break
        else:
            break  # the floor is full: keep the objects placed so far
        angle = rng.uniform(0.0, 2 * math.pi)
        speed = rng.uniform(*SPEED_RANGE)
        objects.append(
            ObjectSpec(
                shape=str(rng.choice(SHAPES)),
                color=str(rng.choice(list(COLORS))),
                material=str(rng.choice(MATERIALS)),
                size=size,
                xy=(float(xy[0]), float(xy[1])),
                yaw=float(rng.uniform(0.0, 2 * math.pi)),
                velocity=(speed * math.cos(angle), speed * math.sin(angle)),
            )
        )
    return objects


def _edges() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each arena edge as (start, end, inward unit normal)."""
    corners = np.asarray(ARENA, dtype=float)
    edges = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        along = (b - a) / np.linalg.norm(b - a)
        edges.append((a, b, np.array([-along[1], along[0]])))  # left of a counter-clockwise edge
    return edges


def arena_distance(xy: np.ndarray) -> float:
    """Distance from a floor point to the nearest wall, negative outside the arena."""
    return float(min(np.dot(np.asarray(xy) - a, normal) for a, _, normal in _edges()))


def _walls_xml(thickness: float = 0.5, height: float = 1.5) -> str:
    """Invisible boxes just outside each arena edge; group 3 is never drawn."""
    walls = []
    for i, (a, b, normal) in enumerate(_edges()):
        centre = (a + b) / 2 - normal * thickness
        half_length = np.linalg.norm(b - a) / 2 + 2 * thickness
        yaw = math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))
        walls.append(
            f'<geom name="wall{i}" type="box" pos="{centre[0]:.4f} {centre[1]:.4f} {height:.2f}" '
            f'euler="0 0 {yaw:.4f}" size="{half_length:.4f} {thickness} {height:.2f}" '
            f'rgba="0 0 0 0" class="wall"/>'
        )
    return "\n    ".join(walls)


def _geom_xml(index: int, obj: ObjectSpec) -> str:
    r = obj.radius
    if obj.shape == "sphere":
        shape = f'type="sphere" size="{r:.4f}"'
    elif obj.shape == "cube":
        half = f"{r / math.sqrt(2):.4f}"
        shape = f'type="box" size="{half} {half} {half}"'
    else:
        shape = f'type="cylinder" size="{r:.4f} {r:.4f}"'
    # Metal is denser than rubber; mass only matters for who pushes whom in a collision.
    density = 2700 if obj.material == "metal" else 1100
    return (
        f'<geom name="obj{index}" {shape} material="{obj.material}_{obj.color}" '
        f'density="{density}" class="object"/>'
    )


def _materials_xml() -> str:
    lines = []
    for name, (r, g, b) in COLORS.items():
        rgb = f"{r / 255:.3f} {g / 255:.3f} {b / 255:.3f}"
        lines.append(
            f'<material name="rubber_{name}" rgba="{rgb} 1" specular="0.03" shininess="0.05"/>'
        )
        # Metal: darker diffuse colour and a bright highlight (lit by the back light on flat tops).
        # MuJoCo's `reflectance` showed no effect on these boxes in the offscreen renderer, so
        # the shine comes from specular light alone.
        dark = f"{0.6 * r / 255:.3f} {0.6 * g / 255:.3f} {0.6 * b / 255:.3f}"
        lines.append(
            f'<material name="metal_{name}" rgba="{dark} 1" specular="1" shininess="0.5"/>'
        )
    return "\n    ".join(lines)


def camera_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit right, up and backward axes of the camera in world coordinates (MuJoCo's x, y, z)."""
    pos, lookat = np.asarray(CAMERA_POSITION), np.asarray(CAMERA_LOOKAT)
    back = pos - lookat
    back /= np.linalg.norm(back)
    right = np.cross(np.array([0.0, 0.0, 1.0]), back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return right, up, back


def scene_xml(objects: list[ObjectSpec], timestep: float, shadow_size: int = 1024) -> str:
    """The MJCF model of one scene: floor, lights, camera, invisible walls and the objects."""
    right, up, _ = camera_axes()
    xyaxes = " ".join(f"{v:.6f}" for v in (*right, *up))
    cam_pos = " ".join(f"{v:.4f}" for v in CAMERA_POSITION)
    walls = _walls_xml()
    body_list = []
    for i, obj in enumerate(objects):
        quat = f"{math.cos(obj.yaw / 2):.6f} 0 0 {math.sin(obj.yaw / 2):.6f}"
        body_list.append(
            f'<body name="body{i}" pos="{obj.xy[0]:.4f} {obj.xy[1]:.4f} {obj.height + 1e-3:.4f}" '
            f'quat="{quat}">\n      <freejoint name="joint{i}"/>\n      {_geom_xml(i, obj)}\n    '
            "</body>"
        )
    bodies = "\n    ".join(body_list)
    return f"""<mujoco model="clevr">
  <option timestep="{timestep:.6f}" gravity="0 0 -9.81" integrator="implicitfast"/>
  <visual>
    <quality shadowsize="{shadow_size}" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25" specular="0.3 0.3 0.3"/>
    <!-- znear, zfar and shadowclip are multiples of the extent: clip planes at 0.1 and 50 units,
    and
         the directional light's shadow map spans +-7 units around it, just the arena, so its texels
         stay small (a 40 x 40 floor would otherwise set the extent to ~17 and the span to +-120).
         -->
    <map znear="0.01" zfar="5" shadowclip="0.7"/>
  </visual>
  <statistic extent="10" center="0 -0.45 0.5"/>
  <default>
    <!-- Low damping ratio in object and wall contacts makes collisions bounce instead of
         stopping dead; the floor's contact (its solmix dominates) stays well damped. -->
    <default class="object">
      <geom friction="{FRICTION} 0.005 0.0001" solref="{BOUNCE_SOLREF}" solmix="1" group="0"/>
    </default>
    <default class="wall">
      <geom friction="0 0 0" solref="{BOUNCE_SOLREF}" solmix="1" group="3"/>
    </default>
  </default>
  <asset>
    <material name="floor" rgba="0.52 0.52 0.52 1" specular="0.02" shininess="0.0"/>
    {_materials_xml()}
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="-5.4 -3.6 9" dir="0.6 0.35 -1" castshadow="true"
           diffuse="0.55 0.55 0.55" specular="0.9 0.9 0.9"/>
    <light name="fill" directional="true" pos="6 -3 6" dir="-0.7 0.2 -0.8" castshadow="false"
           diffuse="0.18 0.18 0.2" specular="0.1 0.1 0.1"/>
    <!-- From behind, mirrored about the floor's normal from the camera's view: flat metal tops
         and the tops of metal spheres catch its highlight. -->
    <light name="back" directional="true" pos="0 8 5" dir="0 -0.84 -0.53" castshadow="false"
           diffuse="0.12 0.12 0.12" specular="0.6 0.6 0.6"/>
    <camera name="{CAMERA_NAME}" pos="{cam_pos}" xyaxes="{xyaxes}" fovy="{CAMERA_FOVY}"/>
    <geom name="floor" type="plane" size="40 40 0.1" material="floor" friction="{FRICTION} 0.005
    0.0001"
          solmix="1000"/>
    {walls}
    {bodies}
  </worldbody>
</mujoco>
"""


def intrinsics(width: int, height: int, fovy_deg: float = CAMERA_FOVY) -> np.ndarray:
    """3x3 pinhole matrix K of MuJoCo's camera (square pixels, principal point at the image
    centre)."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def world_to_camera() -> np.ndarray:
    """4x4 extrinsics [[R, t], [0, 1]] mapping world points to the OpenCV camera frame."""
    right, up, back = camera_axes()
    rot = np.stack([right, -up, -back])  # rows: camera x (right), y (down), z (forward)
    world = np.eye(4)
    world[:3, :3] = rot
    world[:3, 3] = -rot @ np.asarray(CAMERA_POSITION)
    return world


def project(
    points: np.ndarray, K: np.ndarray, extrinsics: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (N, 2) and depths (N,) of world points (N, 3)."""
    cam = points @ extrinsics[:3, :3].T + extrinsics[:3, 3]  # (N, 3) in the camera frame
    depth = cam[:, 2]
    uv = (cam @ K.T)[:, :2] / depth[:, None]  # (N, 2)
    return uv, depth


def physics_substeps(fps: float) -> tuple[int, float]:
    """Physics steps per video frame and the timestep that makes them last exactly 1 / fps."""
    steps = max(1, math.ceil(1.0 / (fps * PHYSICS_DT)))
    return steps, 1.0 / (fps * steps)


def build_model(objects: list[ObjectSpec], fps: float, shadow_size: int = 1024) -> mujoco.MjModel:
    """Compile the scene; object i is body `body{i}` with geom `obj{i}`."""
    _, timestep = physics_substeps(fps)
    return load_mujoco().MjModel.from_xml_string(scene_xml(objects, timestep, shadow_size))


def set_initial_velocities(
    model: mujoco.MjModel, data: mujoco.MjData, objects: list[ObjectSpec]
) -> None:
    """Give each object's free joint its sampled velocity along the floor."""
    for i, obj in enumerate(objects):
        adr = model.jnt_dofadr[model.joint(f"joint{i}").id]
        data.qvel[adr : adr + 2] = obj.velocity
