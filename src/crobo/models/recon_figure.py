"""Reconstruction figures: reference view, masked target, reconstruction, ground truth.

Shared by the training loop's previews and `crobo eval recon`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from crobo.data.transforms import denormalize
from crobo.figures import pyplot, save_figure
from crobo.models.pretrain import patchify, unpatchify


def reconstruct(
    target: torch.Tensor, pred: torch.Tensor, mask: torch.Tensor, patch_size: int, norm_pix: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """target (B,3,H,W) normalised, pred (B,N,P), mask (B,N) -> (masked target, reconstruction),
    both
    (B,3,H,W) normalised. Predictions of normalised pixels are mapped back with each target patch's
    own mean and std; visible patches are pasted into the reconstruction, as MAE shows it."""
    p = patch_size
    h, w = target.shape[2] // p, target.shape[3] // p
    tgt = patchify(target, p)  # (B, N, P)
    pred = pred.float()
    if norm_pix:
        mean = tgt.mean(dim=-1, keepdim=True)
        std = (tgt.var(dim=-1, keepdim=True) + 1e-6) ** 0.5
        pred = pred * std + mean
    m = mask.unsqueeze(-1)  # (B, N, 1)
    gray = torch.zeros_like(tgt)  # normalised 0 = the ImageNet mean colour
    masked = unpatchify(tgt * (1 - m) + gray * m, p, h, w)
    recon = unpatchify(tgt * (1 - m) + pred * m, p, h, w)
    return masked, recon


def masked_patch_error(
    target: torch.Tensor, pred: torch.Tensor, mask: torch.Tensor, patch_size: int, norm_pix: bool
) -> torch.Tensor:
    """Per-sample MSE on removed patches (B,), in the loss's own target space."""
    tgt = patchify(target, patch_size)
    if norm_pix:
        tgt = (tgt - tgt.mean(-1, keepdim=True)) / (tgt.var(-1, keepdim=True) + 1e-6) ** 0.5
    per_patch = ((pred.float() - tgt) ** 2).mean(-1)  # (B, N)
    return (per_patch * mask).sum(1) / mask.sum(1)


def save_reconstruction_figure(
    source: torch.Tensor,
    target: torch.Tensor,
    pred: torch.Tensor,
    mask: torch.Tensor,
    patch_size: int,
    norm_pix: bool,
    path: str | Path,
    title: str = "",
    errors: list[float] | None = None,
) -> Path:
    """One row per sample: reference | masked target | reconstruction | ground truth. PNG at
    `path`."""
    plt = pyplot()
    masked, recon = reconstruct(target, pred, mask, patch_size, norm_pix)
    cols = [denormalize(source), denormalize(masked), denormalize(recon), denormalize(target)]
    names = [
        "reference view",
        f"target, {int(mask[0].sum())}/{mask.shape[1]} masked",
        "reconstruction",
        "ground truth",
    ]
    if norm_pix:  # the model predicts normalised patches; their mean and std come from the truth
        title = (
            title + "\n" if title else ""
        ) + "reconstruction shown with each patch's true mean/std (norm_pix_loss)"
    B = source.shape[0]
    # constrained layout keeps the title above the column names (tight_layout let them overlap)
    fig, axes = plt.subplots(B, 4, figsize=(8, 2.1 * B + 0.4), squeeze=False, layout="constrained")
    for i in range(B):
        for j in range(4):
            ax = axes[i][j]
            ax.imshow(np.asarray(cols[j][i].cpu()))
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(names[j], fontsize=8)
        if errors is not None:
            axes[i][2].set_xlabel(f"masked MSE {errors[i]:.3f}", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    return save_figure(fig, path)
