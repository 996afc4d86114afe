"""Fixed 2-D sine-cosine position embeddings (MAE convention: a zero row for [CLS])."""

from __future__ import annotations

import torch


def _sincos_1d(dim: int, positions: torch.Tensor) -> torch.Tensor:
    """positions (M,) -> (M, dim): half sines, half cosines over geometric frequencies."""
    if dim % 2:
        raise ValueError(f"sine-cosine embedding needs an even width, got {dim}")
    omega = torch.arange(dim // 2, dtype=torch.float64) / (dim / 2.0)
    omega = 1.0 / 10000**omega  # (dim/2,)
    out = positions.double()[:, None] * omega[None, :]  # (M, dim/2)
    return torch.cat([out.sin(), out.cos()], dim=1)


def sincos_2d(dim: int, grid_h: int, grid_w: int, cls_token: bool = True) -> torch.Tensor:
    """(1 + grid_h*grid_w, dim) if cls_token else (grid_h*grid_w, dim), float32.

    Row-major over the patch grid (the order of patch_embed's flatten). The first half of the
    width encodes the column, the second half the row, as in MAE's reference tables.
    """
    if dim % 4:
        raise ValueError(f"2-D sine-cosine embedding needs a width divisible by 4, got {dim}")
    hh, ww = torch.meshgrid(torch.arange(grid_h), torch.arange(grid_w), indexing="ij")
    # MAE builds its grid as meshgrid(w, h) and encodes grid[0] (= w) first; keep that order
    # so tables match the relatives' checkpoints exactly.
    emb_w = _sincos_1d(dim // 2, ww.reshape(-1))  # (N, dim/2)
    emb_h = _sincos_1d(dim // 2, hh.reshape(-1))  # (N, dim/2)
    emb = torch.cat([emb_w, emb_h], dim=1).float()  # (N, dim)
    if cls_token:
        emb = torch.cat([torch.zeros(1, dim), emb], dim=0)  # (1+N, dim)
    return emb
