"""The probe's controls and the resolution every feature is computed at.

For each architecture among the encoders under test (size, patch, input side), the probe can add:
- a ceiling: that ViT trained with supervision on the set's own labels (`ceiling_cache`);
- a floor: that ViT randomly initialised (seeded);
and once per set raw pixels: the whole frame averaged over a `grid` x `grid` grid of cells
(3 * grid^2 features). All three go through the same probe as the encoders.

CLEVR frames are square and the labels say which objects are in view; a centre crop would cut
some of them off. So every ViT here gets the whole frame resized to its own input side
(FrozenEncoder with crop = resize = side): the side it was trained at, unless the caller sets one.
"""

from __future__ import annotations

import dataclasses
import re
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from crobo.encoders import FrozenEncoder
from crobo.errors import ConfigError
from crobo.evaluation.ceiling import CeilingRecipe
from crobo.evaluation.ceiling_cache import arch_label, ceiling_vit
from crobo.evaluation.clevr_targets import ClevrSet
from crobo.models.vit import SIZE_SPEC, VIT_SIZES, VisionTransformer, ViTConfig

ARCH = re.compile(rf"^{SIZE_SPEC}/(?P<patch>\d+)@(?P<side>\d+)$")
DEFAULT_ARCH = "tiny/8@64"  # the planned CPU recipe's encoder


def parse_arch(text: str) -> ViTConfig:
    """'tiny/8@64' -> ViTConfig(size='tiny', patch_size=8, img_size=64); 'tiny-6/8@64' has 6
    blocks."""
    m = ARCH.match(text.strip())
    if not m or m["size"] not in VIT_SIZES:
        raise ConfigError(
            f"--arch '{text}' is not SIZE[-BLOCKS]/PATCH@SIDE with a size of "
            f"{', '.join(VIT_SIZES)} (e.g. tiny/8@64, tiny-6/8@64)"
        )
    try:
        return ViTConfig(
            size=m["size"],
            patch_size=int(m["patch"]),
            img_size=int(m["side"]),
            blocks=int(m["blocks"] or 0),
        )
    except ValueError as err:
        raise ConfigError(f"--arch '{text}': {err}") from None


def at_resolution(enc: FrozenEncoder, side: int | None = None) -> FrozenEncoder:
    """The same ViT fed whole frames resized to `side` (default: the side it was trained at)."""
    vit = enc.vit
    side = side or vit.cfg.img_size
    if side % vit.patch_size:
        raise ConfigError(
            f"encoder {enc.name}: resolution {side} is not a multiple of its patch size "
            f"{vit.patch_size}"
        )
    out = FrozenEncoder(vit, enc.name, crop=side, resize=side).to(enc.mean.device)
    out.load_info = enc.load_info
    return out


def probe_arch(enc: FrozenEncoder) -> ViTConfig:
    """The encoder's architecture at the side it is probed at (what its controls are built as)."""
    return dataclasses.replace(enc.vit.cfg, img_size=enc.crop)


class PooledPixels(nn.Module):
    """Raw pixels as features: the frame (RGB in [0, 1]) averaged over grid x grid cells.

    Duck-types the parts of FrozenEncoder that the feature extractor uses (name, crop, resize,
    preprocess, vit, mean)."""

    def __init__(self, grid: int = 8):
        super().__init__()
        self.name = f"pixels {grid}x{grid}"
        self.crop = self.resize = grid
        self.embed_dim = 3 * grid * grid
        self.vit = nn.Flatten()  # (B, 3, g, g) -> (B, 3*g*g)
        self.register_buffer("mean", torch.zeros(1), persistent=False)  # the device
        self.load_info = {"spec": f"pixels:{grid}", "used": "raw pixels"}

    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
        return F.adaptive_avg_pool2d(x, self.crop)  # (B, 3, g, g)


def floor(cfg: ViTConfig, device, seed: int = 0) -> FrozenEncoder:
    """A randomly initialised ViT of this architecture (seeded; the caller's RNG is untouched)."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        vit = VisionTransformer(cfg)
    enc = FrozenEncoder(vit, f"random {arch_label(cfg)}", crop=cfg.img_size, resize=cfg.img_size)
    enc.load_info = {"spec": f"random:{cfg.size}:{seed}", "used": "random init", "seed": seed}
    return enc.to(device)


def ceiling(
    data: ClevrSet,
    cfg: ViTConfig,
    device,
    root=None,
    recipe: CeilingRecipe | None = None,
    progress: bool = True,
) -> tuple[FrozenEncoder, dict]:
    """The supervised ceiling of this architecture on this set (trained once, then cached)."""
    vit, info = ceiling_vit(data, cfg, root, recipe, progress)
    enc = FrozenEncoder(vit, f"ceiling {arch_label(cfg)}", crop=cfg.img_size, resize=cfg.img_size)
    enc.load_info = {"spec": info["path"], "used": "supervised on the set's labels"}
    if info["trained_now"]:
        print(
            f"{enc.name}: trained in {info['train_seconds'] / 60:.1f} min ({info['steps']} steps "
            f"on {info['frames']} frames)",
            file=sys.stderr,
        )
    return enc.to(device), info
