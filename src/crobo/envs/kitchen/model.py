"""The kitchen's MuJoCo model: gymnasium-robotics' file, plus R3M's two cameras, fast to render.

The model file ships inside the `gymnasium-robotics` wheel (1.4.2). It is read, never written:
`mujoco.MjSpec` parses it (includes, meshes and textures resolve relative to the installed
file), the cameras and render settings are changed on the in-memory spec, and the spec is
compiled. So nothing is copied, cached or modified on disk.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crobo.envs.gl import load_mujoco
from crobo.errors import ConfigError

MODEL_RELPATH = "envs/assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml"


@dataclass(frozen=True)
class CameraSpec:
    """A camera placed at `pos` (world frame) that keeps `target` (a body) in view."""

    pos: tuple[float, float, float]
    target: str


# R3M's evaluation cameras (its kitchen model's `left_cap2` / `right_cap2`).
CAMERAS: dict[str, CameraSpec] = {
    "left_cap2": CameraSpec((-1.4, -1.0, 1.8), "knob 1"),
    "right_cap2": CameraSpec((1.3, -0.7, 3.4), "microwave"),
}


def model_path() -> Path:
    """Where the installed gymnasium-robotics keeps the kitchen model file."""
    try:
        import gymnasium_robotics
    except ModuleNotFoundError as err:
        raise ConfigError(
            "Franka Kitchen needs gymnasium-robotics 1.4.2 (its wheel ships the model): "
            "pip install 'crobo[sim]'"
        ) from err
    path = Path(gymnasium_robotics.__file__).parent / MODEL_RELPATH
    if not path.is_file():
        raise ConfigError(
            f"the kitchen model is missing from the gymnasium-robotics install: {path}. "
            "Reinstall gymnasium-robotics==1.4.2."
        )
    return path


def check_camera(name: str) -> str:
    """`name` if it is a known camera; otherwise ConfigError listing the valid ones."""
    if name not in CAMERAS:
        raise ConfigError(f"unknown kitchen camera '{name}'. Valid cameras: {', '.join(CAMERAS)}")
    return name


@functools.lru_cache(maxsize=1)
def _compiled():
    mujoco = load_mujoco()

    spec = mujoco.MjSpec.from_file(str(model_path()))
    for name, cam in CAMERAS.items():
        spec.worldbody.add_camera(
            name=name,
            pos=list(cam.pos),
            mode=mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY,
            targetbody=cam.target,
        )
    # Shadow maps and 8x multisampling make the stock scene render at ~2 frames/s on a CPU;
    # reflections are switched off in the renderer (see KitchenEnv.render).
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    return spec.compile()


def build_model():
    """A fresh `mujoco.MjModel` of the kitchen with the R3M cameras (each env owns its copy,
    because resets move the desk body inside the model)."""
    return copy.deepcopy(_compiled())


def joint_ranges(model, names: tuple[str, ...]) -> np.ndarray:
    """(len(names), 2) lower/upper limits of the named joints."""
    return np.array([model.joint(n).range for n in names], dtype=np.float64)
