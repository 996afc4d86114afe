"""Cutting the source and target views from one frame (or a frame and a later one).

Boxes are (top, left, height, width) in frame pixels. The local box is drawn inside the global
box, so the target view always lies within the source view; with a shared flip both views are
mirrored together and the inclusion holds on pixels too (tests check it).

CropMAE's code (alexandre-eymael/CropMAE `data/util/CropMAEStrategies.py`, GlobalToLocal) cuts
the local crop from the already resized global view instead, resizes bilinearly and flips each
view on its own; `local_from`, `interpolation` and `flip_mode` reproduce that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from PIL import Image

from crobo.errors import ConfigError

Target = Literal["frame", "later_frame", "crop", "later_crop"]
TARGETS: tuple[str, ...] = ("frame", "later_frame", "crop", "later_crop")
RESAMPLING = {"bicubic": Image.BICUBIC, "bilinear": Image.BILINEAR}


@dataclass(frozen=True)
class ViewConfig:
    """How the two views are cut. Boxes are fractions of the frame / of the global crop.

    Args:
        target: frame (MAE) | later_frame (SiamMAE, ToBo) | crop (CropMAE, CroBo) |
            later_crop (Time+Crop).
        global_scale: area range of the source crop, as a share of the frame.
        local_scale: area range of the target crop, as a share of the global crop (crop targets).
        ratio: aspect-ratio range (w/h) of both crops.
        flip_prob: probability of a horizontal flip.
        flip_mode: shared (one flip for both views, so the local view stays a sub-region of the
            global one: CroBo) | independent (each view flipped on its own: CropMAE's code).
        local_from: frame (the local box is cut from the full-resolution frame, inside the
            global box: CroBo) | global_view (cut from the resized global view: CropMAE's code).
        interpolation: bicubic (CroBo, RSP, ToBo) | bilinear (CropMAE's default), antialiased.
        frame_gap: range of the later frame's distance (later_* targets), in data.gap_unit.
    """

    target: Target = "crop"
    global_scale: tuple[float, float] = (0.5, 1.0)
    local_scale: tuple[float, float] = (0.3, 0.6)
    ratio: tuple[float, float] = (3.0 / 4.0, 4.0 / 3.0)
    flip_prob: float = 0.5
    flip_mode: Literal["shared", "independent"] = "shared"
    local_from: Literal["frame", "global_view"] = "frame"
    interpolation: Literal["bicubic", "bilinear"] = "bicubic"
    frame_gap: tuple[float, float] = (4, 48)

    def __post_init__(self) -> None:
        for key, value, valid in (
            ("target", self.target, TARGETS),
            ("flip_mode", self.flip_mode, ("shared", "independent")),
            ("local_from", self.local_from, ("frame", "global_view")),
            ("interpolation", self.interpolation, tuple(RESAMPLING)),
        ):
            if value not in valid:
                raise ConfigError(f"views.{key} '{value}' is not one of {', '.join(valid)}")
        for name in ("global_scale", "local_scale", "ratio", "frame_gap"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(
                    f"views.{name} must be an increasing positive range, got {[lo, hi]}"
                )
        if self.global_scale[1] > 1 or self.local_scale[1] > 1:
            raise ConfigError("views.global_scale and views.local_scale must lie in (0, 1]")
        if not 0.0 <= self.flip_prob <= 1.0:
            raise ConfigError(f"views.flip_prob must lie in [0, 1], got {self.flip_prob}")
        if self.local_from == "global_view" and not self.is_crop:
            raise ConfigError(
                f"views.local_from 'global_view' cuts a local crop; views.target '{self.target}' "
                "has none (use crop or later_crop)"
            )

    @property
    def needs_later_frame(self) -> bool:
        return self.target.startswith("later_")

    @property
    def is_crop(self) -> bool:
        return self.target in ("crop", "later_crop")


Box = tuple[int, int, int, int]  # (top, left, height, width)


class ViewPair(NamedTuple):
    source: np.ndarray  # (S, S, 3) uint8, the global view x^g
    target: np.ndarray  # (S, S, 3) uint8, the target view (x^l, the frame, or the later frame)
    source_box: Box  # in the source frame's pixels
    target_box: Box  # in the target frame's pixels
    flipped: tuple[bool, bool]  # (source, target)


def random_resized_box(
    height: int,
    width: int,
    scale: tuple[float, float],
    ratio: tuple[float, float],
    rng: np.random.Generator,
) -> Box:
    """A box of area share in `scale` and aspect w/h in `ratio` inside a height x width region.

    The RandomResizedCrop rule: ten tries at a random area and log-uniform aspect; if none fits,
    the largest centred box whose aspect is clamped into `ratio`.
    """
    area = height * width
    log_ratio = (math.log(ratio[0]), math.log(ratio[1]))
    for _ in range(10):
        target_area = area * rng.uniform(scale[0], scale[1])
        aspect = math.exp(rng.uniform(*log_ratio))
        w = int(round(math.sqrt(target_area * aspect)))
        h = int(round(math.sqrt(target_area / aspect)))
        if 0 < w <= width and 0 < h <= height:
            top = int(rng.integers(0, height - h + 1))
            left = int(rng.integers(0, width - w + 1))
            return top, left, h, w
    in_ratio = width / height
    if in_ratio < ratio[0]:
        w, h = width, int(round(width / ratio[0]))
    elif in_ratio > ratio[1]:
        h, w = height, int(round(height * ratio[1]))
    else:
        w, h = width, height
    return (height - h) // 2, (width - w) // 2, h, w


def crop_resize(
    frame: np.ndarray, box: Box, size: int, flip: bool, interpolation: str = "bicubic"
) -> np.ndarray:
    """(H, W, 3) uint8 -> (size, size, 3) uint8: the box, resized (antialiased), maybe
    mirrored."""
    top, left, h, w = box
    img = Image.fromarray(frame).resize(
        (size, size), RESAMPLING[interpolation], box=(left, top, left + w, top + h)
    )
    if flip:
        img = img.transpose(Image.FLIP_LEFT_RIGHT)
    return np.asarray(img)


class ViewSampler:
    """Makes one (source, target) view pair per call, as the config's `target` says.

    Args:
        cfg: crop ranges, flip and target kind.
        size: output side in pixels (the encoder's input size).
    """

    def __init__(self, cfg: ViewConfig, size: int):
        self.cfg = cfg
        self.size = size

    def boxes(self, height: int, width: int, rng: np.random.Generator) -> tuple[Box, Box]:
        """(source box, target box) in frame pixels for a frame of height x width; with
        local_from=global_view the target box is in the pixels of the resized global view."""
        c = self.cfg
        g = random_resized_box(height, width, c.global_scale, c.ratio, rng)
        if not c.is_crop:
            return g, g  # same region (for later_frame: the same region of the later frame)
        if c.local_from == "global_view":
            return g, random_resized_box(self.size, self.size, c.local_scale, c.ratio, rng)
        top, left, gh, gw = g
        lt, ll, lh, lw = random_resized_box(gh, gw, c.local_scale, c.ratio, rng)
        return g, (top + lt, left + ll, lh, lw)

    def flips(self, rng: np.random.Generator) -> tuple[bool, bool]:
        p = self.cfg.flip_prob
        first = bool(rng.random() < p)
        if self.cfg.flip_mode == "shared":
            return first, first
        return first, bool(rng.random() < p)

    def __call__(
        self, frame: np.ndarray, later: np.ndarray | None, rng: np.random.Generator
    ) -> ViewPair:
        """frame (H, W, 3) uint8; later: the partner frame for later_* targets (same size), else
        None."""
        c, S = self.cfg, self.size
        if c.needs_later_frame:
            if later is None:
                raise ValueError(f"views.target '{c.target}' needs a later frame")
            if later.shape != frame.shape:
                raise ValueError(f"frame pair of different sizes: {frame.shape} vs {later.shape}")
        H, W = frame.shape[:2]
        src_box, tgt_box = self.boxes(H, W, rng)
        flip_src, flip_tgt = self.flips(rng)
        tgt_frame = later if c.needs_later_frame else frame
        source = crop_resize(frame, src_box, S, flip_src, c.interpolation)
        if c.local_from == "global_view":
            # the local box lies in the unflipped global view of the target frame, (S, S, 3)
            same = tgt_frame is frame and not flip_src
            view = source if same else crop_resize(tgt_frame, src_box, S, False, c.interpolation)
            target = crop_resize(view, tgt_box, S, flip_tgt, c.interpolation)
            top, left, gh, gw = src_box
            lt, ll, lh, lw = tgt_box
            tgt_box = (
                top + round(lt * gh / S),
                left + round(ll * gw / S),
                round(lh * gh / S),
                round(lw * gw / S),
            )  # back in frame pixels, to the rounding of the resize
        elif c.target == "frame" and flip_src == flip_tgt:
            target = source
        else:
            target = crop_resize(tgt_frame, tgt_box, S, flip_tgt, c.interpolation)
        return ViewPair(source, target, src_box, tgt_box, (flip_src, flip_tgt))
