"""A tiny frozen encoder with the crobo encoder contract, for tests (the real one is
crobo.load_encoder).

uint8 (B, H, W, 3) or (B, 3, H, W) -> (B, D) float32: average-pool to 4 x 4, then a fixed
random projection. It counts its forward calls so tests can check the feature cache.
"""

import numpy as np
import torch
from torch import nn


class StandInEncoder(nn.Module):
    def __init__(self, dim: int = 32, seed: int = 0) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.register_buffer("proj", torch.randn(48, dim, generator=g) / 48**0.5)
        self.embed_dim = dim
        self.name = f"standin-{dim}"
        self.cache_key = f"standin-{dim}-{seed}"
        self.calls = 0
        self.frames = 0
        self.eval().requires_grad_(False)

    def forward(self, images) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(images)) if not torch.is_tensor(images) else images
        if x.shape[-1] == 3:
            x = x.permute(0, 3, 1, 2)  # (B, H, W, 3) -> (B, 3, H, W)
        x = x.float() / 255.0
        pooled = nn.functional.adaptive_avg_pool2d(x, 4).flatten(1)  # (B, 48)
        self.calls += 1
        self.frames += len(x)
        return pooled @ self.proj  # (B, D)


def make() -> StandInEncoder:
    return StandInEncoder(32)


def make_wide() -> StandInEncoder:
    """Same cache_key as make() but 16-d: a colliding key, to test the size-mismatch error."""
    enc = StandInEncoder(16)
    enc.cache_key = "standin-32-0"
    return enc
