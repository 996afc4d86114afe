"""MAE-style decoder with the source context as a setting.

context:
  none     MAE: [target CLS ; restored target tokens], self-attention only.
  cls      CroBo / ToBo: [source CLS ; restored target tokens], self-attention only. The source
           [CLS] is the only path from the source view into the prediction (the bottleneck).
  patches  SiamMAE / CropMAE: [target CLS ; restored target tokens] self-attend, then
           cross-attend to all source tokens ([CLS] and patches).
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn as nn

from crobo.models.pos_embed import sincos_2d
from crobo.models.vit import Attention, Block, Mlp, init_weights

Context = Literal["none", "cls", "patches"]
CONTEXTS: tuple[str, ...] = ("none", "cls", "patches")


class CrossBlock(nn.Module):
    """Self-attention, cross-attention to a context, MLP; pre-norm residuals (SiamMAE's decoder
    block)."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.norm_cross = nn.LayerNorm(dim, eps=1e-6)
        self.cross_attn = Attention(dim, num_heads, cross=True)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        if context is not None:
            x = x + self.cross_attn(self.norm_cross(x), context)
        return x + self.mlp(self.norm2(x))


class Decoder(nn.Module):
    """Predicts the pixels of every target patch.

    Args:
        encoder_dim: width of the encoder tokens.
        grid: patches per side of the target view.
        patch_pixels: P = patch_size**2 * 3 outputs per patch.
        context: what of the source view reaches the decoder (see module docstring).
        cross_attention: build cross-attention layers even when `context` does not use them
            (ToBo's extra SiamMAE-style pass runs through the same blocks).
        dim, depth, num_heads, mlp_ratio: decoder transformer settings (MAE: 512, 8, 16, 4).
    """

    def __init__(
        self,
        encoder_dim: int,
        grid: int,
        patch_pixels: int,
        context: Context = "cls",
        cross_attention: bool = False,
        dim: int = 512,
        depth: int = 8,
        num_heads: int = 16,
        mlp_ratio: float = 4.0,
    ):
        super().__init__()
        if context not in CONTEXTS:
            raise ValueError(f"unknown decoder context '{context}'; valid: {', '.join(CONTEXTS)}")
        self.context = context
        self.grid = grid
        self.decoder_embed = nn.Linear(encoder_dim, dim)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.register_buffer(
            "decoder_pos_embed", sincos_2d(dim, grid, grid)[None], persistent=True
        )  # (1, 1+N, dim)
        if context == "patches" or cross_attention:
            self.decoder_blocks = nn.ModuleList(
                CrossBlock(dim, num_heads, mlp_ratio) for _ in range(depth)
            )
        else:
            self.decoder_blocks = nn.ModuleList(
                Block(dim, num_heads, mlp_ratio) for _ in range(depth)
            )
        self.decoder_norm = nn.LayerNorm(dim, eps=1e-6)
        self.decoder_pred = nn.Linear(dim, patch_pixels)
        self.apply(init_weights)
        nn.init.normal_(self.mask_token, std=0.02)

    def restore(self, target_tokens: torch.Tensor, ids_restore: torch.Tensor) -> torch.Tensor:
        """Embedded visible target tokens (B, K, dim) -> full sequence with mask tokens (B, N, dim),
        + pos."""
        B, K, dim = target_tokens.shape
        N = ids_restore.shape[1]
        filler = self.mask_token.expand(B, N - K, dim)  # (B, N-K, dim)
        seq = torch.cat([target_tokens, filler], dim=1)  # (B, N, dim) in shuffled order
        idx = ids_restore.unsqueeze(-1).expand(-1, -1, dim)  # (B, N, dim)
        seq = torch.gather(seq, 1, idx)  # (B, N, dim) in patch order
        return seq + self.decoder_pos_embed[:, 1:]

    def forward(
        self,
        target_tokens: torch.Tensor,
        ids_restore: torch.Tensor,
        source_tokens: torch.Tensor | None = None,
        context: Context | None = None,
    ) -> torch.Tensor:
        """target_tokens (B, 1+K, De) [CLS first], ids_restore (B, N), source_tokens (B, 1+N', De)
        -> pred (B, N, P). `context` overrides the configured one (ToBo's second pass)."""
        context = context or self.context
        tgt = self.decoder_embed(target_tokens)  # (B, 1+K, dim)
        restored = self.restore(tgt[:, 1:], ids_restore)  # (B, N, dim)
        pos_cls = self.decoder_pos_embed[:, :1]  # (1, 1, dim), the zero row
        kv = None
        if context == "cls":
            if source_tokens is None:
                raise ValueError("decoder context 'cls' needs the source tokens")
            head = (
                self.decoder_embed(source_tokens[:, :1]) + pos_cls
            )  # (B, 1, dim): source [CLS] only
        else:
            head = tgt[:, :1] + pos_cls  # (B, 1, dim): the target's own [CLS]
            if context == "patches":
                if source_tokens is None:
                    raise ValueError("decoder context 'patches' needs the source tokens")
                src = self.decoder_embed(source_tokens)  # (B, 1+N', dim)
                kv = src + self.decoder_pos_embed  # all source tokens, with positions
        x = torch.cat([head, restored], dim=1)  # (B, 1+N, dim)
        for blk in self.decoder_blocks:
            x = blk(x, kv) if isinstance(blk, CrossBlock) else blk(x)
        x = self.decoder_pred(self.decoder_norm(x))  # (B, 1+N, P)
        return x[:, 1:]  # (B, N, P)
