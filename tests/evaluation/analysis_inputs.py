"""Small inputs shared by the analysis tests: a tiny crobo run folder, image and frame folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image


def write_tiny_run(root: Path, overrides: tuple[str, ...] = (), seed: int = 0) -> Path:
    """A crobo run folder with an untrained tiny model (32 px, 1-block decoder) at step 0."""
    from crobo.config import load_config, to_dict
    from crobo.models.pretrain import PretrainModel
    from crobo.runs import make_pretrain_checkpoint, save_atomic

    cfg = load_config("tiny_test", [f"run.out_dir={root}", *overrides])
    torch.manual_seed(seed)
    model = PretrainModel(cfg.model)
    save_atomic(
        make_pretrain_checkpoint(model.state_dict(), {}, 0, to_dict(cfg)),
        root / "checkpoints" / "last.pt",
    )
    return root


def write_images(
    root: Path, count: int = 3, size: tuple[int, int] = (48, 64), seed: int = 0
) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for i in range(count):
        small = rng.integers(0, 256, (size[0] // 8, size[1] // 8, 3), dtype=np.uint8)
        Image.fromarray(small.repeat(8, 0).repeat(8, 1)).save(root / f"img_{i}.png")
    return root
