"""data.crops torch: the Pillow sampler's boxes and flips, torch's pixels, within 2 grey levels."""

import numpy as np
import pytest

from crobo.data.torch_views import TorchViewSampler
from crobo.data.views import ViewConfig, ViewSampler
from crobo.errors import ConfigError


def textured(seed: int, height: int = 120, width: int = 160) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (height // 4, width // 4, 3)).repeat(4, 0).repeat(4, 1)
    noise = rng.integers(-40, 40, (height, width, 3))
    return np.clip(small + noise, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    "cfg",
    [
        ViewConfig(target="crop", local_from="global_view"),  # the official CroBo views
        ViewConfig(target="crop", interpolation="bilinear", flip_mode="independent"),
        ViewConfig(target="later_crop"),
        ViewConfig(target="later_frame"),
        ViewConfig(target="frame"),
    ],
)
def test_torch_views_match_pillow_within_two_grey_levels(cfg: ViewConfig) -> None:
    pil, fast = ViewSampler(cfg, 64), TorchViewSampler(cfg, 64)
    diffs = []
    for k in range(12):
        frame, later = textured(k), textured(k + 100)
        a = pil(frame, later, np.random.default_rng(k))
        b = fast(frame, later, np.random.default_rng(k))
        assert (a.source_box, a.target_box, a.flipped) == (b.source_box, b.target_box, b.flipped)
        assert b.source.shape == b.target.shape == (64, 64, 3) and b.source.dtype == np.uint8
        for x, y in ((a.source, b.source), (a.target, b.target)):
            diffs.append(np.abs(x.astype(int) - y.astype(int)))
    d = np.stack(diffs)
    # measured here: mean 0.004-0.007 grey levels, max 2 (under 1% of values differ at all)
    assert d.max() <= 2 and d.mean() < 0.03, (d.mean(), d.max())


def test_torch_views_refuse_pillows_box_filter() -> None:
    with pytest.raises(ConfigError, match="crop_first"):
        TorchViewSampler(ViewConfig(resize_mode="box_filter"), 32)
