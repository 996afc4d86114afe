"""Random per-sample masking with MAE's contract.

The noise comes from the caller (the data pipeline draws it per sample), so the masks of a
sample do not depend on batch composition, worker count, world size or resume point.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch


class Masking(NamedTuple):
    ids_keep: torch.Tensor  # (B, K) indices of visible patches, in shuffled order
    ids_restore: torch.Tensor  # (B, N) inverse permutation: position of each patch in the shuffle
    mask: torch.Tensor  # (B, N) float, 1 = removed, 0 = kept


def num_masked(num_patches: int, ratio: float) -> int:
    """Exactly floor(ratio * N) patches are removed (tolerant to float error, e.g. 0.7*10)."""
    if not 0.0 <= ratio < 1.0:
        raise ValueError(f"mask ratio must be in [0, 1), got {ratio}")
    return int(math.floor(num_patches * ratio + 1e-9))


def random_masking(noise: torch.Tensor, ratio: float) -> Masking:
    """noise (B, N) uniform -> which patches to keep: the K = N - floor(rN) with the smallest
    noise."""
    B, N = noise.shape
    K = N - num_masked(N, ratio)
    ids_shuffle = torch.argsort(noise, dim=1)  # (B, N) ascending: small noise is kept
    ids_restore = torch.argsort(ids_shuffle, dim=1)  # (B, N)
    ids_keep = ids_shuffle[:, :K]  # (B, K)
    mask = torch.ones(B, N, device=noise.device)
    mask[:, :K] = 0
    mask = torch.gather(mask, 1, ids_restore)  # (B, N) back in patch order
    return Masking(ids_keep, ids_restore, mask)
