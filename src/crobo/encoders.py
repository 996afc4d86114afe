"""Frozen encoders for downstream use, and the export of a run's encoder (`crobo export`).

    # run folder, .pt, .safetensors, random:small
    enc = crobo.load_encoder("runs/demo/pretrain")
    # (B, H, W, 3) -> (B, D) [CLS] after the norm
    feats = enc(images_uint8)

Preprocessing is the protocol's: Resize(256, bicubic) -> CenterCrop(224) -> ImageNet mean/std,
at the encoder's `resolution`: 224 for external encoders and crobo runs trained at 224 px; a
crobo run trained below 224 px is evaluated at its own img_size S (Resize(int(S*256/224)) ->
CenterCrop(S), timm's eval transform at crop_pct 224/256), so objects keep the size it saw in
training, unless the caller sets one. `protocol_view` restates torchvision's transform on PIL
images in torch (within 1 grey level of it, on any device, batched, without torchvision).

Checkpoint layouts read (the architecture is inferred from the tensors' shapes):
- crobo pre-training checkpoints and run folders (any preset), exported `.safetensors`;
- MAE / CropMAE / RSP / ToBo dicts: a `model` entry, `module.` / `backbone.` prefixes,
  decoder and mask-token keys dropped;
- DINOv2 backbone files (`dinov2_vits14_pretrain.pth`, `..._reg4_pretrain.pth`): layer scale
  (`blocks.N.ls1.gamma`), register tokens, a learned 37x37 position table resized bicubically to
  the input grid as DINOv2 does (scale factor with offset 0.1; exact size with antialiasing for
  the register models); FSDP-chunked keys `blocks.C.N.` are flattened.
The loader logs which keys it used and returns the same facts as `FrozenEncoder.load_info`.
"""

from __future__ import annotations

import hashlib
import logging
import re
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from crobo.data.device_views import resize_then_crop
from crobo.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from crobo.errors import CheckpointError, CroboError
from crobo.hub import WEIGHTS, check_model_args, read_hub_weights
from crobo.models.vit import SIZE_SPEC, VIT_SIZES, VisionTransformer, ViTConfig, size_label
from crobo.models.vit_state import infer_vit_config, vit_from_state_dict
from crobo.runs import FORMAT as PRETRAIN_FORMAT
from crobo.runs import read_checkpoint, resolve_run

ENCODER_FORMAT = "crobo.encoder"
PROTOCOL_CROP, PROTOCOL_RESIZE = 224, 256  # Resize(256) -> CenterCrop(224) of the protocols
# in cache_key: features computed before preprocess followed torchvision on PIL images differ
PREPROCESS_VERSION = "torchvision-pil"
log = logging.getLogger("crobo.encoders")


def protocol_resize(side: int) -> int:
    """Short side before the centre crop to `side`: int(side * 256 / 224). timm's eval transform
    resizes to math.floor(img_size / crop_pct) (timm/data/transforms_factory.py,
    transforms_imagenet_eval), the same at crop_pct 224/256 (73 at 64 px, 109 at 96, 256 at 224)."""
    return side * PROTOCOL_RESIZE // PROTOCOL_CROP


def resized_size(height: int, width: int, short: int) -> tuple[int, int]:
    """(height, width) after torchvision's Resize(short): the shorter side becomes `short`, the
    longer int(short * long / shorter), truncated (torchvision/transforms/functional.py,
    _compute_resized_output_size; 80 x 96 at 73 -> 73 x 87)."""
    if width <= height:
        return int(short * height / width), short
    return short, int(short * width / height)


def center_crop_box(height: int, width: int, crop: int) -> tuple[int, int, int, int]:
    """(top, left, crop, crop) of torchvision's CenterCrop(crop): offsets int(round((H - crop) /
    2.0)), Python's round, half to even (torchvision/transforms/functional.py, center_crop)."""
    if crop > min(height, width):
        raise ValueError(f"a centre crop of {crop} px does not fit a {width}x{height} image")
    return int(round((height - crop) / 2.0)), int(round((width - crop) / 2.0)), crop, crop


def protocol_view(images: torch.Tensor, short: int, crop: int) -> torch.Tensor:
    """(B, H, W, 3) uint8 or float64 grey levels -> (B, crop, crop, 3) float64 grey levels:
    torchvision's Resize(short, BICUBIC) -> CenterCrop(crop) on PIL images, the protocols' and
    timm's eval transform (PIL's antialiased bicubic, `crobo.data.device_views`), on the
    images' device."""
    H, W = images.shape[1:3]
    size = resized_size(H, W, short)
    return resize_then_crop(images, size, center_crop_box(*size, crop), "bicubic")


class FrozenEncoder(nn.Module):
    """uint8 RGB images -> [CLS] features. Eval mode, no gradients.

    Args:
        vit: the encoder.
        name: a label for reports.
        crop: side of the centre crop fed to the ViT (224 in the protocols): the `resolution`.
        resize: short side before the crop (256 in the protocols).
    """

    def __init__(
        self,
        vit: VisionTransformer,
        name: str,
        crop: int = PROTOCOL_CROP,
        resize: int = PROTOCOL_RESIZE,
    ):
        super().__init__()
        if resize < crop:
            raise CroboError(f"encoder '{name}': resize side {resize} is below the crop {crop}")
        self.vit = vit.eval().requires_grad_(False)
        self.name = name
        self.embed_dim = vit.embed_dim
        self.crop, self.resize = crop, resize
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self._key: str | None = None
        self.load_info: dict = {}

    @property
    def resolution(self) -> int:
        """Side of the images the ViT sees."""
        return self.crop

    @property
    def cache_key(self) -> str:
        """Changes whenever the weights or the preprocessing change (for feature caches)."""
        if self._key is None:
            prep = f"{PREPROCESS_VERSION}/{self.crop}/{self.resize}/{self.vit.patch_size}"
            h = hashlib.sha1(prep.encode())
            for k, v in sorted(self.vit.state_dict().items()):
                h.update(k.encode())
                h.update(v.detach().cpu().contiguous().numpy().tobytes())
            self._key = h.hexdigest()[:16]
        return self._key

    def train(self, mode: bool = True) -> FrozenEncoder:
        return super().train(False)  # stays frozen

    def preprocess(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, H, W, 3) or (B, 3, H, W) uint8, or float RGB in [0, 1] (taken as the uint8 image it
        rounds to), with or without B, on any device -> (B, 3, crop, crop) float32 on the
        encoder's device: `protocol_view`, then ToTensor's /255 and ImageNet's Normalize."""
        x = torch.as_tensor(np.asarray(images) if not isinstance(images, torch.Tensor) else images)
        if x.ndim == 3:
            x = x.unsqueeze(0)
        if x.ndim != 4 or 3 not in (x.shape[1], x.shape[-1]):
            raise ValueError(
                f"expected images (B, H, W, 3) or (B, 3, H, W), got shape {tuple(x.shape)}"
            )
        if not (x.shape[-1] == 3 and x.shape[1] != 3):  # channels first, as before
            x = x.permute(0, 2, 3, 1)  # (B, H, W, 3)
        x = x.to(self.mean.device)
        if x.dtype != torch.uint8:  # the grey levels of the PIL image the protocols would see
            x = torch.round(x.to(torch.float64).clamp(0, 1) * 255)
        view = protocol_view(x, self.resize, self.crop)  # (B, crop, crop, 3) grey levels
        x = view.permute(0, 3, 1, 2).float() / 255.0  # (B, 3, crop, crop), as ToTensor
        return (x - self.mean) / self.std

    @torch.no_grad()
    def forward(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        return self.vit(self.preprocess(images)).float()  # (B, D)


RANDOM_SPEC = re.compile(
    rf"^random:{SIZE_SPEC}(?:/(?P<patch>\d+)@(?P<side>\d+))?(?::(?P<seed>\d+))?$"
)


def random_vit(spec: str) -> tuple[VisionTransformer, str, dict]:
    """`random:<size>[-<blocks>][/<patch>@<side>][:<seed>]`: a randomly initialised ViT (the
    floor), e.g. random:tiny/8@64:0 for the architecture of a ViT-Ti/8 trained at 64 px (default
    /16@224), random:tiny-6/8@64 for the same with 6 blocks."""
    m = RANDOM_SPEC.match(spec)
    if m is None or m["size"] not in VIT_SIZES:
        raise CheckpointError(
            f"encoder spec '{spec}' is not random:<size>[-<blocks>][/<patch>@<side>][:<seed>] with "
            f"a size of {', '.join(VIT_SIZES)}, e.g. random:tiny/8@64:0 or random:tiny-6/8@64"
        )
    patch, side = int(m["patch"] or 16), int(m["side"] or 224)
    if side % patch or patch < 1:
        raise CheckpointError(f"encoder spec '{spec}': side {side} is not a multiple of {patch}")
    seed, blocks = int(m["seed"] or 0), int(m["blocks"] or 0)
    if m["blocks"] and blocks < 1:
        raise CheckpointError(f"encoder spec '{spec}': a ViT needs at least 1 block")
    with torch.random.fork_rng():  # seed the init without moving the caller's global RNG
        torch.manual_seed(seed)
        cfg = ViTConfig(size=m["size"], img_size=side, patch_size=patch, blocks=blocks)
        vit = VisionTransformer(cfg)
    name = f"random-{size_label(m['size'], blocks)}" + (f"-{patch}@{side}" if m["patch"] else "")
    # a random encoder of a crobo architecture is evaluated like one trained at that side
    return vit, name, {"used": "random init", "seed": seed, "crobo_made": bool(m["patch"])}


def hub_vit(spec: str) -> tuple[VisionTransformer, str, dict]:
    """(ViT, name, info) for `local-dir:PATH` or `hf-hub:ORG/NAME[@REVISION]` (`crobo.hub`).
    Weights beyond crobo's ViT (registers, pre-norm, fc-norm, q/k norms, attention pooling) are
    an error naming the keys; a learned table is resized as timm does (bicubic, antialiased)."""
    state, cfg, folder, ignored = read_hub_weights(spec)
    vcfg = infer_vit_config(state, spec)
    if vcfg.pos_embed == "learned":  # timm's resample_abs_pos_embed: exact size, antialiased
        vcfg = replace(vcfg, pos_interp_offset=0.0, pos_interp_antialias=True)
    found = {"embed_dim": vcfg.embed_dim, "depth": vcfg.depth, "num_heads": vcfg.num_heads,
             "mlp_ratio": vcfg.mlp_ratio, "patch_size": vcfg.patch_size,
             "img_size": vcfg.img_size if "pos_embed" in state else None,
             "init_values": vcfg.layer_scale}  # fmt: skip
    check_model_args(cfg, found, spec)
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


def load_vit(spec: str | Path) -> tuple[VisionTransformer, str, dict]:
    """(ViT, name, info) for a spec: run folder, .pt checkpoint, .safetensors,
    random:<size>[-<blocks>][/<patch>@<side>][:<seed>], local-dir:PATH or
    hf-hub:ORG/NAME[@REVISION] (a folder in timm's hub layout, `crobo.hub`)."""
    text = str(spec)
    if text.startswith("random:"):
        return random_vit(text)
    if text.startswith(("hf-hub:", "local-dir:")):  # timm's hub layout (crobo.hub)
        return hub_vit(text)
    if Path(spec).exists():
        path = resolve_run(spec, also=("last.pt", "encoder.safetensors"))
    else:
        raise CheckpointError(
            f"encoder '{spec}' does not exist (give a run folder, .pt, .safetensors, "
            "random:<size>, local-dir:PATH or hf-hub:ORG/NAME)"
        )
    if path.suffix == ".safetensors":
        from safetensors import SafetensorError, safe_open
        from safetensors.torch import load_file

        try:
            state = load_file(str(path))
            with safe_open(str(path), "pt") as f:
                meta = f.metadata() or {}
        except (SafetensorError, OSError, ValueError) as err:
            raise CheckpointError(f"{path} is not a readable safetensors file ({err})") from None
        vit, info = vit_from_state_dict(state, str(path))
        # exports record what they were cut from (files from before that record came from runs)
        made = meta.get("format") == ENCODER_FORMAT and meta.get("source", "crobo") == "crobo"
        return vit, path.stem, {**info, "crobo_made": made}
    ckpt = read_checkpoint(path)
    crobo_made = ckpt.get("format") == PRETRAIN_FORMAT
    if crobo_made:
        name = f"{ckpt.get('method', 'crobo')}@{ckpt['step']}"
        state = ckpt["model"]
    elif "model" in ckpt and isinstance(ckpt["model"], dict):  # MAE / CropMAE / RSP / ToBo dicts
        name, state = path.stem, ckpt["model"]
    elif all(isinstance(v, torch.Tensor) for v in ckpt.values()):
        name, state = path.stem, ckpt
    else:
        raise CheckpointError(
            f"{path} is neither a crobo checkpoint nor a dict with a 'model' state dict"
        )
    vit, info = vit_from_state_dict(state, str(path))
    return vit, name, {**info, "crobo_made": crobo_made}


def default_resolution(vit: VisionTransformer, crobo_made: bool) -> int:
    """A crobo encoder trained below 224 px: its own img_size; anything else: 224."""
    if crobo_made and vit.cfg.img_size < PROTOCOL_CROP:
        return vit.cfg.img_size
    return PROTOCOL_CROP


def load_encoder(
    spec: str | Path,
    resolution: int | None = None,
    resize: int | None = None,
    device: str | torch.device = "cpu",
) -> FrozenEncoder:
    """A frozen encoder mapping uint8 RGB images to [CLS] features (see module docstring).

    Args:
        spec: run folder, .pt checkpoint, .safetensors,
            random:<size>[-<blocks>][/<patch>@<side>][:<seed>], local-dir:PATH or
            hf-hub:ORG/NAME[@REVISION] (timm's hub layout, `crobo.hub`).
        resolution: side of the centre crop the ViT sees; default: `default_resolution`.
        resize: short side before the crop; default: `protocol_resize(resolution)`.
    """
    vit, name, info = load_vit(spec)
    res = resolution or default_resolution(vit, bool(info.get("crobo_made")))
    if res % vit.patch_size or (resize is not None and resize < res):
        raise CroboError(
            f"encoder '{spec}': resolution {res} must be a multiple of its patch size "
            f"{vit.patch_size}, and the resize side ({resize}) at least the resolution"
        )
    short = resize or protocol_resize(res)
    enc = FrozenEncoder(vit, name, crop=res, resize=short).to(device)
    enc.load_info = {"spec": str(spec), **info, "resolution": res, "resize": short}
    log.info("%s: evaluated at %d px (resize %d, centre crop %d)", spec, res, short, res)
    return enc


def export_encoder(source: str | Path, out: str | Path, force: bool = False) -> dict:
    """Write the encoder of a run or checkpoint alone (timm keys) to `out` (.safetensors), with
    its architecture in the file's metadata; returns that metadata with `out` and `keys`."""
    out = Path(out)
    if out.suffix != ".safetensors":
        raise CroboError(f"--out {out} must end in .safetensors")
    if out.exists() and not force:
        raise CroboError(f"{out} exists; pass --force to overwrite it")
    vit, name, info = load_vit(source)
    from safetensors.torch import save_file

    cfg = vit.cfg
    meta = {
        "format": ENCODER_FORMAT,
        "source": "crobo" if info.get("crobo_made") else "external",
        "name": name,
        "size": size_label(cfg.size, cfg.blocks),  # "tiny", or "tiny-6" for 6 blocks
        "patch_size": str(cfg.patch_size),
        "img_size": str(cfg.img_size),
        "embed_dim": str(cfg.embed_dim),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    save_file({k: v.contiguous() for k, v in vit.state_dict().items()}, str(tmp), metadata=meta)
    tmp.replace(out)
    return {"out": str(out), "keys": len(vit.state_dict()), **meta}
