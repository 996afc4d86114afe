"""MAE-style decoder with the source context and the cross-attention block as settings.

context:
  none     MAE: [target CLS ; restored target tokens], self-attention only.
  cls      CroBo / ToBo: [source CLS ; restored target tokens], self-attention only. The source
           [CLS] is the only path from the source view into the prediction (the bottleneck).
  patches  SiamMAE / CropMAE: [target CLS ; restored target tokens] attend to themselves and
           cross-attend to all source tokens ([CLS] and patches).

block (the decoder block where cross-attention layers exist), as each relative's code builds it:
  cross_self  RSP `models_rsp.py` / ToBo `models_tobo.py` CSABlock ("csm" path): pre-norm
              cross-attention with a LayerNorm on the source tokens, then self-attention, MLP.
  post_norm   CropMAE `models/components/DecoderBlock.py` (norm_first=False): cross-attention,
              MLP, self-attention, each followed by add & LayerNorm; dropout 0.1, FFN 2048 there.
  self_cross  crobo's first reading of SiamMAE: pre-norm self-attention, cross-attention to the
              un-normalised source tokens, MLP (kept so runs made with it still load).
Without source tokens (ToBo's bottleneck pass, "sm" path) a block skips its cross-attention, so
both of ToBo's passes share the self-attention and MLP weights, as in its code.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn as nn

from crobo.models.pos_embed import sincos_2d
from crobo.models.vit import Attention, Block, Mlp, init_weights

Context = Literal["none", "cls", "patches"]
CONTEXTS: tuple[str, ...] = ("none", "cls", "patches")
BlockKind = Literal["cross_self", "post_norm", "self_cross"]
BLOCKS: tuple[str, ...] = ("cross_self", "post_norm", "self_cross")


def _norm(dim: int) -> nn.LayerNorm:
    return nn.LayerNorm(dim, eps=1e-6)


class CrossSelfBlock(nn.Module):
    """x + cross(norm_q(x), norm_kv(src)); x + attn(norm1(x)); x + mlp(norm2(x))."""

    def __init__(self, dim: int, num_heads: int, hidden: int, dropout: float = 0.0):
        super().__init__()
        self.norm_q = _norm(dim)
        self.norm_kv = _norm(dim)
        self.cross_attn = Attention(dim, num_heads, cross=True, dropout=dropout)
        self.norm1 = _norm(dim)
        self.attn = Attention(dim, num_heads, dropout=dropout)
        self.norm2 = _norm(dim)
        self.mlp = Mlp(dim, hidden, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        if context is not None:
            x = x + self.drop(self.cross_attn(self.norm_q(x), self.norm_kv(context)))
        x = x + self.drop(self.attn(self.norm1(x)))
        return x + self.drop(self.mlp(self.norm2(x)))


class PostNormBlock(nn.Module):
    """x = norm_cross(x + cross(x, src)); x = norm_mlp(x + mlp(x)); x = norm_self(x + attn(x))."""

    def __init__(self, dim: int, num_heads: int, hidden: int, dropout: float = 0.0):
        super().__init__()
        self.cross_attn = Attention(dim, num_heads, cross=True, dropout=dropout)
        self.norm_cross = _norm(dim)
        self.mlp = Mlp(dim, hidden, dropout)
        self.norm_mlp = _norm(dim)
        self.attn = Attention(dim, num_heads, dropout=dropout)
        self.norm_self = _norm(dim)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        if context is not None:
            x = self.norm_cross(x + self.drop(self.cross_attn(x, context)))
        x = self.norm_mlp(x + self.drop(self.mlp(x)))
        return self.norm_self(x + self.drop(self.attn(x)))


class SelfCrossBlock(nn.Module):
    """x + attn(norm1(x)); x + cross(norm_cross(x), src); x + mlp(norm2(x))."""

    def __init__(self, dim: int, num_heads: int, hidden: int, dropout: float = 0.0):
        super().__init__()
        self.norm1 = _norm(dim)
        self.attn = Attention(dim, num_heads, dropout=dropout)
        self.norm_cross = _norm(dim)
        self.cross_attn = Attention(dim, num_heads, cross=True, dropout=dropout)
        self.norm2 = _norm(dim)
        self.mlp = Mlp(dim, hidden, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.drop(self.attn(self.norm1(x)))
        if context is not None:
            x = x + self.drop(self.cross_attn(self.norm_cross(x), context))
        return x + self.drop(self.mlp(self.norm2(x)))


CROSS_BLOCKS: dict[str, type[nn.Module]] = {
    "cross_self": CrossSelfBlock,
    "post_norm": PostNormBlock,
    "self_cross": SelfCrossBlock,
}


class Decoder(nn.Module):
    """Predicts the pixels of every target patch.

    Args:
        encoder_dim: width of the encoder tokens.
        grid: patches per side of the target view.
        patch_pixels: P = patch_size**2 * 3 outputs per patch.
        context: what of the source view reaches the decoder (see module docstring).
        cross_attention: build cross-attention layers even when `context` does not use them
            (ToBo's extra SiamMAE-style pass runs through the same blocks).
        dim, depth, num_heads: decoder transformer settings (MAE: 512, 8, 16).
        hidden: MLP width of a block (MAE: 4 x dim; CropMAE: 2048).
        block: the block kind where cross-attention layers exist (see module docstring).
        dropout: dropout on attention weights and sub-layer outputs (CropMAE: 0.1).
        source_positions: add the decoder's position table to the source tokens before the
            cross-attention (RSP, ToBo: yes; CropMAE: no).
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
        hidden: int = 2048,
        block: BlockKind = "cross_self",
        dropout: float = 0.0,
        source_positions: bool = True,
    ):
        super().__init__()
        if context not in CONTEXTS:
            raise ValueError(f"unknown decoder context '{context}'; valid: {', '.join(CONTEXTS)}")
        if block not in CROSS_BLOCKS:
            raise ValueError(f"unknown decoder block '{block}'; valid: {', '.join(BLOCKS)}")
        self.context = context
        self.grid = grid
        self.source_positions = source_positions
        self.decoder_embed = nn.Linear(encoder_dim, dim)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dim))
        # (1, 1+N, dim), row 0 (for [CLS]) is zero
        self.register_buffer("decoder_pos_embed", sincos_2d(dim, grid, grid)[None], persistent=True)
        self.has_cross = context == "patches" or cross_attention
        if self.has_cross:
            kind = CROSS_BLOCKS[block]
            self.decoder_blocks = nn.ModuleList(
                kind(dim, num_heads, hidden, dropout) for _ in range(depth)
            )
        else:
            self.decoder_blocks = nn.ModuleList(
                Block(dim, num_heads, hidden / dim) for _ in range(depth)
            )
        self.decoder_norm = nn.LayerNorm(dim, eps=1e-6)
        self.decoder_pred = nn.Linear(dim, patch_pixels)
        self.apply(init_weights)
        nn.init.normal_(self.mask_token, std=0.02)

    def restore(self, target_tokens: torch.Tensor, ids_restore: torch.Tensor) -> torch.Tensor:
        """Embedded visible target tokens (B, K, dim) -> the full sequence with mask tokens
        (B, N, dim), plus positions."""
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
            # (B, 1, dim): the source [CLS] only
            head = self.decoder_embed(source_tokens[:, :1]) + pos_cls
        else:
            head = tgt[:, :1] + pos_cls  # (B, 1, dim): the target's own [CLS]
            if context == "patches":
                if source_tokens is None:
                    raise ValueError("decoder context 'patches' needs the source tokens")
                kv = self.decoder_embed(source_tokens)  # (B, 1+N', dim), all source tokens
                if self.source_positions:
                    kv = kv + self.decoder_pos_embed
        x = torch.cat([head, restored], dim=1)  # (B, 1+N, dim)
        for blk in self.decoder_blocks:
            x = blk(x, kv) if self.has_cross else blk(x)
        x = self.decoder_pred(self.decoder_norm(x))  # (B, 1+N, P)
        return x[:, 1:]  # (B, N, P)
