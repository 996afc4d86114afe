"""Crops cut on the training device (`data.crops: device`): the loader decodes frames and draws
the boxes, the device cuts every view of a micro-batch in one batched resampling.

The loader's CPU work per view pair is then one frame read and decode and a few random draws;
the two crops and resizes (most of a prepared frame's cost on a CPU, benchmarks/
loader_vs_official.py) move to the device. The boxes and flips are drawn by ViewSampler's own
methods from the sample's rng in the same order as on the CPU, so a sample has the same boxes
wherever it is cut.

The resampling is Pillow's, restated as matrices: for each output pixel, Pillow's antialiased
filter weights (bicubic a = -0.5 or bilinear, support widened by the downscale factor, normalised,
rounded to its 22-bit fixed point) over the pixels inside the box; two passes, each rounded and
clipped to uint8, in Pillow's order (horizontal first, or with Pillow >= 13 vertical first
where the height shrinks by more than twice as many pixels as the width). Each pass is one batched
matmul over the micro-batch, in float64 so TF32 settings do not change it; it is within 1 grey
level of Pillow's crop-then-resize (tests/data/test_device_views.py measures it on the CPU).
Frames of a micro-batch are padded to the shard index's largest frame. `resize_then_crop` is the
same restatement for a whole-image resize then a crop (the frozen encoders' protocol transform,
`crobo.encoders.protocol_view`).

    loader: FrameDataset(dataset)[key] -> frames (R, Hc, Wc, 3) uint8, boxes, flips, noise
    device: source, target = cut_batch(frames, boxes, flips, cfg.views, 224)  # (B, S, S, 3) uint8
"""

from __future__ import annotations

import numpy as np
import PIL
import torch

from crobo.data.dataset import PretrainDataset
from crobo.data.views import ViewConfig
from crobo.errors import ConfigError

PRECISION_BITS = 32 - 8 - 2  # Pillow's fixed point for 8-bit images (Resample.c)
PILLOW_ORDERS_PASSES = int(PIL.__version__.split(".")[0]) >= 13


def _bicubic(x: torch.Tensor) -> torch.Tensor:
    a, x = -0.5, x.abs()
    near = ((a + 2.0) * x - (a + 3.0)) * x * x + 1
    far = (((x - 5.0) * x + 8.0) * x - 4.0) * a
    return torch.where(x < 1, near, torch.where(x < 2, far, torch.zeros_like(x)))


def _bilinear(x: torch.Tensor) -> torch.Tensor:
    return (1 - x.abs()).clamp(min=0)


FILTERS = {"bicubic": (_bicubic, 2.0), "bilinear": (_bilinear, 1.0)}


def resample_weights(
    start: torch.Tensor, length: torch.Tensor, size: int, canvas: int, interpolation: str
) -> torch.Tensor:
    """(B, size, canvas) float64: row o holds Pillow's weights of input pixels for output pixel o
    when the span [start, start + length) of each sample is resized to `size` pixels."""
    filt, support0 = FILTERS[interpolation]
    start, length = start.to(torch.float64)[:, None, None], length.to(torch.float64)[:, None, None]
    scale = length / size  # (B, 1, 1)
    filterscale = scale.clamp(min=1.0)
    support = support0 * filterscale
    out = torch.arange(size, dtype=torch.float64, device=start.device)[None, :, None]  # (1, S, 1)
    center = (out + 0.5) * scale  # in the span's pixels
    # Pillow's window: (int)(center -/+ support + 0.5), clipped to the span
    low = torch.clamp(torch.trunc(center - support + 0.5), min=0)
    high = torch.minimum(torch.trunc(center + support + 0.5), length)
    pixel = torch.arange(canvas, dtype=torch.float64, device=start.device)[None, None, :] - start
    inside = (pixel >= low) & (pixel < high)  # (B, S, canvas)
    weights = torch.where(inside, filt((pixel - center + 0.5) / filterscale), 0.0)
    weights = weights / weights.sum(-1, keepdim=True)
    return torch.round(weights * (1 << PRECISION_BITS)) / (1 << PRECISION_BITS)


def _round_clip(x: torch.Tensor) -> torch.Tensor:
    return torch.floor(x + 0.5).clamp_(0, 255)


def vertical_first(height, width, size, size_x=None):
    """Pillow's pass order (ImagingResampleInner, Pillow >= 13): the vertical pass first when the
    height shrinks by more than twice as many pixels as the width; before 13, never. The order
    matters: each pass rounds and clips to uint8. Takes ints or tensors; the output is `size`
    high and `size_x` (default `size`) wide."""
    size_x = size if size_x is None else size_x
    if not PILLOW_ORDERS_PASSES:
        return height < 0  # False, as a tensor where given tensors
    return (height - size > 0) & (height - size > 2 * (width - size_x))


def resize_boxes(
    images: torch.Tensor, boxes: torch.Tensor, size: int, interpolation: str
) -> torch.Tensor:
    """(B, H, W, 3) uint8 or float64 and (B, 4) boxes (top, left, h, w) -> (B, size, size, 3)
    float64 of whole grey levels: each box cut out and resized as Pillow's crop then resize."""
    B, H, W, _ = images.shape
    x = images.to(torch.float64)
    wx = resample_weights(boxes[:, 1], boxes[:, 3], size, W, interpolation)  # (B, S, W)
    wy = resample_weights(boxes[:, 0], boxes[:, 2], size, H, interpolation)  # (B, S, H)
    out = torch.empty(B, size, size, 3, dtype=torch.float64, device=images.device)
    late = vertical_first(boxes[:, 2], boxes[:, 3], size)  # (B,) bool
    for group, passes in ((~late, _horizontal_first), (late, _vertical_first)):
        if group.any():
            out[group] = passes(x[group], wx[group], wy[group])
    return out


def _horizontal_first(x: torch.Tensor, wx: torch.Tensor, wy: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) with wx (B or 1, Sx, W), wy (B or 1, Sy, H) -> (B, Sy, Sx, 3)."""
    B, H, W, _ = x.shape
    Sx, Sy = wx.shape[1], wy.shape[1]
    # (B, Sx, W) @ (B, W, H*3) -> (B, Sx, H, 3) -> (B, H, Sx, 3)
    rows = torch.matmul(wx, x.permute(0, 2, 1, 3).reshape(B, W, H * 3))
    rows = _round_clip(rows).reshape(B, Sx, H, 3).permute(0, 2, 1, 3)
    # (B, Sy, H) @ (B, H, Sx*3) -> (B, Sy, Sx, 3)
    return _round_clip(torch.matmul(wy, rows.reshape(B, H, Sx * 3))).reshape(B, Sy, Sx, 3)


def _vertical_first(x: torch.Tensor, wx: torch.Tensor, wy: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) with wx (B or 1, Sx, W), wy (B or 1, Sy, H) -> (B, Sy, Sx, 3)."""
    B, H, W, _ = x.shape
    Sx, Sy = wx.shape[1], wy.shape[1]
    # (B, Sy, H) @ (B, H, W*3) -> (B, Sy, W, 3)
    cols = _round_clip(torch.matmul(wy, x.reshape(B, H, W * 3))).reshape(B, Sy, W, 3)
    # (B, Sx, W) @ (B, W, Sy*3) -> (B, Sx, Sy, 3) -> (B, Sy, Sx, 3)
    out = torch.matmul(wx, cols.permute(0, 2, 1, 3).reshape(B, W, Sy * 3))
    return _round_clip(out).reshape(B, Sx, Sy, 3).permute(0, 2, 1, 3)


def resize_then_crop(
    images: torch.Tensor,
    size: tuple[int, int],
    box: tuple[int, int, int, int],
    interpolation: str = "bicubic",
) -> torch.Tensor:
    """(B, H, W, 3) uint8 or float64 of whole grey levels -> (B, h, w, 3) float64 of whole grey
    levels: Pillow's resize of each whole image to `size` (height, width), then the box (top,
    left, h, w) of the result, as torchvision's Resize then CenterCrop do on PIL images. Only
    the box is computed: a pass gives each output pixel from its own row of weights, so the rows
    of the box's pixels are all it needs; the pass order is that of the whole resize."""
    B, H, W, _ = images.shape
    (out_h, out_w), (top, left, h, w) = size, box
    x = images.to(torch.float64)
    if (out_h, out_w) == (H, W):  # torchvision hands the image on unresized (functional.resize)
        return x[:, top : top + h, left : left + w]
    zero = torch.zeros(1, dtype=torch.int64, device=images.device)
    wy = resample_weights(zero, zero + H, out_h, H, interpolation)[:, top : top + h]  # (1, h, H)
    wx = resample_weights(zero, zero + W, out_w, W, interpolation)[:, left : left + w]  # (1, w, W)
    passes = _vertical_first if vertical_first(H, W, out_h, out_w) else _horizontal_first
    (y0, y1), (x0, x1) = _support(wy), _support(wx)  # the input pixels the box reads
    return passes(x[:, y0:y1, x0:x1], wx[..., x0:x1], wy[..., y0:y1])


def _support(weights: torch.Tensor) -> tuple[int, int]:
    """[first, last + 1) of the input pixels with a nonzero weight in (1, S, N) weights."""
    used = torch.nonzero(weights.ne(0).any(dim=1)[0])[:, 0]
    return int(used[0]), int(used[-1]) + 1


def check_device_views(cfg: ViewConfig) -> None:
    if cfg.target != "crop" or cfg.resize_mode != "crop_first":
        raise ConfigError(
            "data.crops device cuts crop targets (views.target crop, views.resize_mode "
            f"crop_first); views.target '{cfg.target}' with resize_mode '{cfg.resize_mode}' "
            "needs data.crops pil or torch"
        )


def cut_batch(
    frames: torch.Tensor, boxes: torch.Tensor, flips: torch.Tensor, cfg: ViewConfig, size: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The view pairs of a batch of frames, on the frames' device.

    Args:
        frames: (B, Hc, Wc, 3) uint8, each frame at the top left of its padded canvas.
        boxes: (B, 2, 4) int, the source and target boxes as ViewSampler.boxes draws them (with
            views.local_from global_view the target box is in the global view's pixels).
        flips: (B, 2) bool, the source and target flips.
    Returns:
        source, target: (B, size, size, 3) uint8.
    """
    check_device_views(cfg)
    mode = cfg.interpolation
    boxes = boxes.to(frames.device)
    source = resize_boxes(frames, boxes[:, 0], size, mode)  # (B, S, S, 3), unflipped
    if cfg.local_from == "global_view":
        target = resize_boxes(source, boxes[:, 1], size, mode)
    else:
        target = resize_boxes(frames, boxes[:, 1], size, mode)
    flips = flips.to(frames.device)[:, :, None, None, None]  # (B, 2, 1, 1, 1)
    source = torch.where(flips[:, 0], source.flip(2), source)
    target = torch.where(flips[:, 1], target.flip(2), target)
    return source.to(torch.uint8), target.to(torch.uint8)


class FrameDataset:
    """A PretrainDataset whose samples are frames and boxes, for crops cut on the device.

    Every draw is the CPU dataset's (the same rng, the same order: frames, then per repeat the
    boxes and the flips, then the mask noise). Frames are padded to `canvas` (H, W); the shard
    source gives it from its index (`ShardSource.largest_frame`).
    """

    def __init__(self, dataset: PretrainDataset, canvas: tuple[int, int]) -> None:
        check_device_views(dataset.views.cfg)
        self.dataset, self.canvas = dataset, canvas
        self.source, self.views = dataset.source, dataset.views

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: tuple[int, int]) -> dict[str, torch.Tensor]:
        ds = self.dataset
        pass_index, index = key
        rng = np.random.default_rng([ds.seed, pass_index, index])
        bad_before = len(getattr(ds.source, "bad", ()))
        frames = ds.source.read(index, rng, ds.repeats, ds.gap)
        skipped = len(getattr(ds.source, "bad", ())) - bad_before
        Hc, Wc = self.canvas
        canvas = np.zeros((ds.repeats, Hc, Wc, 3), np.uint8)  # (R, Hc, Wc, 3)
        boxes = np.zeros((ds.repeats, 2, 4), np.int32)
        flips = np.zeros((ds.repeats, 2), bool)
        for r, (frame, _) in enumerate(frames):
            H, W = frame.shape[:2]
            if H > Hc or W > Wc:
                raise ValueError(f"a {W}x{H} frame does not fit the {Wc}x{Hc} canvas")
            canvas[r, :H, :W] = frame
            boxes[r] = self.views.boxes(H, W, rng)
            flips[r] = self.views.flips(rng)
        noise = rng.random((ds.repeats, ds.num_patches), dtype=np.float32)  # (R, N)
        return {
            "frames": torch.from_numpy(canvas),
            "boxes": torch.from_numpy(boxes),
            "flips": torch.from_numpy(flips),
            "noise": torch.from_numpy(noise),
            "skipped": torch.tensor(skipped),
        }


def views_of(batch: dict[str, torch.Tensor], cfg: ViewConfig, size: int) -> dict:
    """A flattened FrameDataset batch ((B, ...) per view pair) with its views cut: the keys a
    PretrainDataset batch has (source, target, noise)."""
    source, target = cut_batch(batch["frames"], batch["boxes"], batch["flips"], cfg, size)
    return {"source": source, "target": target, "noise": batch["noise"]}


def canvas_for(source) -> tuple[int, int]:
    """(H, W) that holds every frame of a shard source (RobustSource-wrapped or not)."""
    inner = getattr(source, "source", source)
    largest = getattr(inner, "largest_frame", None)
    if largest is None:
        raise ConfigError(
            "data.crops device pads frames to the largest one, which the shard index knows: use "
            "data.source shards (crobo data prepare --format shards)"
        )
    return largest
