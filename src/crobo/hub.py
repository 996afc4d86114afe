"""Encoders by hub id, in timm's hub layout: a folder of config.json, model.safetensors and a model
card README.md, published with huggingface_hub and read back by crobo or by timm.

    crobo export runs/demo/pretrain --hub out/crobo-demo --hub-id ORG/crobo-demo
    hf upload ORG/crobo-demo out/crobo-demo                      # huggingface_hub's command line
    enc = crobo.load_encoder("hf-hub:ORG/crobo-demo")            # or "local-dir:out/crobo-demo"
    vit = timm.create_model("hf-hub:ORG/crobo-demo", pretrained=True)   # the same ViT in timm

config.json is the file timm's `load_model_config_from_path` / `_from_hf` read: `architecture`
is a registered timm VisionTransformer and `model_args` pin what makes it crobo's ViT (patch,
side, width, depth, heads, [CLS] with a position slot, token pooling, final norm, no head; timm's
defaults give the rest: qkv bias, LayerNorm eps 1e-6, exact GELU). `pretrained_cfg` holds the
protocols' preprocessing: input_size at the encoder's resolution, bicubic, crop_pct 224/256,
ImageNet mean/std. A top-level "crobo" entry, which timm does not read, records the run.
model.safetensors has timm's key names with the position table at input_size, so timm and crobo
compute the same [CLS] there (at other sides timm resamples that table bicubically, crobo
recomputes its sine-cosine table).

`load_hub_vit` reads these folders and timm's own folders of plain ViTs (global_pool 'token', a
class token with a position slot, final norm; layer scale allowed). Weights beyond crobo's ViT
(registers, pre-norm, fc-norm, q/k norms, attention pooling) are an error naming the keys; a
classifier head is dropped. A learned table is resized as timm does (bicubic, antialiased).
`hf-hub:ORG/NAME[@REVISION]` goes through huggingface_hub's `snapshot_download`: its cache
(HF_HOME / HF_HUB_CACHE), token and HF_HUB_OFFLINE apply.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import asdict, replace
from pathlib import Path

import torch

from crobo.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from crobo.encoders import (
    ENCODER_FORMAT,
    PROTOCOL_CROP,
    PROTOCOL_RESIZE,
    default_resolution,
    infer_vit_config,
    load_vit,
)
from crobo.errors import CheckpointError, CroboError
from crobo.models.vit import VisionTransformer
from crobo.runs import FORMAT as PRETRAIN_FORMAT
from crobo.runs import LAST, read_checkpoint

HUB_PREFIXES = ("hf-hub:", "local-dir:")
CONFIG, WEIGHTS, CARD = "config.json", "model.safetensors", "README.md"
HEAD_KEYS = ("head.weight", "head.bias")  # timm's classifier; crobo's encoders have none
# timm's registered plain ViTs (timm/models/vision_transformer.py, 1.0.x): size -> {(patch,
# side)}. Another patch or side is the size's patch16_224 entry with both set in model_args.
TIMM_VITS = {
    "tiny": {(16, 224), (16, 384)},
    "small": {(32, 224), (32, 384), (16, 224), (16, 384), (8, 224)},
    "base": {(32, 224), (32, 384), (16, 224), (16, 384), (8, 224)},
    "large": {(32, 224), (32, 384), (16, 224), (16, 384), (14, 224)},
}
# model_args that would make timm build something other than crobo's ViT -> the value crobo's is
CROBO_ARGS = {
    "in_chans": 3,
    "class_token": True,
    "no_embed_class": False,
    "reg_tokens": 0,
    "pre_norm": False,
    "final_norm": True,
    "fc_norm": False,
    "qkv_bias": True,
    "qk_norm": False,
    "proj_bias": True,
    "pos_embed": "learn",
}
POOLS = ("token", "")  # the [CLS] after the final norm is the feature
log = logging.getLogger("crobo.hub")


def timm_architecture(size: str, patch: int, side: int) -> str:
    """The registered timm name for a ViT of this size, patch and side, else the size's
    patch16_224 (which model_args then override)."""
    if (patch, side) in TIMM_VITS[size]:
        return f"vit_{size}_patch{patch}_{side}"
    return f"vit_{size}_patch16_224"


def hub_config(vit: VisionTransformer, side: int, crobo: dict, license: str, tag: str) -> dict:
    """config.json for `vit` evaluated at `side` px (its position table must be at that side).

    crop_pct is the protocols' 224/256; timm resizes to floor(side / crop_pct), crobo to
    round(side * 256/224), one pixel more at some sides (37 against 36 at 32 px, 110 against 109
    at 96), none at 64 and 224."""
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
    resize = round(side * PROTOCOL_RESIZE / PROTOCOL_CROP)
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


def hub_folder(spec: str) -> Path:
    """The local folder of `local-dir:PATH` or `hf-hub:ORG/NAME[@REVISION]` (downloaded or
    taken from huggingface_hub's cache)."""
    if spec.startswith("local-dir:"):
        folder = Path(spec[len("local-dir:") :]).expanduser()
        if not folder.is_dir():
            raise CheckpointError(
                f"encoder '{spec}': {folder} is not a folder; local-dir: takes a hub folder "
                f"({CONFIG} and {WEIGHTS}, e.g. from crobo export RUN --hub DIR)"
            )
        return folder
    repo_id, _, revision = spec[len("hf-hub:") :].partition("@")
    try:
        from huggingface_hub import constants, snapshot_download
        from huggingface_hub.utils import HfHubHTTPError, LocalEntryNotFoundError
    except ImportError:
        raise CroboError(
            f"encoder '{spec}': loading by hub id needs huggingface_hub (pip install 'crobo[hub]')"
        ) from None
    try:
        path = snapshot_download(
            repo_id, revision=revision or None, allow_patterns=[CONFIG, WEIGHTS]
        )
    except LocalEntryNotFoundError as err:
        cache = constants.HF_HUB_CACHE
        if constants.HF_HUB_OFFLINE:
            why = (
                "and HF_HUB_OFFLINE is set, so nothing is downloaded: fetch it once with the "
                "network on, or point HF_HOME / HF_HUB_CACHE at a cache that holds it"
            )
        else:
            why = f"and the Hub could not be reached ({str(err).splitlines()[0]})"
        raise CheckpointError(
            f"encoder '{spec}': {repo_id} is not in the Hugging Face cache {cache} {why}"
        ) from None
    except (HfHubHTTPError, ValueError) as err:  # not found, gated, a malformed id
        raise CheckpointError(
            f"encoder '{spec}': the Hub did not give {repo_id} ({str(err).splitlines()[0]})"
        ) from None
    return Path(path)


def read_hub_config(folder: Path, where: str) -> dict:
    """config.json of a hub folder, checked to describe a ViT crobo builds exactly."""
    path = folder / CONFIG
    if not path.is_file():
        raise CheckpointError(
            f"{where}: no {CONFIG} in {folder}; a hub folder in timm's layout holds {CONFIG} and "
            f"{WEIGHTS}"
        )
    try:
        cfg = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{where}: {path} is not valid JSON ({err})") from None
    if not isinstance(cfg, dict):
        raise CheckpointError(f"{where}: {path} holds a {type(cfg).__name__}, not an object")
    pretrained = cfg.get("pretrained_cfg", {})
    arch = cfg.get("architecture", pretrained.get("architecture"))
    if not isinstance(arch, str) or not arch.startswith("vit_"):
        raise CheckpointError(
            f"{where}: {CONFIG} names the architecture {arch!r}; crobo loads timm's "
            "VisionTransformer only ('vit_...', e.g. vit_small_patch16_224)"
        )
    args = cfg.get("model_args", {})
    pool = args.get("global_pool", cfg.get("global_pool", "token"))
    if pool not in POOLS:
        raise CheckpointError(
            f"{where}: {arch} pools with global_pool={pool!r}; crobo's feature is the [CLS] after "
            "the final norm (global_pool 'token')"
        )
    differ = {k: args[k] for k, want in CROBO_ARGS.items() if k in args and args[k] != want}
    if args.get("fc_norm") is None:
        differ.pop("fc_norm", None)  # timm: None = off for token pooling
    if differ:
        raise CheckpointError(
            f"{where}: {CONFIG} model_args {differ} build a ViT that differs from crobo's "
            f"({', '.join(f'{k}={CROBO_ARGS[k]!r}' for k in differ)})"
        )
    return cfg


def load_hub_vit(spec: str) -> tuple[VisionTransformer, str, dict]:
    """(ViT, name, info) for `local-dir:PATH` or `hf-hub:ORG/NAME[@REVISION]`."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = hub_folder(spec)
    cfg = read_hub_config(folder, spec)
    weights = folder / WEIGHTS
    if not weights.is_file():
        others = sorted(p.name for p in (*folder.glob("*.bin"), *folder.glob("*.pth")))
        raise CheckpointError(
            f"{spec}: no {WEIGHTS} in {folder}" + (f" (crobo reads safetensors only, found "
            f"{', '.join(others)})" if others else "")
        )  # fmt: skip
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{weights} is not a readable safetensors file ({err})") from None
    ignored = [k for k in HEAD_KEYS if k in state]
    state = {k: v for k, v in state.items() if k not in HEAD_KEYS}
    vcfg = infer_vit_config(state, spec)
    if vcfg.pos_embed == "learned":  # timm's resample_abs_pos_embed: exact size, antialiased
        vcfg = replace(vcfg, pos_interp_offset=0.0, pos_interp_antialias=True)
    heads = cfg.get("model_args", {}).get("num_heads")
    if heads is not None and heads != vcfg.num_heads:
        raise CheckpointError(
            f"{spec}: {CONFIG} sets num_heads={heads}, but crobo's {vcfg.size} ViT (width "
            f"{vcfg.embed_dim}) has {vcfg.num_heads}"
        )
    vit = VisionTransformer(vcfg)
    own = vit.state_dict()
    extra = [k for k in state if k not in own]
    if extra:
        raise CheckpointError(
            f"{spec}: {WEIGHTS} holds weights crobo's ViT does not have, so its features would "
            f"differ from timm's: {', '.join(extra[:8])}{' ...' if len(extra) > 8 else ''}"
        )
    try:
        vit.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise CheckpointError(
            f"{spec}: {WEIGHTS} does not fit a {vcfg.size} ViT/{vcfg.patch_size} "
            f"({str(err).splitlines()[-1].strip()})"
        ) from None
    pretrained = cfg.get("pretrained_cfg", {})
    mean, std = pretrained.get("mean"), pretrained.get("std")
    for what, got, ref in (("mean", mean, IMAGENET_MEAN), ("std", std, IMAGENET_STD)):
        if got is not None and any(abs(a - b) > 1e-4 for a, b in zip(got, ref)):
            msg = "%s: its pretrained_cfg normalises with %s %s; crobo applies ImageNet's %s"
            log.warning(msg, spec, what, got, list(ref))  # the protocols' preprocessing
    info_crobo = cfg.get("crobo", {})
    made = info_crobo.get("format") == ENCODER_FORMAT and info_crobo.get("source") == "crobo"
    name = info_crobo.get("name") or (spec.split(":", 1)[1].rstrip("/").split("/")[-1])
    log.info(
        "%s: %s from %s as a %s ViT/%d (%s positions, layer scale %s)",
        spec,
        cfg.get("architecture"),
        folder,
        vcfg.size,
        vcfg.patch_size,
        vcfg.pos_embed,
        vcfg.layer_scale,
    )
    info = {
        "used": len(state),
        "ignored": ignored,
        "config": asdict(vcfg),
        "folder": str(folder),
        "architecture": cfg.get("architecture"),
        "pretrained_cfg": {k: pretrained.get(k) for k in ("input_size", "mean", "std",
                                                          "interpolation", "crop_pct")},
        "crobo_made": made,
    }  # fmt: skip
    return vit, name, info
