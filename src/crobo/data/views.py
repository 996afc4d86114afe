"""Cutting the source and target views from one frame (or a frame and a later one).

Boxes are (top, left, height, width) in frame pixels. The local box is drawn inside the global
box, so the target view always lies within the source view; with a shared flip both views are
mirrored together and the inclusion holds on pixels too (tests check it).

The official CroBo code (KoreanChirs/CroBo `pretraining/util/kinetics_mfmae.py`, CroBoCrop) cuts
the local crop from the already resized 224 x 224 global view and mirrors both views together
after cutting them (`local_from: global_view`, `flip_mode: shared`); CropMAE's code
(alexandre-eymael/CropMAE `data/util/CropMAEStrategies.py`, GlobalToLocal) also cuts from the
global view, but resizes bilinearly and flips each view on its own. Every member's public code
cuts with torchvision's `resized_crop` on a PIL image, which crops first and then resizes the
cut-out (`resize_mode: crop_first`): the filter sees only pixels inside the box. crobo before
checkpoint version 3 resized with PIL's `box=` argument instead (`box_filter`), whose filter
reads pixels just outside the box at its borders; runs saved then keep that rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Literal, NamedTuple

import numpy as np
from PIL import Image

from crobo.errors import ConfigError

Target = Literal["frame", "later_frame", "crop", "later_crop"]
TARGETS: tuple[str, ...] = ("frame", "later_frame", "crop", "later_crop")
RESAMPLING = {"bicubic": Image.BICUBIC, "bilinear": Image.BILINEAR}
ResizeMode = Literal["crop_first", "box_filter"]
RESIZE_MODES: tuple[str, ...] = ("crop_first", "box_filter")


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
            global box: the CroBo paper's text) | global_view (cut from the resized global view:
            the official CroBo code and CropMAE's).
        interpolation: bicubic (CroBo, RSP, ToBo) | bilinear (CropMAE's default), antialiased.
        resize_mode: crop_first (cut the box out, then resize it: torchvision's resized_crop on
            a PIL image, as every member's code does) | box_filter (PIL's resize with box=,
            which also reads pixels just outside the box: crobo's rule before version 3).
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
    resize_mode: ResizeMode = "crop_first"
    frame_gap: tuple[float, float] = (4, 48)

    def __post_init__(self) -> None:
        for key, value, valid in (
            ("target", self.target, TARGETS),
            ("flip_mode", self.flip_mode, ("shared", "independent")),
            ("local_from", self.local_from, ("frame", "global_view")),
            ("interpolation", self.interpolation, tuple(RESAMPLING)),
            ("resize_mode", self.resize_mode, RESIZE_MODES),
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


def view_box_in_frame(global_box: Box, local_box: Box, size: int) -> Box:
    """A box in the pixels of the (size x size) view of `global_box`, back in frame pixels, to
    the rounding of the resize."""
    top, left, gh, gw = global_box
    lt, ll, lh, lw = local_box
    return (
        top + round(lt * gh / size),
        left + round(ll * gw / size),
        round(lh * gh / size),
        round(lw * gw / size),
    )


def crop_resize(
    frame: np.ndarray | Image.Image,
    box: Box,
    size: int,
    flip: bool,
    interpolation: str = "bicubic",
    resize_mode: ResizeMode = "crop_first",
) -> np.ndarray:
    """(H, W, 3) uint8 (or a PIL image) -> (size, size, 3) uint8: the box, resized
    (antialiased), maybe mirrored; `resize_mode` as in ViewConfig."""
    return np.asarray(_cut(frame, box, size, flip, interpolation, resize_mode))


def _cut(
    frame: np.ndarray | Image.Image,
    box: Box,
    size: int,
    flip: bool,
    interpolation: str,
    resize_mode: ResizeMode,
) -> Image.Image:
    top, left, h, w = box
    img = frame if isinstance(frame, Image.Image) else Image.fromarray(frame)
    window = (left, top, left + w, top + h)
    if resize_mode == "crop_first":
        img = img.crop(window).resize((size, size), RESAMPLING[interpolation])
    elif resize_mode == "box_filter":
        img = img.resize((size, size), RESAMPLING[interpolation], box=window)
    else:
        raise ValueError(f"unknown resize_mode '{resize_mode}'; valid: {', '.join(RESIZE_MODES)}")
    if flip:
        img = img.transpose(Image.FLIP_LEFT_RIGHT)
    return img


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

    def draw(
        self, frame: np.ndarray, later: np.ndarray | None, rng: np.random.Generator
    ) -> tuple[tuple[Box, Box], tuple[bool, bool]]:
        """The pair's ((source box, target box), (source flip, target flip)), boxes first: every
        way of cutting the views (Pillow, torch, on the device) draws through here."""
        c = self.cfg
        if c.needs_later_frame:
            if later is None:
                raise ValueError(f"views.target '{c.target}' needs a later frame")
            if later.shape != frame.shape:
                raise ValueError(f"frame pair of different sizes: {frame.shape} vs {later.shape}")
        H, W = frame.shape[:2]
        return self.boxes(H, W, rng), self.flips(rng)

    def __call__(
        self, frame: np.ndarray, later: np.ndarray | None, rng: np.random.Generator
    ) -> ViewPair:
        """frame (H, W, 3) uint8; later: the partner frame for later_* targets (same size), else
        None."""
        c, S = self.cfg, self.size
        (src_box, tgt_box), (flip_src, flip_tgt) = self.draw(frame, later, rng)
        tgt_frame = later if c.needs_later_frame else frame
        cut = partial(_cut, size=S, interpolation=c.interpolation, resize_mode=c.resize_mode)
        if c.local_from == "global_view":
            # the official order: the unflipped global view (S, S, 3), the local box cut from it
            # (in its pixels), then each view mirrored as its flag says
            view = cut(frame, src_box, flip=False)
            if tgt_frame is not frame:
                view_t = cut(tgt_frame, src_box, flip=False)
            else:
                view_t = view
            target = np.asarray(cut(view_t, tgt_box, flip=flip_tgt))
            source = np.asarray(view.transpose(Image.FLIP_LEFT_RIGHT) if flip_src else view)
            tgt_box = view_box_in_frame(src_box, tgt_box, S)
            return ViewPair(source, target, src_box, tgt_box, (flip_src, flip_tgt))
        source = np.asarray(cut(frame, src_box, flip=flip_src))
        if c.target == "frame" and flip_src == flip_tgt:
            target = source
        else:
            target = np.asarray(cut(tgt_frame, tgt_box, flip=flip_tgt))
        return ViewPair(source, target, src_box, tgt_box, (flip_src, flip_tgt))
