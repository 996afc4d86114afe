"""data.crops device: Pillow's crop-then-resize restated as batched matrices, checked on the CPU
against the Pillow views of the same draws."""

import numpy as np
import pytest
import torch
from test_torch_views import textured

from crobo.data.device_views import FrameDataset, cut_batch, resample_weights
from crobo.data.views import ViewConfig, ViewSampler
from crobo.errors import ConfigError


def test_weights_are_pillows_filters() -> None:
    same = resample_weights(torch.tensor([3]), torch.tensor([8]), 8, 16, "bicubic")[0]
    assert torch.equal(same, torch.eye(16, dtype=torch.float64)[3:11])  # 8 -> 8: a copy
    half = resample_weights(torch.tensor([0]), torch.tensor([8]), 4, 8, "bilinear")[0]
    assert torch.allclose(half.sum(1), torch.ones(4, dtype=torch.float64))
    assert torch.allclose(half[0, :3], torch.tensor([3 / 7, 3 / 7, 1 / 7], dtype=torch.float64))


@pytest.mark.parametrize(
    "cfg",
    [
        ViewConfig(target="crop", local_from="global_view"),  # the official CroBo views
        ViewConfig(target="crop"),
        ViewConfig(target="crop", interpolation="bilinear", flip_mode="independent"),
    ],
)
def test_device_crops_equal_the_pillow_views(cfg: ViewConfig) -> None:
    views, S = ViewSampler(cfg, 64), 64
    sizes = [(120, 160), (96, 168), (120, 120), (120, 64)]  # frames of several sizes in one batch
    frames, boxes, flips, want = [], [], [], []
    for k in range(9):
        frame = textured(k, *sizes[k % 4])
        want.append(views(frame, None, np.random.default_rng(k)))
        rng = np.random.default_rng(k)
        boxes.append(views.boxes(*frame.shape[:2], rng))
        flips.append(views.flips(rng))
        frames.append(frame)
    canvas = np.zeros((9, 128, 176, 3), np.uint8)
    for k, frame in enumerate(frames):
        canvas[k, : frame.shape[0], : frame.shape[1]] = frame
    source, target = cut_batch(
        torch.from_numpy(canvas), torch.tensor(boxes), torch.tensor(flips), cfg, S
    )
    for got, key in ((source, "source"), (target, "target")):
        ref = np.stack([getattr(p, key) for p in want]).astype(int)
        d = np.abs(got.numpy().astype(int) - ref)
        # measured here: mean 0, max 0 (the tolerance stated: 1 grey level)
        assert got.dtype == torch.uint8 and d.max() <= 1 and d.mean() < 0.01, (d.mean(), d.max())


def test_frame_dataset_draws_the_cpu_datasets_boxes(array_source) -> None:
    from crobo.data.dataset import PretrainDataset

    cfg = ViewConfig(target="crop", local_from="global_view")
    cpu = PretrainDataset(array_source(), ViewSampler(cfg, 32), 2, 4, seed=3)
    frames = FrameDataset(cpu, canvas=(48, 64))
    a, b = cpu[(1, 5)], frames[(1, 5)]
    assert torch.equal(a["noise"], b["noise"]) and b["frames"].shape == (2, 48, 64, 3)
    source, target = cut_batch(b["frames"], b["boxes"], b["flips"], cfg, 32)
    assert (source.int() - a["source"].int()).abs().max() <= 1
    assert (target.int() - a["target"].int()).abs().max() <= 1


def test_device_crops_are_for_crop_targets() -> None:
    with pytest.raises(ConfigError, match="crop targets"):
        cut_batch(
            torch.zeros(1, 8, 8, 3, dtype=torch.uint8),
            torch.zeros(1, 2, 4, dtype=torch.int64),
            torch.zeros(1, 2, dtype=torch.bool),
            ViewConfig(target="later_frame"),
            8,
        )
