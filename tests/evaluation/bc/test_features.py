import numpy as np
import pytest
from standin_encoder import StandInEncoder, make_wide

from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.dmc_demos import load_demos
from crobo.evaluation.bc.features import (
    ImageFeaturizer,
    cached_features,
    flare_fuse,
    load_featurizer,
)


def test_flare_fusion_of_a_known_history():
    e = np.array([[1.0, 10.0], [2.0, 20.0], [4.0, 40.0]], dtype=np.float32)  # (T=3, D=2)
    x = flare_fuse(e, 3)
    assert x.shape == (3, 6)
    np.testing.assert_allclose(x[0], [0, 0, 0, 0, 1, 10])  # history filled with e(0) at reset
    np.testing.assert_allclose(x[1], [0, 0, 1, 10, 2, 20])
    np.testing.assert_allclose(x[2], [1, 10, 2, 20, 4, 40])  # [e1-e0, e2-e1, e2]
    np.testing.assert_allclose(flare_fuse(e, 1), e)


def test_cache_is_reused_on_a_second_run(reacher_demos, tmp_path):
    demos = load_demos(reacher_demos)
    encoder = StandInEncoder(32)
    feat = ImageFeaturizer(encoder, "py:standin_encoder:make", batch_size=16)
    first = [cached_features(feat, d, tmp_path) for d in demos]
    calls = encoder.calls
    assert calls == 3 * 2 and encoder.frames == 90  # 30 frames per demo in batches of 16
    second = [cached_features(feat, d, tmp_path) for d in demos]
    assert encoder.calls == calls  # nothing re-encoded
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
        assert a.shape == (30, 32)


def test_feature_size_mismatch_is_an_error_and_keeps_the_cache(reacher_demos, tmp_path):
    demos = load_demos(reacher_demos)
    cached_features(ImageFeaturizer(StandInEncoder(32), "a"), demos[0], tmp_path)
    before = sorted(p.name for p in (tmp_path / "standin-32-0").iterdir())
    wide = ImageFeaturizer(make_wide(), "b")  # same cache_key, 16-d
    with pytest.raises(DataError, match="16-d"):
        cached_features(wide, demos[0], tmp_path)
    with pytest.raises(DataError, match="16-d"):
        cached_features(wide, demos[1], tmp_path)
    assert sorted(p.name for p in (tmp_path / "standin-32-0").iterdir()) == before


def test_encoder_specs():
    assert load_featurizer("py:standin_encoder:make").dim == 32
    assert load_featurizer("state").uses_frames is False
    with pytest.raises(ConfigError, match="cannot import"):
        load_featurizer("py:no_such_module:make")
    with pytest.raises(ConfigError, match="py:package.module:function"):
        load_featurizer("py:nomodule")
