"""The ceiling's frames: every frame of some CLEVR-style videos, resized whole to the encoder's
input side, with the targets its heads are trained on, and the left-right flip that mirrors both.

    frames = load_frames(data, data.split("train"), side=64, patch=8)
    x, t = flip_batch(normalise(frames.images[idx]), targets(frames, idx), grid=3, which=flip)

Positions are each colour slot's pixel centre normalised to (x / W - 0.5) / POSITION_SCALE (about
unit variance); `patch_colour` names, per patch, 1 + the colour of the object centred in it (0 for
none). The training that uses them is `crobo.evaluation.ceiling`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from crobo.data.device_views import resize_then_crop
from crobo.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from crobo.errors import DataError
from crobo.evaluation.clevr_targets import ClevrSet, VideoTargets
from crobo.evaluation.clips import iter_chunks, prefetch

POSITION_SCALE = 0.25  # normalised coordinates in [0, 1] -> (p - 0.5) / 0.25


@dataclass
class Frames:
    """Every frame of some videos, resized, with its targets (n frames)."""

    images: torch.Tensor  # (n, 3, S, S) uint8
    positions: torch.Tensor  # (n, 2S) float, normalised as POSITION_SCALE says, 0 where absent
    valid: torch.Tensor  # (n, 2S) bool
    grid_colour: torch.Tensor  # (n, G*G) int64
    grid_shape: torch.Tensor  # (n, G*G) int64
    count: torch.Tensor  # (n,) int64
    patch_colour: torch.Tensor  # (n, N) int64, 0 = no object centred in the patch, 1 + colour

    def __len__(self) -> int:
        return len(self.images)


def resize_frames(stack: np.ndarray, side: int) -> torch.Tensor:
    """(T, H, W, 3) uint8 -> (T, 3, side, side) uint8: the whole frame resized as the probe's
    encoders see it (FrozenEncoder with crop = resize = side: PIL's antialiased bicubic, restated
    in crobo.data.device_views), so a ceiling trains on the pixels its probe is asked about."""
    x = torch.from_numpy(np.ascontiguousarray(stack))  # (T, H, W, 3)
    out = resize_then_crop(x, (side, side), (0, 0, side, side), "bicubic")  # (T, side, side, 3)
    return out.to(torch.uint8).permute(0, 3, 1, 2).contiguous()  # (T, 3, side, side)


def centre_cells(pixels: np.ndarray, valid: np.ndarray, grid: int, width: int, height: int):
    """(n, S, 2) slot centres, (n, S) valid -> (n, grid*grid) int: 1 + the slot (colour) of the
    object centred in each cell (the lowest slot where several are), 0 for none."""
    n, S = valid.shape
    col = np.clip((np.nan_to_num(pixels[..., 0]) / width * grid).astype(int), 0, grid - 1)
    row = np.clip((np.nan_to_num(pixels[..., 1]) / height * grid).astype(int), 0, grid - 1)
    out = np.zeros((n, grid * grid), np.int64)
    for k in reversed(range(S)):  # lower slots written last win
        rows = np.flatnonzero(valid[:, k])
        out[rows, row[rows, k] * grid + col[rows, k]] = k + 1
    return out


def load_frames(data: ClevrSet, videos: list[VideoTargets], side: int, patch: int) -> Frames:
    """Decode every frame of the videos (a loader thread) and gather their targets."""
    clips = [v.clip for v in videos]
    images: list[torch.Tensor] = [torch.zeros(0, 3, side, side, dtype=torch.uint8)]
    parts: list[torch.Tensor] = []
    skipped: list[tuple[str, str]] = []
    chunks = iter_chunks(clips, 0, 64, 0, lambda s: {"x": resize_frames(s, side)}, skipped)
    for chunk in prefetch(chunks):
        if len(chunk.frames):
            parts.append(chunk.extra["x"])
        if chunk.last:
            v = videos[chunk.clip]
            got = sum(len(p) for p in parts)
            if got != len(v.count):
                raise DataError(
                    f"{v.clip.path}: {got} frames decoded, its labels describe {len(v.count)}; "
                    "regenerate the set with `crobo data clevr`"
                )
            images += parts
            parts = []
    if skipped:
        raise DataError(f"{skipped[0][0]} could not be read ({skipped[0][1]})")
    W, H = data.width, data.height
    pix = np.concatenate([v.pixels for v in videos]) / np.array([W, H])  # (n, S, 2) in [0, 1]
    valid = np.concatenate([v.valid for v in videos])  # (n, S)
    pos = np.where(valid[..., None], (np.nan_to_num(pix) - 0.5) / POSITION_SCALE, 0.0)
    return Frames(
        torch.cat(images),
        torch.from_numpy(pos.reshape(len(pos), -1)).float(),
        torch.from_numpy(np.repeat(valid, 2, axis=1)),
        torch.from_numpy(np.concatenate([v.cell_color for v in videos])),
        torch.from_numpy(np.concatenate([v.cell_shape for v in videos])),
        torch.from_numpy(np.concatenate([v.count for v in videos])),
        torch.from_numpy(
            centre_cells(np.concatenate([v.pixels for v in videos]), valid, side // patch, W, H)
        ),
    )


def mirrored(grid: int) -> torch.Tensor:
    """Cell indices of a row-major grid mirrored left-right (column c -> grid-1-c)."""
    return torch.arange(grid * grid).reshape(grid, grid).flip(1).reshape(-1)


def flip_batch(x: torch.Tensor, t: dict[str, torch.Tensor], grid: int, which: torch.Tensor):
    """Mirror the frames `which` (B,) bool left-right with their labels: x -> W - x (normalised:
    -x), grid and patch columns c -> G-1-c."""
    x = torch.where(which[:, None, None, None], x.flip(-1), x)
    pos = t["positions"].clone()  # (B, 2S) x, y per slot
    pos[which, 0::2] = -pos[which, 0::2]
    out = dict(t, positions=pos)
    for key in ("grid_colour", "grid_shape", "patch_colour"):
        if key in t:
            cells = mirrored(grid if key != "patch_colour" else round(t[key].shape[1] ** 0.5))
            out[key] = torch.where(which[:, None], t[key][:, cells], t[key])
    return x, out


def normalise(images: torch.Tensor) -> torch.Tensor:
    """(B, 3, S, S) uint8 -> ImageNet-normalised float."""
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (images.float() / 255.0 - mean) / std


def targets(frames: Frames, idx: torch.Tensor) -> dict[str, torch.Tensor]:
    return {
        "positions": frames.positions[idx],
        "valid": frames.valid[idx],
        "grid_colour": frames.grid_colour[idx],
        "grid_shape": frames.grid_shape[idx],
        "count": frames.count[idx],
        "patch_colour": frames.patch_colour[idx],
    }
