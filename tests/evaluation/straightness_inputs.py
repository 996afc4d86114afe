"""Frame folders for the straightness and report tests: a brightness ramp over random blocks."""

from pathlib import Path

import numpy as np
from PIL import Image


def frames_folder(root: Path, n: int, seed: int) -> Path:
    root.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 150, (12, 16, 3)).astype(np.float32)
    for i in range(n):
        img = np.clip(base + 6 * i, 0, 255).astype(np.uint8).repeat(4, 0).repeat(4, 1)
        Image.fromarray(img).save(root / f"{i:05d}.png")
    return root
