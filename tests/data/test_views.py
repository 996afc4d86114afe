import numpy as np
import pytest
from PIL import Image

from crobo.data.views import ViewConfig, ViewSampler, crop_resize, random_resized_box
from crobo.errors import ConfigError


def inside(inner, outer):
    top, left, h, w = inner
    T, L, H, W = outer
    return top >= T and left >= L and top + h <= T + H and left + w <= L + W


def test_local_box_inside_global_box_and_scales_in_range():
    sampler = ViewSampler(ViewConfig(target="crop"), 32)
    rng = np.random.default_rng(0)
    for _ in range(500):
        H, W = int(rng.integers(120, 400)), int(rng.integers(120, 400))
        g, loc = sampler.boxes(H, W, rng)
        assert inside(g, (0, 0, H, W))
        assert inside(loc, g)
        # area shares within the ranges, up to the rounding of box sides
        g_share = g[2] * g[3] / (H * W)
        l_share = loc[2] * loc[3] / (g[2] * g[3])
        assert 0.5 - 0.03 <= g_share <= 1.0 + 1e-9 or g == (
            (H - g[2]) // 2,
            (W - g[3]) // 2,
            g[2],
            g[3],
        )
        assert 0.3 - 0.05 <= l_share <= 0.6 + 0.05
        assert 3 / 4 - 0.1 <= loc[3] / loc[2] <= 4 / 3 + 0.1


def test_random_resized_box_falls_back_to_a_centred_box():
    rng = np.random.default_rng(0)
    # a 1000 x 10 strip cannot hold a box of aspect >= 3/4 and area >= 90%: centred fallback
    top, _, h, w = random_resized_box(1000, 10, (0.9, 1.0), (3 / 4, 4 / 3), rng)
    assert (h, w) == (13, 10) and top == (1000 - 13) // 2


def gradient_frame(H=180, W=240):
    """A frame whose every pixel is distinct: red grows with x, green with y."""
    yy, xx = np.mgrid[0:H, 0:W]
    return np.stack([xx * 255 // (W - 1), yy * 255 // (H - 1), (xx + yy) % 256], axis=-1).astype(
        np.uint8
    )


@pytest.mark.parametrize("flip", [False, True])
def test_shared_flip_keeps_the_local_view_a_subregion_on_pixels(flip):
    frame = gradient_frame()
    cfg = ViewConfig(target="crop", flip_prob=1.0 if flip else 0.0)
    pair = ViewSampler(cfg, 64)(frame, None, np.random.default_rng(3))
    assert pair.flipped == (flip, flip)
    gt, gl, gh, gw = pair.source_box
    lt, ll, lh, lw = pair.target_box
    # where the local box lies in the (possibly mirrored) global view, in output pixels
    sy, sx = 64 / gh, 64 / gw
    y0, y1 = (lt - gt) * sy, (lt - gt + lh) * sy
    x0, x1 = (ll - gl) * sx, (ll - gl + lw) * sx
    if flip:
        x0, x1 = 64 - x1, 64 - x0
    region = Image.fromarray(pair.source).resize((64, 64), Image.BICUBIC, box=(x0, y0, x1, y1))
    err = np.abs(np.asarray(region).astype(float) - pair.target.astype(float)).mean()
    assert err < 6.0, err
    # and the red channel runs the way the flip says
    row = pair.target[32, :, 0].astype(int)
    assert (row[-1] < row[0]) == flip


def test_independent_flip_can_disagree():
    sampler = ViewSampler(ViewConfig(flip_mode="independent"), 16)
    rng = np.random.default_rng(0)
    flips = {sampler.flips(rng) for _ in range(200)}
    assert (True, False) in flips and (False, True) in flips
    shared = ViewSampler(ViewConfig(flip_mode="shared"), 16)
    assert {shared.flips(rng) for _ in range(200)} == {(True, True), (False, False)}


def test_later_frame_uses_the_same_region_of_both_frames():
    """ToBo's bug cropped the second frame elsewhere; here both crops cover the same region."""
    frame = gradient_frame()
    later = frame.copy()
    sampler = ViewSampler(ViewConfig(target="later_frame", flip_prob=0.5), 48)
    rng = np.random.default_rng(7)
    for _ in range(20):
        pair = sampler(frame, later, rng)
        assert pair.source_box == pair.target_box
        np.testing.assert_array_equal(
            pair.source, pair.target
        )  # identical frames -> identical views


def test_frame_target_is_the_source_view_and_later_targets_need_a_frame():
    frame = gradient_frame()
    pair = ViewSampler(ViewConfig(target="frame"), 32)(frame, None, np.random.default_rng(0))
    np.testing.assert_array_equal(pair.source, pair.target)
    with pytest.raises(ValueError, match="later frame"):
        ViewSampler(ViewConfig(target="later_crop"), 32)(frame, None, np.random.default_rng(0))


def test_crop_resize_shape_and_content():
    frame = gradient_frame()
    out = crop_resize(frame, (10, 20, 100, 100), 50, flip=False)
    assert out.shape == (50, 50, 3) and out.dtype == np.uint8
    assert abs(int(out[0, 0, 0]) - int(frame[10, 20, 0])) <= 3


@pytest.mark.parametrize("target", ["crop", "later_crop"])
def test_cropmae_local_crop_is_cut_from_the_resized_global_view(target):
    """CropMAE data/util/CropMAEStrategies.py line 54, GlobalToLocal._create_views: img_local =
    self.crop_local(img_global); bilinear is misc/util.py line 63's --interpolation_method."""
    frame = gradient_frame()
    later = frame[:, ::-1].copy()  # a different later frame
    cfg = ViewConfig(target=target, local_from="global_view", interpolation="bilinear",
                     flip_prob=0.0)  # fmt: skip
    sampler = ViewSampler(cfg, 48)
    pair = sampler(frame, later, np.random.default_rng(5))
    g, local = sampler.boxes(*frame.shape[:2], np.random.default_rng(5))  # the same draws
    np.testing.assert_array_equal(pair.source, crop_resize(frame, g, 48, False, "bilinear"))
    tgt_frame = later if target == "later_crop" else frame
    view = crop_resize(tgt_frame, g, 48, False, "bilinear")
    np.testing.assert_array_equal(pair.target, crop_resize(view, local, 48, False, "bilinear"))
    # the reported target box is the local box mapped back into the frame, inside the global box
    assert inside(pair.target_box, (g[0] - 1, g[1] - 1, g[2] + 2, g[3] + 2))


def test_cropmae_views_flip_on_their_own():
    """CropMAEStrategies.py line 34: T2.RandomHorizontalFlip in self.transforms, which
    _process_views applies to each view on its own."""
    cfg = ViewConfig(local_from="global_view", flip_mode="independent", flip_prob=0.5)
    sampler = ViewSampler(cfg, 32)
    rng = np.random.default_rng(0)
    frame = gradient_frame()
    flips = {sampler(frame, None, rng).flipped for _ in range(40)}
    assert flips == {(False, False), (False, True), (True, False), (True, True)}


def test_local_from_global_view_needs_a_crop_target():
    with pytest.raises(ConfigError, match="has none"):
        ViewConfig(target="later_frame", local_from="global_view")


def textured_frame(H, W, seed=0):
    """Random texture: every neighbourhood differs, so a filter that reads one pixel beyond a
    box's border changes the result."""
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


def official_pair(frame, g, local, flip, size):
    """The official CroBo recipe restated with PIL (KoreanChirs/CroBo
    pretraining/util/kinetics_mfmae.py, CroBoCrop.__call__): torchvision's resized_crop on a
    PIL image crops, then resizes bicubic; the local box is in the resized global view's pixels;
    both views are mirrored together at the end."""

    def resized_crop(img, box):
        top, left, h, w = box
        return img.crop((left, top, left + w, top + h)).resize((size, size), Image.BICUBIC)

    global_crop = resized_crop(Image.fromarray(frame), g)
    local_crop = resized_crop(global_crop, local)
    if flip:
        global_crop = global_crop.transpose(Image.FLIP_LEFT_RIGHT)
        local_crop = local_crop.transpose(Image.FLIP_LEFT_RIGHT)
    return np.asarray(global_crop), np.asarray(local_crop)


@pytest.mark.parametrize("shape", [(256, 456), (224, 298), (360, 640), (128, 128), (480, 270)])
def test_crobo_views_equal_the_official_recipe_pixel_for_pixel(shape):
    from crobo.config import load_config

    cfg = load_config("crobo_vits16").views
    assert (cfg.local_from, cfg.resize_mode, cfg.flip_mode) == (
        "global_view",
        "crop_first",
        "shared",
    )
    frame = textured_frame(*shape, seed=shape[0])
    sampler = ViewSampler(cfg, 224)
    flips_seen = set()
    for seed in range(6):
        rng = np.random.default_rng(seed)
        pair = sampler(frame, None, rng)
        replay = np.random.default_rng(seed)  # the same draws: boxes first, then the flip
        g, local = sampler.boxes(*shape, replay)
        flip, _ = sampler.flips(replay)
        assert pair.flipped == (flip, flip)
        flips_seen.add(flip)
        source, target = official_pair(frame, g, local, flip, 224)
        np.testing.assert_array_equal(pair.source, source)
        np.testing.assert_array_equal(pair.target, target)
    assert flips_seen == {False, True}


def test_box_filter_reads_beyond_the_box_and_crop_first_does_not():
    frame = textured_frame(120, 160)
    box = (30, 40, 50, 70)
    first = crop_resize(frame, box, 32, False, resize_mode="crop_first")
    window = crop_resize(frame, box, 32, False, resize_mode="box_filter")
    # crop_first depends only on the pixels inside the box
    outside = frame.copy()
    outside[:30] = outside[80:] = 0
    outside[:, :40] = outside[:, 110:] = 0
    np.testing.assert_array_equal(crop_resize(outside, box, 32, False), first)
    assert not np.array_equal(
        crop_resize(outside, box, 32, False, resize_mode="box_filter"), window
    )
    assert np.abs(first.astype(int) - window.astype(int)).max() > 10
    with pytest.raises(ConfigError, match="resize_mode"):
        ViewConfig(resize_mode="nearest")
