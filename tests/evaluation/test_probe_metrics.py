import numpy as np
import pytest
from clevr_writer import write_clevr_set

from crobo.errors import CroboError
from crobo.evaluation.clevr_targets import load_clevr_set
from crobo.evaluation.intervals import per_video_sums, ratio_interval
from crobo.evaluation.linear_probe import fit_regression
from crobo.evaluation.mlp_probe import fit_mlp_classifier, fit_mlp_regression
from crobo.evaluation.probe_metrics import (
    FLAT,
    effective_rank,
    flat_metrics,
    probe_features,
    r2,
    validation_set,
)


def test_the_interval_is_over_videos_and_brackets_the_pooled_figure():
    rng = np.random.default_rng(0)
    videos, frames = 40, 5
    groups = np.repeat(np.arange(videos), frames)
    err = rng.uniform(0, 1, (videos * frames, 4))
    dev = err + rng.uniform(0, 2, err.shape)
    num, den = per_video_sums(err, groups, videos), per_video_sums(dev, groups, videos)
    est, lo, hi = ratio_interval(num, den, complement=True)
    assert est == pytest.approx(1 - err.sum() / dev.sum())  # the pooled R^2, frame by frame
    assert lo < est < hi and hi - lo < 0.2
    # a video repeated many times adds frames, not evidence: the interval does not shrink
    _, lo4, hi4 = ratio_interval(np.repeat(num, 4) / 4, np.repeat(den, 4) / 4, complement=True)
    assert hi4 - lo4 < hi - lo  # 4x the videos -> narrower
    same = ratio_interval(num * 1.0, den * 1.0, complement=True)
    assert same == (est, lo, hi)  # seeded
    one = ratio_interval(num[:1], den[:1])
    assert np.isfinite(one[0]) and np.isnan(one[1]) and np.isnan(one[2])
    with pytest.raises(ValueError, match="one shape"):
        ratio_interval(num, den[:3])


def test_the_mlp_probe_reads_what_a_hyperplane_cannot():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(3000, 8))
    Y = np.abs(X[:, :2]) * 10  # even functions: no linear read-out
    M = np.ones_like(Y, bool)
    tr, va, te = slice(0, 2000), slice(2000, 2500), slice(2500, None)
    ridge = fit_regression(X[tr], Y[tr], M[tr], X[va], Y[va], M[va])
    mlp = fit_mlp_regression(X[tr], Y[tr], M[tr], X[va], Y[va], M[va])
    assert r2(Y[te], ridge.predict(X[te]), M[te]) < 0.05
    assert r2(Y[te], mlp.predict(X[te]), M[te]) > 0.8
    labels = (np.abs(X[:, :3]) > 0.7).astype(int)  # (n, 3) columns, 2 classes each
    clf = fit_mlp_classifier(X[tr], labels[tr], X[va], labels[va], 2)
    assert (clf.predict(X[te]) == labels[te]).mean() > 0.9


@pytest.mark.parametrize("kind", ["ridge", "mlp"])
def test_flat_metrics_have_intervals_and_the_documented_keys(tmp_path, kind):
    root = write_clevr_set(tmp_path / "clevr", videos=30, frames=4, test=6)
    data = load_clevr_set(root)
    feats = {  # features that hold the answer (positions and the colour grid)
        v.name: np.concatenate([np.nan_to_num(v.pixels).reshape(4, -1), v.cell_color], 1)
        for v in data.videos
    }
    got = probe_features(data, feats, stride=1, gap=2, kind=kind)["metrics"]
    m = flat_metrics(got)
    assert set(FLAT) <= set(m) and got["test_videos"] == 6
    for key in FLAT:
        lo, hi = m[f"{key}_ci95"]
        assert lo <= m[key] <= hi, key
    if kind == "ridge":  # 96 training rows are too few for the MLP to be near perfect
        assert m["positions_r2"] > 0.8 and m["grid_colour_acc"] > m["grid_colour_majority"]
    assert 1.0 <= m["feature_rank"] <= got["features"]["dim"] == feats[data.videos[0].name].shape[1]
    with pytest.raises(ValueError, match="unknown probe"):
        probe_features(data, feats, 1, 2, kind="svm")


def test_effective_rank_counts_the_directions_used():
    rng = np.random.default_rng(0)
    iso = rng.normal(size=(4000, 16))
    assert 15.0 < effective_rank(iso) <= 16.0
    line = rng.normal(size=(500, 1)) * rng.normal(size=(1, 16)) + 7.0  # one direction + an offset
    assert effective_rank(line) == pytest.approx(1.0, abs=1e-3)
    two = np.concatenate([rng.normal(size=(4000, 2)), 1e-3 * rng.normal(size=(4000, 14))], 1)
    assert 2.0 < effective_rank(two) < 2.5
    assert effective_rank(np.ones((10, 4))) == 1.0


def test_the_validation_split_is_a_seeded_share_of_the_training_videos(tmp_path):
    root = write_clevr_set(tmp_path / "clevr", videos=12, frames=2, test=2)
    data = load_clevr_set(root)
    train = {v.name for v in data.split("train")}
    val = validation_set(data, 0.2, seed=0)
    held = [v.name for v in val.split("test")]
    assert len(held) == 2 and set(held) < train  # round(0.2 x 10) whole training videos
    assert {v.name for v in val.split("train")} == train - set(held)  # the rest fit the probe
    assert not {v.name for v in data.split("test")} & {v.name for v in val.videos}  # test unseen
    assert [v.name for v in validation_set(data, 0.2, seed=0).split("test")] == held
    others = {tuple(v.name for v in validation_set(data, 0.2, seed=s).split("test"))
              for s in range(1, 6)}  # fmt: skip
    assert others - {tuple(held)}  # another seed draws other videos
    for bad in (0.0, 1.0, 0.01, 0.99):  # none held out, or nothing left to fit on
        with pytest.raises(CroboError, match="--val-fraction"):
            validation_set(data, bad)
