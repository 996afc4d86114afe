"""Files on disk: finding them, reading still images, and telling a dead writer's leftovers from a
live one's (shared by the sources, analyses and writers)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from crobo.data.video import BadClipError
from crobo.errors import DataError

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".webp")


def list_files(root: str | Path, extensions: tuple[str, ...]) -> list[Path]:
    """Files under ``root`` (recursive, sorted, hidden entries skipped) with these extensions."""
    found = []
    for folder, dirs, names in os.walk(root, followlinks=True):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        found += [
            Path(folder) / n
            for n in names
            if not n.startswith(".") and n.lower().endswith(extensions)
        ]
    return sorted(found)


def process_alive(pid: int) -> bool:
    """Whether a process with this id runs (another user's counts): whose temporaries to keep."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def is_image(path: str | Path) -> bool:
    return Path(path).suffix.lower() in IMAGE_EXTENSIONS


def need_dir(root: str | Path, what: str) -> Path:
    """`root` as a Path, or DataError when it is not a folder."""
    root = Path(root).expanduser()
    if not root.is_dir():
        raise DataError(f"{what} folder {root} does not exist or is not a folder; check data.path")
    return root


def load_rgb(path: str | Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB; BadClipError naming the file when it cannot be
    decoded."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGB"))
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError) as err:
        raise BadClipError(
            str(path), "unreadable_image", f"the image cannot be decoded: {err}"
        ) from err
