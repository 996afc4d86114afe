"""A ViT from a state dict in timm's layout, whatever made it: the architecture is read from the
tensors' shapes (width and depth -> size, patch, position table -> resolution and kind, layer
scale, registers), wrapper prefixes are stripped and the pre-training decoder's keys dropped.
Used by `crobo.encoders` for crobo runs, MAE-family and DINOv2 files alike.
"""

from __future__ import annotations

import logging
import re
from dataclasses import asdict

import torch

from crobo.errors import CheckpointError
from crobo.models.pos_embed import sincos_2d
from crobo.models.vit import VIT_SIZES, VisionTransformer, ViTConfig

DROP_PREFIXES = ("decoder", "mask_token")  # keys of the pre-training decoder, never the encoder's
STRIP_PREFIXES = ("module.", "backbone.", "encoder.")
CHUNKED_BLOCK = re.compile(r"^blocks\.\d+\.(\d+)\.")  # DINOv2 FSDP chunks: blocks.<chunk>.<block>.
log = logging.getLogger("crobo.encoders")


def clean_state_dict(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Drop decoder / mask-token keys and strip module. / backbone. / encoder. prefixes."""
    out = {}
    for key, value in state.items():
        k = key
        changed = True
        while changed:
            changed = False
            for prefix in STRIP_PREFIXES:
                if k.startswith(prefix):
                    k, changed = k[len(prefix) :], True
        if k.startswith(DROP_PREFIXES):
            continue
        k = CHUNKED_BLOCK.sub(r"blocks.\1.", k)
        out[k] = value
    return out


def is_sincos_table(table: torch.Tensor) -> bool:
    """Whether a (1, 1+M*M, D) position table is the fixed sine-cosine one (else it was learned)."""
    n, dim = table.shape[1] - 1, table.shape[-1]
    side = int(round(n**0.5))
    if side * side != n or dim % 4:
        return False
    return bool(torch.allclose(table[0].float(), sincos_2d(dim, side, side), atol=1e-4))


def infer_vit_config(state: dict[str, torch.Tensor], where: str) -> ViTConfig:
    """Size, patch, resolution and the optional parts (layer scale, registers, learned positions)
    from the tensors' shapes (timm / DINOv2 layout)."""
    if "patch_embed.proj.weight" not in state:
        raise CheckpointError(
            f"{where}: no 'patch_embed.proj.weight'; this is not a ViT encoder in timm's layout"
        )
    w = state["patch_embed.proj.weight"]  # (D, 3, p, p)
    if w.ndim != 4 or w.shape[1] != 3 or w.shape[2] != w.shape[3]:
        raise CheckpointError(
            f"{where}: 'patch_embed.proj.weight' has shape {tuple(w.shape)}, not (D, 3, p, p) of "
            "an RGB ViT"
        )
    dim, patch = w.shape[0], w.shape[-1]
    depth = len({k.split(".")[1] for k in state if k.startswith("blocks.")})
    size = next((n for n, (d, _, _) in VIT_SIZES.items() if d == dim), None)
    if size is None or depth < 1:
        known = ", ".join(f"{n} ({d} wide)" for n, (d, _, _) in VIT_SIZES.items())
        raise CheckpointError(
            f"{where}: a ViT of width {dim} and depth {depth} is none of the known sizes: {known}"
        )
    img, pos_kind = 224, "sincos"
    if "pos_embed" in state:
        table = state["pos_embed"]
        n = table.shape[1] - 1 if table.ndim == 3 else -1
        side = int(round(max(n, 0) ** 0.5))
        if table.ndim != 3 or side * side != n or table.shape[-1] != dim:
            raise CheckpointError(
                f"{where}: 'pos_embed' has shape {tuple(table.shape)}; expected (1, 1+M*M, {dim}) "
                "for [CLS] plus a square patch grid"
            )
        img = side * patch
        pos_kind = "sincos" if is_sincos_table(table) else "learned"
    registers = int(state["register_tokens"].shape[1]) if "register_tokens" in state else 0
    mlp_ratio = 4.0
    if "blocks.0.mlp.fc1.weight" in state:
        mlp_ratio = state["blocks.0.mlp.fc1.weight"].shape[0] / dim
    # DINOv2's hub settings: plain models resize by scale factor (grid + 0.1) / M, register
    # models to the exact size with antialiasing.
    learned = pos_kind == "learned"
    return ViTConfig(
        size=size,
        img_size=img,
        patch_size=patch,
        mlp_ratio=mlp_ratio,
        blocks=0 if depth == VIT_SIZES[size][1] else depth,
        layer_scale=any(k.endswith((".ls1.gamma", ".ls2.gamma")) for k in state),
        num_registers=registers,
        pos_embed=pos_kind,
        pos_interp_offset=0.1 if learned and not registers else 0.0,
        pos_interp_antialias=learned and registers > 0,
    )


def vit_from_state_dict(
    state: dict[str, torch.Tensor], where: str
) -> tuple[VisionTransformer, dict]:
    """Build and load a ViT; report which keys were used. Shapes that do not fit are an error."""
    state = clean_state_dict(state)
    cfg = infer_vit_config(state, where)
    vit = VisionTransformer(cfg)
    own = vit.state_dict()
    used, ignored = [], []
    for k, v in state.items():
        if k not in own:
            ignored.append(k)
        elif own[k].shape != v.shape:
            raise CheckpointError(
                f"{where}: '{k}' has shape {tuple(v.shape)}, but a {cfg.size} ViT/{cfg.patch_size} "
                f"(width {cfg.embed_dim}, inferred from patch_embed and the block count) expects "
                f"{tuple(own[k].shape)}; the file does not fit this architecture"
            )
        else:
            used.append(k)
    # A fixed sine-cosine table is recomputed if absent; a learned one must be in the file.
    missing = [
        k for k in own if k not in state and not (k == "pos_embed" and cfg.pos_embed == "sincos")
    ]
    if missing:
        raise CheckpointError(
            f"{where}: encoder keys missing: "
            f"{', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}"
        )
    vit.load_state_dict({k: state[k] for k in used}, strict=False)
    info = {"used": len(used), "ignored": ignored, "config": asdict(cfg)}
    log.info(
        "%s: loaded %d tensors as a %s ViT/%d (%s positions, %d registers, layer scale %s); "
        "ignored %d: %s",
        where,
        len(used),
        cfg.size,
        cfg.patch_size,
        cfg.pos_embed,
        cfg.num_registers,
        cfg.layer_scale,
        len(ignored),
        ", ".join(ignored[:8]) + (" ..." if len(ignored) > 8 else ""),
    )
    return vit, info
