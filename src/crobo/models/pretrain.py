"""The pre-training model: one Siamese ViT, a decoder, and the loss (the only place it lives).

    source (B,3,H,W) --encoder(all patches)--> (B,1+N,D) --[context]--\
    target (B,3,H,W) --mask--> encoder(K visible) --> (B,1+K,D) ------> decoder -> (B,N,P)
    loss = MSE on the masked target patches, against per-patch normalised pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

from crobo.models.decoder import BLOCKS, CONTEXTS, BlockKind, Context, Decoder
from crobo.models.masking import MASK_COUNTS, MaskCount, num_visible, random_masking
from crobo.models.vit import VIT_SIZES, VisionTransformer, ViTConfig


@dataclass(frozen=True)
class ModelConfig:
    """Args:
    size: encoder size (tiny / small / base / large).
    depth: encoder blocks when not the size's own (0 = the size's: 12, large 24).
    img_size, patch_size: view resolution and patch side.
    mask_ratio: share r of target patches removed.
    mask_count: how r becomes a count (crobo.models.masking): visible_int keeps int(N*(1-r))
        (MAE's code, reused by the official CroBo code, RSP, ToBo and CropMAE: 19 visible at
        0.9, 2 at 0.985); masked_floor removes exactly floor(r*N) (the CroBo paper's text: 20
        of 196 visible at 0.9; crobo's CroBo presets before checkpoint version 3).
    context: what of the source view reaches the decoder: none / cls / patches.
    aux_patches_loss: add a second decoder pass with cross-attention to all source tokens and
        sum its loss (ToBo's public code does this beside the bottleneck pass).
    norm_pix_loss: regress per-patch normalised pixels (MAE's norm_pix_loss).
    decoder_dim, decoder_depth, decoder_heads: decoder width, blocks and heads.
    decoder_block: the block where cross-attention layers exist: cross_self (RSP / ToBo),
        post_norm (CropMAE), self_cross (crobo's first reading of SiamMAE); see
        crobo.models.decoder.
    decoder_hidden: MLP width of a decoder block; 0 = mlp_ratio x decoder_dim (CropMAE: 2048).
    decoder_dropout: dropout in the decoder blocks (CropMAE: 0.1).
    source_positions: add positions to the source tokens the decoder cross-attends to
        (CropMAE: false).
    mlp_ratio: MLP width over token width, encoder (and decoder unless decoder_hidden is set).
    """

    size: str = "small"
    depth: int = 0
    img_size: int = 224
    patch_size: int = 16
    mask_ratio: float = 0.9
    mask_count: MaskCount = "visible_int"
    context: Context = "cls"
    aux_patches_loss: bool = False
    norm_pix_loss: bool = True
    decoder_dim: int = 512
    decoder_depth: int = 8
    decoder_heads: int = 16
    decoder_block: BlockKind = "cross_self"
    decoder_hidden: int = 0
    decoder_dropout: float = 0.0
    source_positions: bool = True
    mlp_ratio: float = 4.0

    def __post_init__(self) -> None:
        for key, value, valid in (
            ("context", self.context, CONTEXTS),
            ("mask_count", self.mask_count, MASK_COUNTS),
            ("decoder_block", self.decoder_block, BLOCKS),
        ):
            if value not in valid:
                raise ValueError(f"model.{key} '{value}' is not one of {', '.join(valid)}")
        if self.size not in VIT_SIZES:
            raise ValueError(f"model.size '{self.size}' is not one of {', '.join(VIT_SIZES)}")
        if self.depth < 0:
            raise ValueError(f"model.depth must be >= 0 (0 = the size's), got {self.depth}")
        if self.patch_size < 1 or self.img_size < 1 or self.img_size % self.patch_size:
            raise ValueError(
                f"model.img_size {self.img_size} must be a positive multiple of model.patch_size "
                f"{self.patch_size}"
            )
        if not 0.0 <= self.mask_ratio < 1.0:
            raise ValueError(f"model.mask_ratio must be in [0, 1), got {self.mask_ratio}")
        if self.num_visible < 1:
            raise ValueError(
                f"model.mask_ratio {self.mask_ratio} leaves no visible patch of "
                f"{self.vit.num_patches} with model.mask_count {self.mask_count}"
            )
        if self.aux_patches_loss and self.context == "none":
            raise ValueError("model.aux_patches_loss needs a source view (context cls or patches)")
        if self.decoder_hidden < 0 or not 0.0 <= self.decoder_dropout < 1.0:
            raise ValueError(
                "model.decoder_hidden must be >= 0 and model.decoder_dropout in [0, 1), got "
                f"{self.decoder_hidden} and {self.decoder_dropout}"
            )

    @property
    def num_visible(self) -> int:
        """K: target patches the encoder sees."""
        return num_visible(self.vit.num_patches, self.mask_ratio, self.mask_count)

    @property
    def decoder_mlp_width(self) -> int:
        return self.decoder_hidden or round(self.mlp_ratio * self.decoder_dim)

    @property
    def vit(self) -> ViTConfig:
        return ViTConfig(
            size=self.size,
            img_size=self.img_size,
            patch_size=self.patch_size,
            mlp_ratio=self.mlp_ratio,
            blocks=self.depth,
        )


def patchify(imgs: torch.Tensor, p: int) -> torch.Tensor:
    """(B, 3, H, W) -> (B, N, p*p*3), patches row-major, pixels (row, col, channel) inside a
    patch."""
    B, C, H, W = imgs.shape
    h, w = H // p, W // p
    x = imgs.reshape(B, C, h, p, w, p)
    x = torch.einsum("bchpwq->bhwpqc", x)  # (B, h, w, p, p, C)
    return x.reshape(B, h * w, p * p * C)


def unpatchify(x: torch.Tensor, p: int, h: int, w: int) -> torch.Tensor:
    """(B, N, p*p*3) -> (B, 3, h*p, w*p); the inverse of patchify."""
    B = x.shape[0]
    x = x.reshape(B, h, w, p, p, 3)
    x = torch.einsum("bhwpqc->bchpwq", x)  # (B, 3, h, p, w, p)
    return x.reshape(B, 3, h * p, w * p)


def patch_targets(imgs: torch.Tensor, p: int, norm_pix: bool) -> torch.Tensor:
    """Regression targets (B, N, P): per-patch mean and unbiased variance, eps 1e-6 (MAE)."""
    target = patchify(imgs, p)
    if norm_pix:
        mean = target.mean(dim=-1, keepdim=True)
        var = target.var(dim=-1, keepdim=True)
        target = (target - mean) / (var + 1.0e-6) ** 0.5
    return target


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over removed patches only. pred, target (B, N, P); mask (B, N), 1 =
    removed."""
    per_patch = ((pred.float() - target.float()) ** 2).mean(dim=-1)  # (B, N)
    return (per_patch * mask).sum() / mask.sum()


class PretrainModel(nn.Module):
    """Encoder + decoder + loss for every method of the family (the config picks the method)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        vit = cfg.vit
        self.encoder = VisionTransformer(vit)
        self.decoder = Decoder(
            encoder_dim=vit.embed_dim,
            grid=vit.grid,
            patch_pixels=cfg.patch_size**2 * 3,
            context=cfg.context,
            cross_attention=cfg.aux_patches_loss,
            dim=cfg.decoder_dim,
            depth=cfg.decoder_depth,
            num_heads=cfg.decoder_heads,
            hidden=cfg.decoder_mlp_width,
            block=cfg.decoder_block,
            dropout=cfg.decoder_dropout,
            source_positions=cfg.source_positions,
        )

    @property
    def uses_source(self) -> bool:
        return self.cfg.context != "none"

    def forward(
        self, source: torch.Tensor, target: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """source, target (B, 3, H, W) normalised images; noise (B, N) uniform per-sample mask
        noise.

        Returns (loss, pred (B, N, P), mask (B, N) with 1 = removed), like MAE, so figures reuse it.
        """
        m = random_masking(noise, self.cfg.num_visible)
        tgt_tokens = self.encoder.forward_features(target, m.ids_keep)  # (B, 1+K, D)
        src_tokens = (
            self.encoder.forward_features(source) if self.uses_source else None
        )  # (B, 1+N, D)
        pred = self.decoder(tgt_tokens, m.ids_restore, src_tokens)  # (B, N, P)
        targets = patch_targets(target, self.cfg.patch_size, self.cfg.norm_pix_loss)  # (B, N, P)
        loss = masked_mse(pred, targets, m.mask)
        if self.cfg.aux_patches_loss:
            aux = self.decoder(
                tgt_tokens, m.ids_restore, src_tokens, context="patches"
            )  # (B, N, P)
            loss = loss + masked_mse(aux, targets, m.mask)
        return loss, pred, m.mask
