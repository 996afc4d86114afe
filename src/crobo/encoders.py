"""Frozen encoders for downstream use, and `crobo export`.

    enc = crobo.load_encoder("runs/demo/pretrain")        # run folder, .pt, .safetensors, random:small
    feats = enc(images_uint8)                              # (B, H, W, 3) -> (B, D) [CLS] after the norm

Preprocessing is the protocol's: Resize(256, bicubic) -> CenterCrop(224) -> ImageNet mean/std.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from crobo.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from crobo.errors import CheckpointError, CroboError
from crobo.models.vit import VIT_SIZES, ViTConfig, VisionTransformer
from crobo.training.checkpoint import FORMAT as PRETRAIN_FORMAT
from crobo.training.checkpoint import read_checkpoint

ENCODER_FORMAT = "crobo.encoder"
DROP_PREFIXES = ("decoder", "mask_token")  # keys of the pre-training decoder, never the encoder's
STRIP_PREFIXES = ("module.", "backbone.", "encoder.")


class FrozenEncoder(nn.Module):
    """uint8 RGB images -> [CLS] features. Eval mode, no gradients.

    Args:
        vit: the encoder.
        name: a label for reports.
        crop: side of the centre crop fed to the ViT (224 in the protocols).
        resize: short side before the crop (256 in the protocols).
    """

    def __init__(self, vit: VisionTransformer, name: str, crop: int = 224, resize: int = 256):
        super().__init__()
        self.vit = vit.eval().requires_grad_(False)
        self.name = name
        self.embed_dim = vit.embed_dim
        self.crop, self.resize = crop, resize
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self._key: str | None = None

    @property
    def cache_key(self) -> str:
        """Changes whenever the weights or the preprocessing change (for feature caches)."""
        if self._key is None:
            h = hashlib.sha1(f"{self.crop}/{self.resize}/{self.vit.patch_size}".encode())
            for k, v in sorted(self.vit.state_dict().items()):
                h.update(k.encode())
                h.update(v.detach().cpu().contiguous().numpy().tobytes())
            self._key = h.hexdigest()[:16]
        return self._key

    def train(self, mode: bool = True) -> "FrozenEncoder":
        return super().train(False)  # stays frozen

    def preprocess(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, H, W, 3) or (B, 3, H, W) uint8 (or float in [0, 1]) -> (B, 3, crop, crop) normalised."""
        x = torch.as_tensor(np.asarray(images) if not isinstance(images, torch.Tensor) else images)
        if x.ndim == 3:
            x = x.unsqueeze(0)
        if x.ndim != 4 or 3 not in (x.shape[1], x.shape[-1]):
            raise ValueError(f"expected images (B, H, W, 3) or (B, 3, H, W), got shape {tuple(x.shape)}")
        if x.shape[-1] == 3 and x.shape[1] != 3:
            x = x.permute(0, 3, 1, 2)  # (B, 3, H, W)
        is_uint8 = x.dtype == torch.uint8
        x = x.to(self.mean.device).float()
        if is_uint8:
            x = x / 255.0  # float input is taken as RGB in [0, 1]
        H, W = x.shape[-2:]
        scale = self.resize / min(H, W)
        size = (max(self.crop, round(H * scale)), max(self.crop, round(W * scale)))
        x = F.interpolate(x, size=size, mode="bicubic", align_corners=False, antialias=True)  # short side = resize
        top, left = (size[0] - self.crop) // 2, (size[1] - self.crop) // 2
        x = x[:, :, top : top + self.crop, left : left + self.crop]  # (B, 3, crop, crop)
        return (x.clamp(0, 1) - self.mean) / self.std

    @torch.no_grad()
    def forward(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        return self.vit(self.preprocess(images)).float()  # (B, D)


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
        out[k] = value
    return out


def infer_vit_config(state: dict[str, torch.Tensor], where: str) -> ViTConfig:
    """Size, patch and resolution from the tensors' shapes (timm layout)."""
    if "patch_embed.proj.weight" not in state:
        raise CheckpointError(f"{where}: no 'patch_embed.proj.weight'; this is not a ViT encoder in timm's layout")
    w = state["patch_embed.proj.weight"]  # (D, 3, p, p)
    dim, patch = w.shape[0], w.shape[-1]
    depth = len({k.split(".")[1] for k in state if k.startswith("blocks.")})
    size = next((n for n, (d, L, _) in VIT_SIZES.items() if d == dim and L == depth), None)
    if size is None:
        raise CheckpointError(f"{where}: a ViT of width {dim} and depth {depth} is none of the sizes {VIT_SIZES}")
    img = 224
    if "pos_embed" in state:
        n = state["pos_embed"].shape[1] - 1
        img = int(round(n**0.5)) * patch
    return ViTConfig(size=size, img_size=img, patch_size=patch)


def vit_from_state_dict(state: dict[str, torch.Tensor], where: str) -> tuple[VisionTransformer, dict]:
    """Build and load a ViT; report which keys were used. Shapes that do not fit are an error."""
    state = clean_state_dict(state)
    vit = VisionTransformer(infer_vit_config(state, where))
    own = vit.state_dict()
    used, ignored = [], []
    for k, v in state.items():
        if k not in own:
            ignored.append(k)
        elif own[k].shape != v.shape:
            raise CheckpointError(f"{where}: '{k}' has shape {tuple(v.shape)}, the ViT expects {tuple(own[k].shape)}")
        else:
            used.append(k)
    missing = [k for k in own if k not in state and k != "pos_embed"]  # fixed table: recomputed if absent
    if missing:
        raise CheckpointError(f"{where}: encoder keys missing: {', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}")
    vit.load_state_dict({k: state[k] for k in used}, strict=False)
    return vit, {"used": len(used), "ignored": ignored, "config": vit.cfg}


def _resolve(spec: str | Path) -> Path:
    path = Path(spec)
    if path.is_dir():
        for cand in (path / "checkpoints" / "last.pt", path / "last.pt", path / "encoder.safetensors"):
            if cand.is_file():
                return cand
        raise CheckpointError(f"{path} is a folder without checkpoints/last.pt or encoder.safetensors")
    if not path.exists():
        raise CheckpointError(f"encoder '{spec}' does not exist (give a run folder, .pt, .safetensors or random:<size>)")
    return path


def load_vit(spec: str | Path) -> tuple[VisionTransformer, str, dict]:
    """(ViT, name, info) for a spec: run folder, .pt checkpoint, .safetensors, random:<size>[:<seed>]."""
    text = str(spec)
    if text.startswith("random:"):
        parts = text.split(":")
        size = parts[1] if len(parts) > 1 else "small"
        seed = int(parts[2]) if len(parts) > 2 else 0
        torch.manual_seed(seed)
        return VisionTransformer(ViTConfig(size=size)), f"random-{size}", {"used": "random init", "seed": seed}
    path = _resolve(spec)
    if path.suffix == ".safetensors":
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        try:
            state = load_file(str(path))
        except (SafetensorError, OSError, ValueError) as err:
            raise CheckpointError(f"{path} is not a readable safetensors file ({err})") from None
        vit, info = vit_from_state_dict(state, str(path))
        return vit, path.stem, info
    ckpt = read_checkpoint(path)
    if ckpt.get("format") == PRETRAIN_FORMAT:
        name = f"{ckpt.get('method', 'crobo')}@{ckpt['step']}"
        state = ckpt["model"]
    elif "model" in ckpt and isinstance(ckpt["model"], dict):  # MAE / CropMAE / RSP / ToBo dicts
        name, state = path.stem, ckpt["model"]
    elif all(isinstance(v, torch.Tensor) for v in ckpt.values()):
        name, state = path.stem, ckpt
    else:
        raise CheckpointError(f"{path} is neither a crobo checkpoint nor a dict with a 'model' state dict")
    vit, info = vit_from_state_dict(state, str(path))
    return vit, name, info


def load_encoder(spec: str | Path, crop: int = 224, resize: int = 256, device: str | torch.device = "cpu") -> FrozenEncoder:
    """A frozen encoder mapping uint8 RGB images to [CLS] features (see module docstring)."""
    vit, name, _ = load_vit(spec)
    return FrozenEncoder(vit, name, crop=crop, resize=resize).to(device)


def export_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="crobo export", description="Write a run's encoder alone (timm keys) as safetensors.")
    parser.add_argument("source", help="run folder or checkpoint")
    parser.add_argument("--out", required=True, help="FILE.safetensors")
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise CroboError(f"--out {out} must end in .safetensors")
    if out.exists() and not args.force:
        raise CroboError(f"{out} exists; pass --force to overwrite it")
    vit, name, info = load_vit(args.source)
    from safetensors.torch import save_file

    cfg = vit.cfg
    meta = {"format": ENCODER_FORMAT, "name": name, "size": cfg.size, "patch_size": str(cfg.patch_size),
            "img_size": str(cfg.img_size), "embed_dim": str(cfg.embed_dim)}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    save_file({k: v.contiguous() for k, v in vit.state_dict().items()}, str(tmp), metadata=meta)
    tmp.replace(out)
    print(json.dumps({"out": str(out), "keys": len(vit.state_dict()), **meta}))
    return 0
