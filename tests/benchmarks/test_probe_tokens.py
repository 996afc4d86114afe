"""benchmarks/probe_tokens.py's readout: its columns are the [CLS] the probe reads, the mean
patch token and the patch grid pooled to 2 x 2 and 4 x 4 cells, each where columns() says,
through the call the probe's features pass makes (`encoder.vit` on preprocessed frames)."""

import sys

import numpy as np
import torch
from conftest import REPO

from crobo.evaluation import controls as ctl

sys.path.insert(0, str(REPO / "benchmarks"))
sys.path.insert(0, str(REPO / "tests" / "evaluation"))
import probe_tokens  # noqa: E402
from clevr_writer import write_clevr_set  # noqa: E402
from probe_tokens import cached_features, columns, token_readout  # noqa: E402

from crobo.evaluation.clevr_targets import load_clevr_set  # noqa: E402


def test_readout_columns_are_the_cls_the_mean_and_the_pooled_grids():
    enc = ctl.floor(ctl.parse_arch("tiny/8@64"), "cpu")  # 8 x 8 patches of a 192-d ViT
    images = np.random.default_rng(0).integers(0, 256, (3, 64, 64, 3), dtype=np.uint8)
    readout = token_readout(enc, "r")
    out = readout.vit(readout.preprocess(images))  # what embed_clips calls: (3, 192 * 22)
    cols = columns(enc.embed_dim)
    D = enc.embed_dim
    assert out.shape == (3, D * 22) and cols["grid4"].stop == out.shape[1]
    torch.testing.assert_close(out[:, cols["cls"]], enc(images))
    tokens = enc.vit.forward_features(enc.preprocess(images))[:, 1:]  # (3, 64, D), row-major
    torch.testing.assert_close(out[:, cols["mean"]], tokens.mean(1))
    grid = tokens.reshape(3, 8, 8, D)
    top_left_2 = grid[:, :4, :4].mean((1, 2))  # cell (0, 0) of the 2 x 2 grid
    bottom_right_4 = grid[:, 6:, 6:].mean((1, 2))  # cell (3, 3) of the 4 x 4 grid
    g2 = out[:, cols["grid2"]].reshape(3, D, 2, 2)
    g4 = out[:, cols["grid4"]].reshape(3, D, 4, 4)
    torch.testing.assert_close(g2[:, :, 0, 0], top_left_2)
    torch.testing.assert_close(g4[:, :, 3, 3], bottom_right_4)


def test_cached_features_are_reused_only_for_the_same_encoders_and_videos(tmp_path, monkeypatch):
    root = write_clevr_set(tmp_path / "clevr", videos=4, frames=4, test=1)
    data = load_clevr_set(root, 3)
    readouts = [token_readout(ctl.floor(ctl.parse_arch("tiny/8@64"), "cpu"), "0:random")]
    cache = tmp_path / "cache"
    first, _ = cached_features(readouts, data, cache)
    assert set(first) == {"0:random"} and len(first["0:random"]) == 4
    assert (cache / "features.npz").exists() and (cache / "meta.json").exists()

    def no_pass(*args, **kwargs):
        raise AssertionError("the features pass ran although the cache holds these features")

    monkeypatch.setattr(probe_tokens, "embed_clips", no_pass)
    again, _ = cached_features(readouts, data, cache)
    for video, feats in first["0:random"].items():
        np.testing.assert_array_equal(again["0:random"][video], feats)
    fewer = load_clevr_set(root, 3, 2)  # 2 of the 3 training videos: the cache does not answer
    try:
        cached_features(readouts, fewer, cache)
    except AssertionError as err:
        assert "features pass ran" in str(err)
    else:
        raise AssertionError("a cache of other videos was reused")


def test_a_validation_split_adds_a_val_column(tmp_path, monkeypatch, capsys):
    root = write_clevr_set(tmp_path / "clevr", videos=12, frames=4, size=32, test=2)
    argv = ["probe_tokens.py", "--data", str(root), "--encoder", "random:tiny:0", "--no-controls",
            "--readouts", "cls,mean", "--threads", "1"]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    probe_tokens.main()
    plain = capsys.readouterr().out
    monkeypatch.setattr(sys, "argv", [*argv, "--val-fraction", "0.2"])
    probe_tokens.main()
    held = capsys.readouterr().out
    assert "val positions R2" in held and "val positions R2" not in plain
    rows = [ln for ln in held.splitlines() if ln.startswith("0:")]
    assert len(rows) == 2 and all(ln.count("[") == 2 for ln in rows)  # test and val intervals
    # the test column is what it was without the split
    assert [ln[:90] for ln in rows] == [ln[:90] for ln in plain.splitlines() if ln.startswith("0:")]
