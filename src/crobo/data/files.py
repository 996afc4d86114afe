"""Files on disk: finding them and reading still images (shared by the sources and analyses)."""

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
