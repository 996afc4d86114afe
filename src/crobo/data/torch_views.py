"""The views of crobo.data.views, cut by torch instead of Pillow (`data.crops: torch`).

The boxes and flips are drawn by the same ViewSampler methods from the same rng, in the same
order, so a sample's boxes are the Pillow sampler's; only the pixels are computed elsewhere:
torch's uint8 antialiased resize (`F.interpolate(..., antialias=True)` on a channels-last uint8
tensor, a port of Pillow-SIMD's kernels) instead of Pillow's, its two passes in Pillow's order
(crobo.data.device_views.vertical_first). It crops first and then resizes, as
`resize_mode: crop_first` does, and is within 2 grey levels of Pillow's result
(tests/data/test_torch_views.py states the measured difference); 4x faster on one core here
(0.25 against 1.1 ms for a 240x190 -> 224 bicubic resize, benchmarks/loader_vs_official.py).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from crobo.data.device_views import vertical_first
from crobo.data.views import Box, ViewConfig, ViewPair, ViewSampler, view_box_in_frame
from crobo.errors import ConfigError


def as_image(frame: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (1, 3, H, W) uint8, channels-last (a view: no copy)."""
    return torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1)[None]


def cut(image: torch.Tensor, box: Box, size: int, flip: bool, interpolation: str) -> torch.Tensor:
    """(1, 3, H, W) uint8 -> (1, 3, size, size) uint8: the box cut out, resized, maybe mirrored."""
    top, left, h, w = box
    out = image[:, :, top : top + h, left : left + w].contiguous(memory_format=torch.channels_last)
    # torch resizes horizontally first; where Pillow goes vertically first, two calls
    steps = [(size, w), (size, size)] if vertical_first(h, w, size) and w != size else [(size,) * 2]
    for step in steps:
        out = F.interpolate(out, size=step, mode=interpolation, antialias=True, align_corners=False)
    return out.flip(-1) if flip else out


def as_array(image: torch.Tensor) -> np.ndarray:
    """(1, 3, S, S) uint8 -> (S, S, 3) uint8."""
    return np.ascontiguousarray(image[0].permute(1, 2, 0).numpy())


class TorchViewSampler(ViewSampler):
    """ViewSampler's draws, torch's pixels (see the module docstring)."""

    def __init__(self, cfg: ViewConfig, size: int):
        if cfg.resize_mode != "crop_first":
            raise ConfigError(
                f"data.crops torch cuts as views.resize_mode crop_first does; '{cfg.resize_mode}' "
                "needs data.crops pil"
            )
        super().__init__(cfg, size)

    def __call__(
        self, frame: np.ndarray, later: np.ndarray | None, rng: np.random.Generator
    ) -> ViewPair:
        c, S, mode = self.cfg, self.size, self.cfg.interpolation
        (src_box, tgt_box), (flip_src, flip_tgt) = self.draw(frame, later, rng)
        image = as_image(frame)
        tgt_image = as_image(later) if c.needs_later_frame else image
        if c.local_from == "global_view":
            # as views.py: the unflipped global view, the local box cut from it, then the flips
            view = cut(image, src_box, S, False, mode)
            view_t = cut(tgt_image, src_box, S, False, mode) if c.needs_later_frame else view
            target = as_array(cut(view_t, tgt_box, S, flip_tgt, mode))
            source = as_array(view.flip(-1) if flip_src else view)
            tgt_box = view_box_in_frame(src_box, tgt_box, S)
            return ViewPair(source, target, src_box, tgt_box, (flip_src, flip_tgt))
        source = as_array(cut(image, src_box, S, flip_src, mode))
        if c.target == "frame" and flip_src == flip_tgt:
            target = source
        else:
            target = as_array(cut(tgt_image, tgt_box, S, flip_tgt, mode))
        return ViewPair(source, target, src_box, tgt_box, (flip_src, flip_tgt))
