"""The context gain: how much a pre-training run's decoder needs the source view it is given.

For each held-out view pair, the run's decoder reconstructs the masked target three times, with
the same visible patches and the same mask, from:
- the pair's own source tokens (for CroBo / ToBo the decoder reads only their [CLS]);
- another clip's source tokens (pair i takes those of the next pair from a different clip);
- zeros.
The gain is loss(other) - loss(own), per pair in the loss's own units (masked-patch MSE); > 0
means the source [CLS] carries what the decoder uses to fill the hidden patches, ~0 that the
decoder ignores it. `blank_gain` is loss(zeros) - loss(own). Intervals: Student-t over clips
(each clip's pairs averaged first), because pairs of one clip are not independent.
"""

from __future__ import annotations

import numpy as np
import torch

from crobo.errors import CroboError
from crobo.evaluation.common import mean_ci
from crobo.models.masking import random_masking
from crobo.models.pretrain import PretrainModel, patch_targets


def per_sample_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B,) mean squared error over each sample's removed patches. pred, target (B, N, P)."""
    per_patch = ((pred.float() - target.float()) ** 2).mean(-1)  # (B, N)
    return (per_patch * mask).sum(1) / mask.sum(1)


def other_clip(clips: list[str]) -> np.ndarray:
    """For each pair i, the index of the nearest later pair (cyclically) from another clip."""
    n = len(clips)
    out = np.empty(n, np.int64)
    for i in range(n):
        j = next((k % n for k in range(i + 1, i + n) if clips[k % n] != clips[i]), None)
        if j is None:
            raise CroboError(
                "the context gain needs view pairs from at least two clips; give more videos"
            )
        out[i] = j
    return out


@torch.no_grad()
def losses(
    model: PretrainModel,
    source: torch.Tensor,
    target: torch.Tensor,
    noise: torch.Tensor,
    clips: list[str],
    batch: int = 64,
) -> dict[str, np.ndarray]:
    """Per-pair masked-patch losses {own, other, zeros} (n,) for normalised source and target
    views (n, 3, S, S) and mask noise (n, N)."""
    if not model.uses_source:
        raise CroboError("the run has no source view (context 'none'): there is no gain to measure")
    model.eval()
    swap = torch.from_numpy(other_clip(clips))
    src_tokens = torch.cat(
        [model.encoder.forward_features(s) for s in source.split(batch)]
    )  # (n, 1+N, D), all computed first so any pair can borrow any other's
    out: dict[str, list[torch.Tensor]] = {"own": [], "other": [], "zeros": []}
    for idx in torch.arange(len(source)).split(batch):
        m = random_masking(noise[idx], model.cfg.num_visible)
        tgt_tokens = model.encoder.forward_features(target[idx], m.ids_keep)  # (b, 1+K, D)
        goal = patch_targets(target[idx], model.cfg.patch_size, model.cfg.norm_pix_loss)
        own = src_tokens[idx]
        for key, ctx in (
            ("own", own),
            ("other", src_tokens[swap[idx]]),
            ("zeros", torch.zeros_like(own)),
        ):
            pred = model.decoder(tgt_tokens, m.ids_restore, ctx)  # (b, N, P)
            out[key].append(per_sample_mse(pred, goal, m.mask))
    return {k: torch.cat(v).numpy().astype(np.float64) for k, v in out.items()}


def _by_clip(values: np.ndarray, clips: list[str]) -> np.ndarray:
    names = sorted(set(clips))
    groups = np.array([names.index(c) for c in clips])
    return np.bincount(groups, weights=values) / np.bincount(groups)


def summarise(per_pair: dict[str, np.ndarray], clips: list[str]) -> dict:
    """Mean losses over pairs, and the two gains as the mean over clips of each clip's mean
    per-pair gain, with a 95% t-interval over clips."""
    res: dict = {f"loss_{k}": float(v.mean()) for k, v in per_pair.items()}
    for key, other in (("gain", "other"), ("blank_gain", "zeros")):
        ci = mean_ci(_by_clip(per_pair[other] - per_pair["own"], clips))
        res[key], half = ci.mean, ci.half_width
        res[f"{key}_ci95"] = [ci.mean - half, ci.mean + half] if ci.n > 1 else None
    res["pairs"], res["clips"] = len(clips), len(set(clips))
    res["unit"] = "masked-patch MSE in the loss's target space; gain = other clip - own source"
    return res
