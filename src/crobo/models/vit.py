"""Vision Transformer in plain torch, parameter names in timm's `VisionTransformer` layout.

Keys: patch_embed.proj.{weight,bias}, cls_token, pos_embed, blocks.N.{norm1, attn.qkv,
attn.proj, norm2, mlp.fc1, mlp.fc2}.{weight,bias}, norm.{weight,bias}. The position embedding
is a fixed sine-cosine table (a buffer, saved in the state dict under `pos_embed`), recomputed
for any image size divisible by the patch size.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from crobo.models.pos_embed import sincos_2d

# name -> (embed_dim, depth, num_heads)
VIT_SIZES: dict[str, tuple[int, int, int]] = {
    "tiny": (192, 12, 3),
    "small": (384, 12, 6),
    "base": (768, 12, 12),
    "large": (1024, 24, 16),
}


@dataclass(frozen=True)
class ViTConfig:
    """Args:
    size: one of VIT_SIZES (sets width, depth and heads).
    img_size: training resolution (the default position table); any multiple of patch_size works.
    patch_size: side of a square patch in pixels.
    mlp_ratio: hidden width of the MLP over the token width.
    """

    size: str = "small"
    img_size: int = 224
    patch_size: int = 16
    mlp_ratio: float = 4.0

    def __post_init__(self) -> None:
        if self.size not in VIT_SIZES:
            raise ValueError(f"unknown ViT size '{self.size}'; valid: {', '.join(VIT_SIZES)}")
        if self.img_size % self.patch_size:
            raise ValueError(f"img_size {self.img_size} is not divisible by patch_size {self.patch_size}")

    @property
    def embed_dim(self) -> int:
        return VIT_SIZES[self.size][0]

    @property
    def depth(self) -> int:
        return VIT_SIZES[self.size][1]

    @property
    def num_heads(self) -> int:
        return VIT_SIZES[self.size][2]

    @property
    def grid(self) -> int:
        return self.img_size // self.patch_size

    @property
    def num_patches(self) -> int:
        return self.grid**2


class PatchEmbed(nn.Module):
    def __init__(self, patch_size: int, dim: int, in_chans: int = 3):
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Conv2d(in_chans, dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x (B, 3, H, W) -> (B, D, H/p, W/p) -> (B, N, D), row-major patches
        return self.proj(x).flatten(2).transpose(1, 2)


class Attention(nn.Module):
    """Multi-head attention; `context` given = cross-attention (queries from x, keys/values from context)."""

    def __init__(self, dim: int, num_heads: int, cross: bool = False):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"width {dim} is not divisible by {num_heads} heads")
        self.num_heads = num_heads
        self.cross = cross
        if cross:
            self.q = nn.Linear(dim, dim)
            self.kv = nn.Linear(dim, 2 * dim)
        else:
            self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        B, L, D = x.shape
        H = self.num_heads
        if self.cross:
            assert context is not None
            q = self.q(x).reshape(B, L, H, D // H).transpose(1, 2)  # (B, H, L, D/H)
            kv = self.kv(context).reshape(B, context.shape[1], 2, H, D // H).permute(2, 0, 3, 1, 4)
            k, v = kv[0], kv[1]  # (B, H, M, D/H)
        else:
            qkv = self.qkv(x).reshape(B, L, 3, H, D // H).permute(2, 0, 3, 1, 4)  # (3, B, H, L, D/H)
            q, k, v = qkv[0], qkv[1], qkv[2]
        out = F.scaled_dot_product_attention(q, k, v)  # (B, H, L, D/H)
        return self.proj(out.transpose(1, 2).reshape(B, L, D))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block: x + attn(norm1(x)), then x + mlp(norm2(x))."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


def init_weights(module: nn.Module) -> None:
    """MAE initialisation: xavier-uniform linears, zero biases, unit LayerNorms."""
    if isinstance(module, nn.Linear):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)


class VisionTransformer(nn.Module):
    """ViT with a [CLS] token that can encode a subset of patches (MAE style).

    Args:
        cfg: size, training resolution, patch size and MLP ratio.
    """

    def __init__(self, cfg: ViTConfig):
        super().__init__()
        self.cfg = cfg
        D = cfg.embed_dim
        self.embed_dim = D
        self.patch_size = cfg.patch_size
        self.patch_embed = PatchEmbed(cfg.patch_size, D)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, D))
        self.register_buffer("pos_embed", sincos_2d(D, cfg.grid, cfg.grid)[None], persistent=True)  # (1, 1+N, D)
        self.blocks = nn.ModuleList(Block(D, cfg.num_heads, cfg.mlp_ratio) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(D, eps=1e-6)
        self.apply(init_weights)
        w = self.patch_embed.proj.weight.data
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))  # like a linear layer over the flattened patch
        nn.init.normal_(self.cls_token, std=0.02)

    def position_table(self, grid_h: int, grid_w: int) -> torch.Tensor:
        """(1, 1+N, D) for a grid; the stored table when it matches, else recomputed (fixed sin-cos)."""
        if grid_h == grid_w == self.cfg.grid:
            return self.pos_embed
        return sincos_2d(self.embed_dim, grid_h, grid_w)[None].to(self.pos_embed)

    def forward_features(self, x: torch.Tensor, ids_keep: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, 3, H, W), ids_keep (B, K) or None -> tokens after the final norm (B, 1+K, D); [CLS] first."""
        B, _, Himg, Wimg = x.shape
        p = self.patch_size
        if Himg % p or Wimg % p:
            raise ValueError(f"image {Himg}x{Wimg} is not divisible by the patch size {p}")
        pos = self.position_table(Himg // p, Wimg // p)  # (1, 1+N, D)
        tokens = self.patch_embed(x) + pos[:, 1:]  # (B, N, D)
        if ids_keep is not None:
            idx = ids_keep.unsqueeze(-1).expand(-1, -1, tokens.shape[-1])  # (B, K, D)
            tokens = torch.gather(tokens, 1, idx)  # (B, K, D)
        cls = (self.cls_token + pos[:, :1]).expand(B, -1, -1)  # (B, 1, D)
        h = torch.cat([cls, tokens], dim=1)  # (B, 1+K, D)
        for blk in self.blocks:
            h = blk(h)
        return self.norm(h)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, 3, H, W) -> [CLS] after the final norm (B, D)."""
        return self.forward_features(x)[:, 0]
