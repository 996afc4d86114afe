"""Cutting the source and target views from one frame (or a frame and a later one).

Boxes are (top, left, height, width) in frame pixels. The local box is drawn inside the global
box, so the target view always lies within the source view; with a shared flip both views are
mirrored together and the inclusion holds on pixels too (tests check it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from PIL import Image

from crobo.training.config import ViewConfig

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


def crop_resize(frame: np.ndarray, box: Box, size: int, flip: bool) -> np.ndarray:
    """(H, W, 3) uint8 -> (size, size, 3) uint8: the box, bicubic-resized (antialiased), maybe
    mirrored."""
    top, left, h, w = box
    img = Image.fromarray(frame).resize(
        (size, size), Image.BICUBIC, box=(left, top, left + w, top + h)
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
        """(source box, target box) in frame pixels for a frame of height x width."""
        c = self.cfg
        g = random_resized_box(height, width, c.global_scale, c.ratio, rng)
        if c.target in ("frame", "later_frame"):
            return g, g  # same region (for later_frame: the same region of the later frame)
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
        if self.cfg.needs_later_frame:
            if later is None:
                raise ValueError(f"views.target '{self.cfg.target}' needs a later frame")
            if later.shape != frame.shape:
                raise ValueError(f"frame pair of different sizes: {frame.shape} vs {later.shape}")
        H, W = frame.shape[:2]
        src_box, tgt_box = self.boxes(H, W, rng)
        flip_src, flip_tgt = self.flips(rng)
        tgt_frame = later if self.cfg.needs_later_frame else frame
        source = crop_resize(frame, src_box, self.size, flip_src)
        target = (
            source
            if (self.cfg.target == "frame" and flip_src == flip_tgt)
            else crop_resize(tgt_frame, tgt_box, self.size, flip_tgt)
        )
        return ViewPair(source, target, src_box, tgt_box, (flip_src, flip_tgt))
