"""Analytic model FLOPs of a pre-training step (multiply-adds count 2), for efficiency figures."""

from __future__ import annotations

from crobo.models.pretrain import ModelConfig


def block_flops(tokens: int, dim: int, hidden: int, context: int = 0) -> float:
    """One transformer block over `tokens` with MLP width `hidden` (optionally cross-attending to
    `context` tokens)."""
    L, D = tokens, dim
    f = 2 * L * D * 3 * D + 2 * L * D * D  # qkv and output projections
    f += 2 * 2 * L * L * D  # scores and weighted sum
    f += 2 * 2 * L * D * hidden  # MLP
    if context:
        f += 2 * L * D * D + 2 * context * D * 2 * D + 2 * L * D * D + 2 * 2 * L * context * D
    return float(f)


def pretrain_step_flops(cfg: ModelConfig) -> float:
    """Forward + backward FLOPs of one view pair (backward taken as 2x forward)."""
    vit = cfg.vit
    N, D, p = vit.num_patches, vit.embed_dim, cfg.patch_size
    K = cfg.num_visible
    H, Hd = round(D * cfg.mlp_ratio), cfg.decoder_mlp_width
    patch = 2 * 3 * p * p * D
    fwd = 0.0
    fwd += K * patch + vit.depth * block_flops(1 + K, D, H)  # target, visible patches only
    if cfg.context != "none":
        fwd += N * patch + vit.depth * block_flops(1 + N, D, H)  # source, all patches
    Dd = cfg.decoder_dim
    ctx = 1 + N if cfg.context == "patches" else 0
    dec = (
        2 * (1 + K) * D * Dd
        + cfg.decoder_depth * block_flops(1 + N, Dd, Hd, ctx)
        + 2 * N * Dd * p * p * 3
    )
    if cfg.context in ("cls", "patches"):
        dec += 2 * (1 + N if ctx else 1) * D * Dd
    if cfg.aux_patches_loss:
        dec += cfg.decoder_depth * block_flops(1 + N, Dd, Hd, 1 + N) + 2 * N * Dd * p * p * 3
    fwd += dec
    return 3.0 * fwd
