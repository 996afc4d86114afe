"""MuJoCo, loaded with a headless GL back-end chosen when it is first needed.

mujoco and dm_control read MUJOCO_GL once, when they are first imported. crobo never sets it at
import time: the modules that simulate or render call `load_mujoco()` (or `use_headless_gl()`
before importing dm_control), which defaults it to EGL, the back-end that needs no display,
unless the user chose another (e.g. MUJOCO_GL=osmesa).
"""

from __future__ import annotations

import os
from types import ModuleType

from crobo.errors import CroboError

GL_HELP = (
    "Headless machines need EGL (libegl1, MUJOCO_GL=egl) or OSMesa "
    "(apt-get install libosmesa6, then MUJOCO_GL=osmesa)."
)


def use_headless_gl() -> None:
    """Default MUJOCO_GL to egl unless the user set it (before mujoco / dm_control are imported)."""
    os.environ.setdefault("MUJOCO_GL", "egl")


def load_mujoco() -> ModuleType:
    """The mujoco module, imported with the GL back-end chosen (CroboError if it cannot load)."""
    use_headless_gl()
    try:
        import mujoco
    except ModuleNotFoundError:
        raise  # the CLI answers with the extra to install
    except Exception as err:  # a GL back-end that cannot load fails inside mujoco's own import
        raise CroboError(
            f"MuJoCo cannot load its GL back-end MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
            f"({type(err).__name__}: {err}). {GL_HELP}"
        ) from err
    return mujoco
