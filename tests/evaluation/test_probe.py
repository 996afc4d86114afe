import json

import numpy as np
import pytest
from clevr_writer import write_clevr_set
from conftest import run_cli, run_cli_here

from crobo.errors import DataError
from crobo.evaluation.clevr_targets import load_clevr_set
from crobo.evaluation.linear_probe import Ridge, fit_regression
from crobo.evaluation.probe_metrics import pixel_error, probe_features, r2


def test_ridge_recovers_positions_from_a_known_linear_map():
    rng = np.random.default_rng(0)
    Y = rng.uniform(0, 128, (400, 6))  # 3 objects, x and y
    A = rng.normal(size=(6, 64))
    X = Y @ A + 0.01 * rng.normal(size=(400, 64)) + 5.0
    mask = rng.random((400, 6)) > 0.2  # some entries missing
    m = fit_regression(X[:250], Y[:250], mask[:250], X[250:300], Y[250:300], mask[250:300])
    pred = m.predict(X[300:])
    assert r2(Y[300:], pred, mask[300:]) > 0.999
    assert pixel_error(Y[300:], pred, np.ones((100, 3), bool)) < 0.5
    noise = rng.normal(size=(400, 64))  # features unrelated to the targets: no skill
    m = fit_regression(noise[:250], Y[:250], mask[:250], noise[250:300], Y[250:300], mask[250:300])
    assert r2(Y[300:], m.predict(noise[300:]), mask[300:]) < 0.1


def test_ridge_ignores_missing_targets():
    X = np.arange(20.0)[:, None]
    Y = 2 * X + 1
    Y_bad = Y.copy()
    Y_bad[::2] = 1e6  # junk where the mask says absent
    mask = np.zeros((20, 1), bool)
    mask[1::2] = True
    np.testing.assert_allclose(Ridge(1e-6).fit(X, Y_bad, mask).predict(X), Y, atol=1e-3)


def test_targets_follow_the_documented_layout(tmp_path):
    root = write_clevr_set(tmp_path / "clevr", videos=6, frames=4, test=1, palette=3)
    data = load_clevr_set(root, grid=2)
    assert len(data.split("train")) == 5 and len(data.split("test")) == 1
    v = data.videos[0]
    assert data.slots == len(data.colors) and v.pixels.shape == (4, data.slots, 2)
    objects = json.loads((root / "labels" / f"{v.name}.json").read_text())["frames"][0]["objects"]
    by_pixel = {tuple(o["pixel"]): o["color"] for o in objects}
    assert v.valid[0].sum() == len({o["color"] for o in objects})
    for k in np.flatnonzero(v.valid[0]):  # slot k holds the object of colour k
        assert by_pixel[tuple(v.pixels[0, k])] == data.colors[k]
    assert (
        v.cell_color.max() <= len(data.colors) and (v.cell_color > 0).sum(1).max() <= v.count.max()
    )
    # the probe on features that are a linear map of the true positions is near perfect
    feats = {
        w.name: np.concatenate([np.nan_to_num(w.pixels).reshape(4, -1), w.valid], 1)
        for w in data.videos
    }
    m = probe_features(data, feats, stride=1, gap=1)["metrics"]
    assert m["positions"]["error_px"] < m["positions"]["baseline_error_px"]
    (root / "meta.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DataError, match="not a `crobo data clevr` meta"):
        load_clevr_set(root)


def test_probe_cli_on_a_tiny_set(tmp_path):
    root = write_clevr_set(tmp_path / "clevr", videos=6, frames=8, test=2)
    out = tmp_path / "out"
    run_cli(
        "eval",
        "probe",
        "--encoder",
        "random:tiny",
        "--data",
        str(root),
        "--out",
        str(out),
        "--stride",
        "2",
        "--gap",
        "2",
        "--threads",
        "1",
    )
    res = json.loads((out / "results.json").read_text())
    m = res["results"]["random-tiny"]
    assert set(m) >= {"positions", "grid_color", "grid_shape", "count", "motion"}
    assert 0 <= m["grid_color"]["accuracy"] <= 1 and np.isfinite(m["positions"]["error_px"])
    assert m["rows"]["test"] == 2 * 4 and res["videos"]["test"] == ["clevr_00004", "clevr_00005"]
    for fig in res["figures"].values():
        assert (out / fig).stat().st_size > 1000
    bad = run_cli_here(
        "eval",
        "probe",
        "--encoder",
        "random:tiny",
        "--data",
        str(tmp_path),
        "--out",
        str(tmp_path / "o2"),
        check=False,
    )
    assert bad.returncode == 1 and "meta.json" in bad.stderr


def test_controls_go_through_the_same_probe_at_the_encoders_own_side(tmp_path):
    from analysis_inputs import write_tiny_run

    root = write_clevr_set(tmp_path / "clevr", videos=8, frames=4, size=32, test=2)
    run = write_tiny_run(tmp_path / "run")  # a tiny ViT/16 trained at 32 px
    out = tmp_path / "out"
    args = ["eval", "probe", "--encoder", str(run), "--data", str(root), "--out", str(out)]
    args += ["--controls", "--arch", "tiny/8@16", "--ceiling-epochs", "1", "--stride", "1"]
    proc = run_cli(*args, "--gap", "2", "--probe", "ridge,mlp", "--threads", "1")
    res = json.loads((out / "results.json").read_text())
    assert res["controls"] == {
        "ceiling": {"tiny/16@32": "ceiling tiny/16@32", "tiny/8@16": "ceiling tiny/8@16"},
        "random": {"tiny/16@32": "random tiny/16@32", "tiny/8@16": "random tiny/8@16"},
        "pixels": "pixels 8x8",
    }
    enc = res["results"]["crobo@0"]
    assert enc["role"] == "encoder" and enc["architecture"] == "tiny/16@32"
    assert enc["resolution"] == 32 and res["results"]["ceiling tiny/8@16"]["resolution"] == 16
    for label, m in res["results"].items():
        for key in ("positions_r2", "grid_colour_acc", "grid_shape_acc", "count_acc", "motion_r2"):
            lo, hi = m[f"{key}_ci95"]
            assert lo <= m[key] <= hi, (label, key)
        assert set(m["by_probe"]) == {"ridge", "mlp"} and m["probe"] == "ridge"
        assert m["positions_r2"] == m["by_probe"]["ridge"]["positions_r2"]
    assert set(res["ceilings"]) == {"tiny/16@32", "tiny/8@16"}
    assert all(c["trained_now"] for c in res["ceilings"].values())
    assert "ceiling tiny/8@16: positions R2" in proc.stdout
    again = run_cli(  # the cached ceilings are reused (the ridge probe alone is enough to see it)
        *args[:7], str(tmp_path / "out2"), *args[8:], "--gap", "2", "--probe", "ridge",
        "--threads", "1",
    )  # fmt: skip
    assert "reusing" in again.stderr
    assert not any(
        c["trained_now"]
        for c in json.loads((tmp_path / "out2" / "results.json").read_text())["ceilings"].values()
    )


def test_bad_probe_inputs_fail_clearly(tmp_path):
    root = write_clevr_set(tmp_path / "clevr", videos=4, frames=4, size=32, test=1)
    base = ["eval", "probe", "--out", str(tmp_path / "o")]
    cases = [
        (["--data", str(tmp_path / "nowhere"), "--controls"], "meta.json: no such file"),
        (["--data", str(root), "--controls", "--arch", "tiny/7@16"], "not divisible"),
        (["--data", str(root), "--controls", "--arch", "huge/8@64"], "SIZE[-BLOCKS]/PATCH@SIDE"),
        (["--data", str(root), "--encoder", "random:tiny", "--probe", "svm"], "choose from"),
        (["--data", str(root)], "nothing to probe"),
        (["--data", str(root), "--controls", "--ceiling-epochs", "0"], "--ceiling-epochs"),
    ]
    for extra, message in cases:
        proc = run_cli_here(*base, *extra, check=False)
        assert proc.returncode == 1 and message in proc.stderr, (extra, proc.stderr)
    meta = json.loads((root / "meta.json").read_text())
    (root / "meta.json").write_text(json.dumps({**meta, "complete": False}))
    proc = run_cli_here(*base, "--data", str(root), "--controls", check=False)
    assert proc.returncode == 1 and "not finished" in proc.stderr
    assert not (tmp_path / "o" / "results.json").exists()


def test_ridge_path_matches_a_direct_solve_at_every_penalty():
    """RidgePath decomposes once and solves per penalty; each solution must be the textbook
    one: (Xc^T Xc + a I)^-1 Xc^T yc on the standardised rows where that target is present."""
    from crobo.evaluation.linear_probe import RidgePath

    rng = np.random.default_rng(3)
    X = rng.normal(size=(120, 6)) * [1, 2, 3, 4, 5, 6] + 7
    Y = X @ rng.normal(size=(6, 3)) + rng.normal(size=(120, 3))
    mask = rng.random((120, 3)) > 0.3
    path = RidgePath(X, Y, mask)
    Xs = (X - X.mean(0)) / (X.std(0) + 1e-8)
    for alpha in (1e-2, 1.0, 1e3):
        got = path.at(alpha)
        for k in range(3):
            rows = mask[:, k]
            xm, ym = Xs[rows].mean(0), Y[rows, k].mean()
            Xc = Xs[rows] - xm
            w = np.linalg.solve(Xc.T @ Xc + alpha * np.eye(6), Xc.T @ (Y[rows, k] - ym))
            np.testing.assert_allclose(got.W[:, k], w, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(got.b[k], ym - xm @ w, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(
            got.predict(X), Ridge(alpha).fit(X, Y, mask).predict(X), rtol=1e-12
        )


def test_a_validation_split_adds_val_figures_and_leaves_the_test_ones(tmp_path):
    """Choices read the "val" figures, on held-out training videos; the test figures are the
    ones the probe gives without the option, to the digit."""
    root = write_clevr_set(tmp_path / "clevr", videos=12, frames=4, size=32, test=2)
    base = ["eval", "probe", "--encoder", "random:tiny", "--data", root, "--stride", "1"]
    base += ["--gap", "2", "--threads", "1"]
    plain = run_cli_here(*base, "--out", tmp_path / "plain")
    held = run_cli_here(*base, "--out", tmp_path / "val", "--val-fraction", "0.2")
    assert "random-tiny (val): positions R2" in held.stdout and "(val)" not in plain.stdout
    a = json.loads((tmp_path / "plain" / "results.json").read_text())
    b = json.loads((tmp_path / "val" / "results.json").read_text())
    val = b["results"]["random-tiny"].pop("val")
    assert b["results"] == a["results"] and a["val"] is None  # the test figures unchanged
    assert b["val"]["fraction"] == 0.2 and len(b["val"]["videos"]) == 2
    assert set(b["val"]["videos"]) < set(b["videos"]["train"])
    assert np.isfinite(val["positions_r2"]) and set(val["by_probe"]) == {"ridge"}
    lo, hi = val["positions_r2_ci95"]
    assert lo <= val["positions_r2"] <= hi
    assert val["positions_r2"] != a["results"]["random-tiny"]["positions_r2"]  # other videos
