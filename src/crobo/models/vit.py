"""Vision Transformer in plain torch, parameter names in timm's `VisionTransformer` layout.

Keys: patch_embed.proj.{weight,bias}, cls_token, pos_embed, blocks.N.{norm1, attn.qkv,
attn.proj, norm2, mlp.fc1, mlp.fc2}.{weight,bias}, norm.{weight,bias}. The position embedding
is a fixed sine-cosine table (a buffer, saved in the state dict under `pos_embed`), recomputed
for any image size divisible by the patch size.

Optional parts for encoders trained elsewhere (DINOv2), all off by default so crobo's own
checkpoints keep exactly the keys above:
- `layer_scale`: per-channel gains after attention and MLP (`blocks.N.ls1.gamma`, `ls2.gamma`);
- `num_registers`: extra learned tokens after [CLS] (`register_tokens`), dropped from the output;
- `pos_embed="learned"`: a learned table (a parameter) for the `img_size` grid, resized with
  bicubic interpolation for other grids (DINOv2's rule, `pos_interp_offset` / `_antialias`).
"""

from __future__ import annotations

import math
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
# A size with another block count: "tiny-6" = ViT-Ti's width and heads, 6 blocks (timm builds the
# same with depth=6 in model_args). The spec syntax of `random:` encoders and probe --arch.
SIZE_SPEC = r"(?P<size>[a-z]+)(?:-(?P<blocks>\d+))?"


def size_label(size: str, blocks: int = 0) -> str:
    """'tiny' or 'tiny-6' (blocks other than the size's own; 0 = the size's)."""
    return f"{size}-{blocks}" if blocks and blocks != VIT_SIZES[size][1] else size


@dataclass(frozen=True)
class ViTConfig:
    """Args:
    size: one of VIT_SIZES (sets width, depth and heads).
    blocks: transformer blocks when not the size's own depth (0 = the size's: 12, large 24).
    img_size: training resolution (the default position table); any multiple of patch_size works.
    patch_size: side of a square patch in pixels.
    mlp_ratio: hidden width of the MLP over the token width.
    layer_scale: per-channel gains on both residual branches (DINOv2's LayerScale).
    num_registers: register tokens inserted after [CLS] (DINOv2 "reg" models).
    pos_embed: sincos (fixed, recomputed per grid) | learned (resized bicubically per grid).
    pos_interp_offset: added to the target grid when resizing a learned table by scale factor
        (DINOv2: 0.1 for the plain models, 0 = resize to the exact grid for the reg models).
    pos_interp_antialias: antialias the resize (DINOv2 reg models).
    """

    size: str = "small"
    img_size: int = 224
    patch_size: int = 16
    mlp_ratio: float = 4.0
    blocks: int = 0
    layer_scale: bool = False
    num_registers: int = 0
    pos_embed: str = "sincos"
    pos_interp_offset: float = 0.0
    pos_interp_antialias: bool = False

    def __post_init__(self) -> None:
        if self.size not in VIT_SIZES:
            raise ValueError(f"unknown ViT size '{self.size}'; valid: {', '.join(VIT_SIZES)}")
        if self.img_size % self.patch_size:
            raise ValueError(
                f"img_size {self.img_size} is not divisible by patch_size {self.patch_size}"
            )
        if self.pos_embed not in ("sincos", "learned"):
            raise ValueError(f"unknown pos_embed '{self.pos_embed}'; valid: sincos, learned")
        if self.num_registers < 0:
            raise ValueError(f"num_registers must be >= 0, got {self.num_registers}")
        if self.blocks < 0:
            raise ValueError(f"blocks must be >= 0 (0 = the size's depth), got {self.blocks}")

    @property
    def embed_dim(self) -> int:
        return VIT_SIZES[self.size][0]

    @property
    def depth(self) -> int:
        return self.blocks or VIT_SIZES[self.size][1]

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


def attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, dropout: float = 0.0
) -> torch.Tensor:
    """softmax(q k^T / sqrt(d)) v for (B, H, L, d) queries and (B, H, M, d) keys/values;
    `dropout` drops attention weights (training only; nn.MultiheadAttention's `dropout`).

    GPUs, and fp32 on CPUs, use F.scaled_dot_product_attention. For bf16 on a CPU two batched
    matmuls and a softmax are faster: torch 2.13's CPU flash-attention backward in bf16 took
    ~35% of a ViT-S training step; this form raised the step from 5.7 to 7.9 pairs/s
    (benchmarks/pretrain_step.py, 2 cores). Both compute the same function.
    """
    if q.is_cuda or q.dtype == torch.float32:
        return F.scaled_dot_product_attention(q, k, v, dropout_p=dropout)
    scores = (q * q.shape[-1] ** -0.5) @ k.transpose(-2, -1)  # (B, H, L, M)
    # softmax in the scores' dtype; its kernel accumulates in fp32
    with torch.autocast("cpu", enabled=False):
        probs = torch.softmax(scores, dim=-1)
    if dropout:
        probs = F.dropout(probs, dropout)
    return probs @ v


class Attention(nn.Module):
    """Multi-head attention; `context` given = cross-attention (queries from x, keys/values from
    context)."""

    def __init__(self, dim: int, num_heads: int, cross: bool = False, dropout: float = 0.0):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"width {dim} is not divisible by {num_heads} heads")
        self.num_heads = num_heads
        self.cross = cross
        self.dropout = dropout
        if cross:
            self.q = nn.Linear(dim, dim)
            self.kv = nn.Linear(dim, 2 * dim)
        else:
            self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        B, L, D = x.shape
        H = self.num_heads
        # unbind, not indexing: the backward of three index ops zero-fills and adds the whole
        # (3, B, H, L, D/H) gradient three times (~7% of a ViT-S step on a CPU); unbind stacks once
        if self.cross:
            assert context is not None
            q = self.q(x).reshape(B, L, H, D // H).transpose(1, 2)  # (B, H, L, D/H)
            kv = self.kv(context).reshape(B, context.shape[1], 2, H, D // H)  # (B, M, 2, H, D/H)
            k, v = kv.permute(2, 0, 3, 1, 4).unbind(0)  # (B, H, M, D/H) each
        else:
            qkv = self.qkv(x).reshape(B, L, 3, H, D // H)  # (B, L, 3, H, D/H)
            q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # (B, H, L, D/H) each
        out = attention(q, k, v, self.dropout if self.training else 0.0)  # (B, H, L, D/H)
        return self.proj(out.transpose(1, 2).reshape(B, L, D))


class Mlp(nn.Module):
    """fc1 -> GELU -> (dropout) -> fc2."""

    def __init__(self, dim: int, hidden: int, dropout: float = 0.0):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.drop = nn.Dropout(dropout)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.drop(self.act(self.fc1(x))))


class LayerScale(nn.Module):
    """x * gamma, one gain per channel (key `gamma`, as DINOv2 and timm name it)."""

    def __init__(self, dim: int, init: float = 1.0):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), init))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Block(nn.Module):
    """Pre-norm transformer block: x + ls1(attn(norm1(x))), then x + ls2(mlp(norm2(x))).

    Without layer scale ls1/ls2 are identities and hold no parameters (crobo's own layout).
    """

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0, layer_scale: bool = False):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.ls1 = LayerScale(dim) if layer_scale else nn.Identity()
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, round(dim * mlp_ratio))
        self.ls2 = LayerScale(dim) if layer_scale else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


def resize_pos_table(
    table: torch.Tensor, grid_h: int, grid_w: int, offset: float = 0.0, antialias: bool = False
) -> torch.Tensor:
    """Learned table (1, 1+M*M, D) -> (1, 1+grid_h*grid_w, D): bicubic over the patch rows, [CLS]
    row kept.

    With `offset` > 0 the resize is given as a scale factor (grid + offset) / M, DINOv2's way of
    avoiding floating-point rounding in the output size; with 0 it is given as the exact size.
    """
    n = table.shape[1] - 1
    side = math.isqrt(n)
    if side * side != n:
        raise ValueError(f"a learned position table of {n} patch rows is not a square grid")
    D = table.shape[-1]
    grid = table[:, 1:].float().reshape(1, side, side, D).permute(0, 3, 1, 2)  # (1, D, M, M)
    if offset > 0:
        scale = ((grid_h + offset) / side, (grid_w + offset) / side)
        grid = F.interpolate(grid, scale_factor=scale, mode="bicubic", antialias=antialias)
    else:
        grid = F.interpolate(grid, size=(grid_h, grid_w), mode="bicubic", antialias=antialias)
    if grid.shape[-2:] != (grid_h, grid_w):
        raise ValueError(
            f"resizing the position table gave {tuple(grid.shape[-2:])}, not {(grid_h, grid_w)}"
        )
    grid = grid.permute(0, 2, 3, 1).reshape(1, grid_h * grid_w, D)  # (1, N, D)
    return torch.cat([table[:, :1].float(), grid], dim=1).to(table.dtype)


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
        table = sincos_2d(D, cfg.grid, cfg.grid)[None]  # (1, 1+N, D)
        if cfg.pos_embed == "learned":
            self.pos_embed = nn.Parameter(table)
        else:
            self.register_buffer("pos_embed", table, persistent=True)
        if cfg.num_registers:
            self.register_tokens = nn.Parameter(torch.zeros(1, cfg.num_registers, D))
        self.blocks = nn.ModuleList(
            Block(D, cfg.num_heads, cfg.mlp_ratio, cfg.layer_scale) for _ in range(cfg.depth)
        )
        self.norm = nn.LayerNorm(D, eps=1e-6)
        self.apply(init_weights)
        w = self.patch_embed.proj.weight.data
        nn.init.xavier_uniform_(
            w.view(w.shape[0], -1)
        )  # like a linear layer over the flattened patch
        nn.init.normal_(self.cls_token, std=0.02)

    def position_table(self, grid_h: int, grid_w: int) -> torch.Tensor:
        """(1, 1+N, D) for a grid; the stored table when it matches, else recomputed (fixed sin-cos)
        or resized (learned)."""
        if grid_h == grid_w == self.cfg.grid:
            return self.pos_embed
        if self.cfg.pos_embed == "learned":
            return resize_pos_table(
                self.pos_embed,
                grid_h,
                grid_w,
                self.cfg.pos_interp_offset,
                self.cfg.pos_interp_antialias,
            )
        return sincos_2d(self.embed_dim, grid_h, grid_w)[None].to(self.pos_embed)

    def forward_features(
        self, x: torch.Tensor, ids_keep: torch.Tensor | None = None
    ) -> torch.Tensor:
        """x (B, 3, H, W), ids_keep (B, K) or None -> tokens after the final norm (B, 1+K, D); [CLS]
        first
        (register tokens, if any, are left out of the output)."""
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
        R = self.cfg.num_registers
        if R:
            h = torch.cat(
                [cls, self.register_tokens.expand(B, -1, -1), tokens], dim=1
            )  # (B, 1+R+K, D), no position on registers
        else:
            h = torch.cat([cls, tokens], dim=1)  # (B, 1+K, D)
        for blk in self.blocks:
            h = blk(h)
        h = self.norm(h)
        return torch.cat([h[:, :1], h[:, 1 + R :]], dim=1) if R else h  # (B, 1+K, D)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, 3, H, W) -> [CLS] after the final norm (B, D)."""
        return self.forward_features(x)[:, 0]
