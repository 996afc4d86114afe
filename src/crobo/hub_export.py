"""Encoders as hub folders in timm's layout: config.json, model.safetensors and a model card
README.md, to publish with huggingface_hub and read back by crobo (`crobo.hub`) or by timm.

    crobo export runs/demo/pretrain --hub out/crobo-demo --hub-id ORG/crobo-demo
    hf upload ORG/crobo-demo out/crobo-demo                      # huggingface_hub's command line

`pretrained_cfg` holds the protocols' preprocessing: input_size at the encoder's resolution,
bicubic, crop_pct 224/256, ImageNet mean/std. A top-level "crobo" entry, which timm does not
read, records the run. model.safetensors has timm's key names with the position table at
input_size, so timm and crobo compute the same [CLS] there (at other sides timm resamples that
table bicubically, crobo recomputes its sine-cosine table).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import torch

from crobo.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from crobo.encoders import (
    ENCODER_FORMAT,
    PROTOCOL_CROP,
    PROTOCOL_RESIZE,
    default_resolution,
    load_vit,
    protocol_resize,
)
from crobo.errors import CroboError
from crobo.hub import CARD, CONFIG, CROBO_ARGS, WEIGHTS
from crobo.models.vit import VisionTransformer
from crobo.runs import FORMAT as PRETRAIN_FORMAT
from crobo.runs import LAST, read_checkpoint

# timm's registered plain ViTs (timm/models/vision_transformer.py, 1.0.x): size -> {(patch,
# side)}. Another patch or side is the size's patch16_224 entry with both set in model_args.
TIMM_VITS = {
    "tiny": {(16, 224), (16, 384)},
    "small": {(32, 224), (32, 384), (16, 224), (16, 384), (8, 224)},
    "base": {(32, 224), (32, 384), (16, 224), (16, 384), (8, 224)},
    "large": {(32, 224), (32, 384), (16, 224), (16, 384), (14, 224)},
}


def timm_architecture(size: str, patch: int, side: int) -> str:
    """The registered timm name for a ViT of this size, patch and side, else the size's
    patch16_224 (which model_args then override)."""
    if (patch, side) in TIMM_VITS[size]:
        return f"vit_{size}_patch{patch}_{side}"
    return f"vit_{size}_patch16_224"


def hub_config(vit: VisionTransformer, side: int, crobo: dict, license: str, tag: str) -> dict:
    """config.json for `vit` evaluated at `side` px (its position table must be at that side).

    crop_pct is the protocols' 224/256; timm resizes to floor(side / crop_pct), as crobo does
    (`crobo.encoders.protocol_resize`: 36 at 32 px, 73 at 64, 109 at 96)."""
    cfg = vit.cfg
    args = {
        "img_size": side,
        "patch_size": cfg.patch_size,
        "embed_dim": cfg.embed_dim,
        "depth": cfg.depth,
        "num_heads": cfg.num_heads,
        "mlp_ratio": cfg.mlp_ratio,
        **CROBO_ARGS,
        "num_classes": 0,
        "global_pool": "token",
        "dynamic_img_size": True,  # any multiple of the patch, as crobo's ViT takes
    }
    if cfg.layer_scale:
        args["init_values"] = 1.0  # any value switches layer scale on; the weights set the gains
    pretrained = {
        "tag": tag,
        "custom_load": False,
        "input_size": [3, side, side],
        "fixed_input_size": False,
        "interpolation": "bicubic",
        "crop_pct": PROTOCOL_CROP / PROTOCOL_RESIZE,  # Resize(256) -> CenterCrop(224)
        "crop_mode": "center",
        "mean": list(IMAGENET_MEAN),
        "std": list(IMAGENET_STD),
        "num_classes": 0,
        "pool_size": None,
        "first_conv": "patch_embed.proj",
        "classifier": "head",
        "license": license,
        "description": "crobo visual-state encoder: the [CLS] token after the final norm",
        "origin_url": "https://github.com/KoreanChirs/CroBo",
    }
    return {
        "architecture": timm_architecture(cfg.size, cfg.patch_size, side),
        "num_classes": 0,
        "num_features": cfg.embed_dim,
        "global_pool": "token",
        "model_args": args,
        "pretrained_cfg": pretrained,
        "crobo": crobo,
    }


def run_record(source: str | Path) -> tuple[dict, Path | None]:
    """(what a crobo checkpoint says about its run, the run folder); ({}, None) for other
    files. The folder is where probe results are looked for."""
    path = Path(source)
    ckpt_path = path / LAST if path.is_dir() else path
    if ckpt_path.suffix != ".pt" or not ckpt_path.is_file():
        return {}, None
    ckpt = read_checkpoint(ckpt_path)
    if ckpt.get("format") != PRETRAIN_FORMAT:
        return {}, None
    run_dir = path if path.is_dir() else ckpt_path.parent
    if not path.is_dir() and ckpt_path.parent.name == "checkpoints":
        run_dir = ckpt_path.parent.parent
    c = ckpt.get("config", {})
    m, v, d, o, r = (c.get(k, {}) for k in ("model", "views", "data", "optim", "run"))
    record = {
        "method": ckpt.get("method", c.get("method")),
        "step": ckpt.get("step"),
        "total_steps": ckpt.get("total_steps"),
        "model": {k: m.get(k) for k in ("size", "img_size", "patch_size", "mask_ratio", "context",
                                        "norm_pix_loss", "decoder_depth", "decoder_dim")},
        "views": {k: v.get(k) for k in ("target", "local_from", "frame_gap")},
        "data": {k: d.get(k) for k in ("source", "path", "annotations", "split")},
        "optim": {k: o.get(k) for k in ("lr", "base_lr", "global_batch", "epochs",
                                        "warmup_epochs", "weight_decay")},
        "precision": r.get("precision"),
        "seed": r.get("seed"),
    }  # fmt: skip
    return record, run_dir


def write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def export_hub(
    source: str | Path,
    out: str | Path,
    force: bool = False,
    hub_id: str | None = None,
    license: str = "apache-2.0",
) -> dict:
    """Write `source`'s encoder as a hub folder `out` (config.json, model.safetensors, README.md)
    at crobo's default resolution for it; returns what was written."""
    from safetensors.torch import save

    from crobo.hub_card import find_probes, model_card

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CroboError(f"--hub {out} is a file; give a folder")
    if any((out / f).exists() for f in (CONFIG, WEIGHTS, CARD)) and not force:
        raise CroboError(f"{out} already holds a hub folder; pass --force to overwrite it")
    vit, name, info = load_vit(source)
    cfg = vit.cfg
    if cfg.num_registers:
        raise CroboError(
            f"{source}: a ViT with {cfg.num_registers} register tokens has no timm "
            "VisionTransformer layout crobo can write (timm's reg_token positions differ); export "
            "it with --out FILE.safetensors instead"
        )
    crobo_made = bool(info.get("crobo_made"))
    side = default_resolution(vit, crobo_made)
    resize = protocol_resize(side)
    grid = side // cfg.patch_size
    state = {k: v.detach().contiguous() for k, v in vit.state_dict().items()}
    with torch.no_grad():  # the table crobo uses at `side`: (1, 1+grid*grid, D)
        state["pos_embed"] = vit.position_table(grid, grid).detach().contiguous()
    record, run_dir = run_record(source) if crobo_made else ({}, None)
    probes = find_probes(run_dir) if run_dir is not None else []
    crobo = {
        "format": ENCODER_FORMAT,
        "source": "crobo" if crobo_made else "external",
        "name": name,
        "vit": asdict(cfg),
        "resolution": side,
        "resize": resize,
        "run": record,
        "probes": [{"file": p["file"], "label": p["label"]} for p in probes],
    }
    step = record.get("step")
    tag = f"{record.get('method') or 'crobo'}_step{step}" if step is not None else "crobo"
    config = hub_config(vit, side, crobo, license, tag)
    card = model_card(config, probes, hub_id or "ORG/NAME", out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"format": ENCODER_FORMAT, "source": crobo["source"], "name": name}
    write_atomic(out / WEIGHTS, save(state, metadata=meta))
    write_atomic(out / CONFIG, (json.dumps(config, indent=2) + "\n").encode())
    write_atomic(out / CARD, card.encode())
    return {
        "hub": str(out),
        "files": [CONFIG, WEIGHTS, CARD],
        "architecture": config["architecture"],
        "resolution": side,
        "keys": len(state),
        "probes": len(probes),
    }
