"""Random per-sample masking with MAE's contract.

The noise comes from the caller (the data pipeline draws it per sample), so the masks of a
sample do not depend on batch composition, worker count, world size or resume point.

How many patches stay visible is a setting, because the family's sources count differently:
- `masked_floor`: exactly floor(r*N) patches are removed (the CroBo paper's text: 20 of 196
  visible at r = 0.9);
- `visible_int`: int(N * (1 - r)) patches are kept, the expression of MAE's `random_masking`
  (facebookresearch/mae `models_mae.py`), which the official CroBo code, RSP, ToBo and CropMAE
  reuse: 49 of 196 at 0.75,
  19 at 0.9, 9 at 0.95, 2 at 0.985. Its float rounding (196 * (1 - 0.9) = 19.59...) is part of
  the rule, so it is evaluated exactly as written there.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import torch

MaskCount = Literal["masked_floor", "visible_int"]
MASK_COUNTS: tuple[str, ...] = ("masked_floor", "visible_int")


class Masking(NamedTuple):
    ids_keep: torch.Tensor  # (B, K) indices of visible patches, in shuffled order
    ids_restore: torch.Tensor  # (B, N) inverse permutation: position of each patch in the shuffle
    mask: torch.Tensor  # (B, N) float, 1 = removed, 0 = kept


def num_masked(num_patches: int, ratio: float) -> int:
    """Exactly floor(ratio * N) patches are removed (tolerant to float error, e.g. 0.7*10)."""
    if not 0.0 <= ratio < 1.0:
        raise ValueError(f"mask ratio must be in [0, 1), got {ratio}")
    return int(math.floor(num_patches * ratio + 1e-9))


def num_visible(num_patches: int, ratio: float, rule: MaskCount = "visible_int") -> int:
    """K, the patches the encoder sees, under `rule` (see the module docstring)."""
    if rule == "masked_floor":
        return num_patches - num_masked(num_patches, ratio)
    if rule == "visible_int":
        if not 0.0 <= ratio < 1.0:
            raise ValueError(f"mask ratio must be in [0, 1), got {ratio}")
        return int(num_patches * (1 - ratio))
    raise ValueError(f"unknown mask count rule '{rule}'; valid: {', '.join(MASK_COUNTS)}")


def random_masking(noise: torch.Tensor, keep: int) -> Masking:
    """noise (B, N) uniform -> which patches to keep: the `keep` with the smallest noise."""
    B, N = noise.shape
    if not 0 < keep <= N:
        raise ValueError(f"cannot keep {keep} of {N} patches")
    ids_shuffle = torch.argsort(noise, dim=1)  # (B, N) ascending: small noise is kept
    ids_restore = torch.argsort(ids_shuffle, dim=1)  # (B, N)
    ids_keep = ids_shuffle[:, :keep]  # (B, K)
    mask = torch.ones(B, N, device=noise.device)
    mask[:, :keep] = 0
    mask = torch.gather(mask, 1, ids_restore)  # (B, N) back in patch order
    return Masking(ids_keep, ids_restore, mask)
