"""The what-is-where probes on one feature set: rows, fits, metrics and their intervals.

Every probe is fitted on the set's training videos (the last 20% by name choose its
hyper-parameters, see `clevr_targets.fit_val_split`) and scored on its test videos (or, for
choices made with the probe, on a validation split of the training videos: `validation_set`):
- positions: the pixel centre of the object of each colour: R^2 (about the training mean, so > 0
  means better than guessing it) and mean error in pixels;
- grid: which colour and which shape sits in each cell of a G x G grid (or none): accuracy;
- count: how many objects are visible: accuracy;
- motion: each colour's object's displacement between frames t and t+gap from both frames'
  features (concatenated): R^2 and mean error in pixels.
Each has a baseline that ignores the image (training mean, majority class, no motion). Each
figure comes with a 95% interval from resampling test videos (`intervals`).

Beside them, the features' effective rank (RankMe, Garrido et al. 2023, "RankMe: Assessing the
Downstream Performance of Pretrained Self-Supervised Representations by Their Rank"): how many
directions the [CLS] spreads the training frames over, whatever the labels.

`FLAT` names the flat metric of each family that results.json keeps per encoder and control
(`BASELINES` and `DESCRIPTIVE` beside them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from crobo.errors import CroboError
from crobo.evaluation import linear_probe, mlp_probe
from crobo.evaluation.clevr_targets import ClevrSet, VideoTargets, fit_val_split
from crobo.evaluation.intervals import per_video_sums, ratio_interval

PROBES = ("ridge", "mlp")
# flat key -> (family, figure) in the nested results
FLAT = {
    "positions_r2": ("positions", "r2"),
    "positions_error_px": ("positions", "error_px"),
    "grid_colour_acc": ("grid_color", "accuracy"),
    "grid_shape_acc": ("grid_shape", "accuracy"),
    "count_acc": ("count", "accuracy"),
    "motion_r2": ("motion", "r2"),
}
# flat key of each label-free description of the features -> (family, figure); no interval
DESCRIPTIVE = {"feature_rank": ("features", "rank_me")}
# flat key of each image-free baseline -> (family, figure)
BASELINES = {
    "positions_baseline_error_px": ("positions", "baseline_error_px"),
    "grid_colour_majority": ("grid_color", "baseline"),
    "grid_shape_majority": ("grid_shape", "baseline"),
    "count_majority": ("count", "baseline"),
    "motion_baseline_error_px": ("motion", "baseline_error_px"),
}


def stack(
    videos: list[VideoTargets], feats: dict[str, np.ndarray], stride: int, gap: int
) -> dict[str, np.ndarray]:
    """Rows for all strided frames (and frame pairs t, t+gap) of the given videos; `vid` and
    `pvid` give each row's video (its index in `videos`)."""
    keys = ("X", "pix", "valid", "count", "color", "shape", "vid")
    out: dict[str, list] = {k: [] for k in (*keys, "Xpair", "disp", "dvalid", "pvid")}
    for i, v in enumerate(videos):
        z = feats[v.name]  # (T', D) for frames 0, stride, ...
        idx = np.arange(len(z)) * stride
        out["X"].append(z)
        out["pix"].append(np.nan_to_num(v.pixels[idx]).reshape(len(idx), -1))
        out["valid"].append(v.valid[idx])
        out["count"].append(v.count[idx])
        out["color"].append(v.cell_color[idx])
        out["shape"].append(v.cell_shape[idx])
        out["vid"].append(np.full(len(idx), i))
        k = gap // stride
        if len(z) > k:
            a, b = idx[:-k], idx[k:]
            out["Xpair"].append(np.concatenate([z[:-k], z[k:]], axis=1))  # (P, 2D)
            out["disp"].append(np.nan_to_num(v.pixels[b] - v.pixels[a]).reshape(len(a), -1))
            out["dvalid"].append(v.valid[a] & v.valid[b])
            out["pvid"].append(np.full(len(a), i))
    return {k: np.concatenate(x) for k, x in out.items() if x}


def r2(
    y: np.ndarray, pred: np.ndarray, mask: np.ndarray, reference: np.ndarray | None = None
) -> float:
    """Pooled R^2 over the present entries: 1 - SSE / SS about `reference` per column (the training
    mean: out-of-sample R^2, > 0 exactly when the probe beats guessing the training mean; default:
    the test mean, the textbook R^2)."""
    if reference is None:
        reference = column_mean(y, mask)
    ref = np.nan_to_num(np.asarray(reference, np.float64))[None]
    sse = np.sum(np.where(mask, (y - pred) ** 2, 0.0))
    sst = np.sum(np.where(mask, (y - ref) ** 2, 0.0))
    return float(1 - sse / sst) if sst > 0 else float("nan")


def column_mean(y: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per-column mean over present entries (nan where a column has none)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mask, y, 0.0).sum(0) / mask.sum(0)


def pixel_error(y: np.ndarray, pred: np.ndarray, valid: np.ndarray) -> float:
    """Mean Euclidean error (pixels); y, pred (n, S*2) as x, y per slot; valid (n, S)."""
    d = np.linalg.norm((y - pred).reshape(len(y), -1, 2), axis=-1)  # (n, S)
    return float(d[valid].mean()) if valid.any() else float("nan")


def _rep(mask: np.ndarray) -> np.ndarray:
    return np.repeat(mask, 2, axis=1)  # (n, S) -> (n, S*2): x and y share a slot's validity


def _with_ci(out: dict, key: str, num, den, groups, videos: int, complement=False) -> None:
    est, lo, hi = ratio_interval(
        per_video_sums(num, groups, videos), per_video_sums(den, groups, videos), complement
    )
    out[key], out[f"{key}_ci95"] = est, [lo, hi]


def regression_figures(y, pred, valid, reference, groups, videos: int) -> dict:
    """R^2 about `reference` and the mean pixel error, each with its interval over videos."""
    m = _rep(valid)
    ref = np.nan_to_num(np.asarray(reference, np.float64))[None]
    out: dict = {}
    sq_err = np.where(m, (y - pred) ** 2, 0.0)
    sq_dev = np.where(m, (y - ref) ** 2, 0.0)
    _with_ci(out, "r2", sq_err, sq_dev, groups, videos, complement=True)
    dist = np.where(valid, np.linalg.norm((y - pred).reshape(len(y), -1, 2), axis=-1), 0.0)
    _with_ci(out, "error_px", dist, valid, groups, videos)
    return out


def accuracy_figures(y, pred, groups, videos: int, key: str = "accuracy") -> dict:
    out: dict = {}
    _with_ci(out, key, pred == y, np.ones_like(y, float), groups, videos)
    return out


def majority(ytr: np.ndarray, yte: np.ndarray) -> np.ndarray:
    """Each column's most common training label, repeated for the test rows (n, C)."""
    modes = np.array([np.bincount(ytr[:, c]).argmax() for c in range(ytr.shape[1])])
    return np.broadcast_to(modes, yte.shape)


def _regressor(kind: str, f, va, x: str, y: str, m: str) -> tuple[Callable, dict]:
    if kind == "ridge":
        r = linear_probe.fit_regression(f[x], f[y], _rep(f[m]), va[x], va[y], _rep(va[m]))
        return r.predict, {"alpha": r.alpha}
    p = mlp_probe.fit_mlp_regression(f[x], f[y], _rep(f[m]), va[x], va[y], _rep(va[m]))
    return p.predict, {"epochs": p.epoch}


def _classifier(kind: str, f, va, key: str, classes: int) -> tuple[Callable, dict]:
    ytr, yva = (f[key], va[key]) if f[key].ndim == 2 else (f[key][:, None], va[key][:, None])
    if kind == "ridge":
        c = linear_probe.fit_classifier(f["X"], ytr, va["X"], yva, classes)
        return (lambda X: linear_probe.predict_classes(c, X, classes)), {"alpha": c.alpha}
    p = mlp_probe.fit_mlp_classifier(f["X"], ytr, va["X"], yva, classes)
    return p.predict, {"epochs": p.epoch}


def effective_rank(X: np.ndarray) -> float:
    """RankMe of the centred (n, D) features: exp of the entropy of their singular values
    normalised to sum 1; 1 for features on one line, up to min(n, D) for isotropic ones.
    Centred, so a constant offset (a [CLS] carries a large one) is not counted as a direction."""
    X = np.asarray(X, np.float64)
    lam, _ = linear_probe.gram_eigh(X - X.mean(0))  # (D,) squared singular values
    s = np.sqrt(lam)
    if s.sum() <= 0:
        return 1.0
    p = s / s.sum()
    p = p[p > 0]
    return float(np.exp(-(p * np.log(p)).sum()))


def probe_features(
    data: ClevrSet, feats: dict[str, np.ndarray], stride: int, gap: int, kind: str = "ridge"
) -> dict:
    """All four probes of one kind (ridge / mlp) on one feature set: metrics and test
    predictions."""
    if kind not in PROBES:
        raise ValueError(f"unknown probe '{kind}'; valid: {', '.join(PROBES)}")
    fit, val = fit_val_split(data)
    test = data.split("test")
    f, va, te = (
        stack(fit, feats, stride, gap),
        stack(val, feats, stride, gap),
        stack(test, feats, stride, gap),
    )
    V = len(test)
    res: dict = {}
    predict, info = _regressor(kind, f, va, "X", "pix", "valid")
    pred = predict(te["X"])
    train_mean = column_mean(
        np.concatenate([f["pix"], va["pix"]]), _rep(np.concatenate([f["valid"], va["valid"]]))
    )
    base = np.nan_to_num(train_mean)[None].repeat(len(te["X"]), 0)
    res["positions"] = {
        **regression_figures(te["pix"], pred, te["valid"], train_mean, te["vid"], V),
        "baseline_error_px": pixel_error(te["pix"], base, te["valid"]),
        **info,
    }
    preds = {"positions": (te["pix"], pred, te["valid"])}
    for key, classes in (("color", len(data.colors) + 1), ("shape", len(data.shapes) + 1)):
        predict, info = _classifier(kind, f, va, key, classes)
        modes = majority(np.concatenate([f[key], va[key]]), te[key])
        res[f"grid_{key}"] = {
            **accuracy_figures(te[key], predict(te["X"]), te["vid"], V),
            **accuracy_figures(te[key], modes, te["vid"], V, "baseline"),
            **info,
        }
    predict, info = _classifier(kind, f, va, "count", data.max_objects + 1)
    modes = majority(np.concatenate([f["count"], va["count"]])[:, None], te["count"][:, None])
    res["count"] = {
        **accuracy_figures(te["count"][:, None], predict(te["X"]), te["vid"], V),
        **accuracy_figures(te["count"][:, None], modes, te["vid"], V, "baseline"),
        **info,
    }
    if "Xpair" in f and "Xpair" in va and "Xpair" in te:
        predict, info = _regressor(kind, f, va, "Xpair", "disp", "dvalid")
        pred = predict(te["Xpair"])
        disp_mean = column_mean(
            np.concatenate([f["disp"], va["disp"]]),
            _rep(np.concatenate([f["dvalid"], va["dvalid"]])),
        )
        res["motion"] = {
            **regression_figures(te["disp"], pred, te["dvalid"], disp_mean, te["pvid"], V),
            "baseline_error_px": pixel_error(te["disp"], np.zeros_like(pred), te["dvalid"]),
            "gap_frames": gap,
            **info,
        }
        preds["motion"] = (te["disp"], pred, te["dvalid"])
    res["features"] = {"rank_me": effective_rank(f["X"]), "dim": int(f["X"].shape[1])}
    res["rows"] = {"fit": int(len(f["X"])), "val": int(len(va["X"])), "test": int(len(te["X"]))}
    res["test_videos"] = V
    return {"metrics": res, "predictions": preds}


def validation_set(data: ClevrSet, fraction: float, seed: int = 0) -> ClevrSet:
    """The set for choices (a recipe's lr, budget, loss, decoder): a seeded draw of `fraction`
    of its training videos, whole videos, becomes the "test" split, the other training videos
    stay "train", and the test videos are left out. Probed on it, an encoder gets "val" figures
    that can choose between runs while the test videos inform no choice."""
    if not 0 < fraction < 1:
        raise CroboError(f"--val-fraction {fraction} must lie strictly between 0 and 1")
    train = sorted(data.split("train"), key=lambda v: v.name)
    n = round(fraction * len(train))
    if not 0 < n < len(train):
        raise CroboError(
            f"--val-fraction {fraction} of {len(train)} training videos holds out {n}: "
            "the validation split and the probe's fit both need at least one video"
        )
    picked = set(np.random.default_rng(seed).choice(len(train), n, replace=False).tolist())
    videos = tuple(
        dataclasses.replace(v, split="test") if i in picked else v for i, v in enumerate(train)
    )
    return dataclasses.replace(data, videos=videos)


def flat_metrics(nested: dict) -> dict:
    """The flat, documented figures (FLAT and BASELINES keys, `_ci95` beside each figure that
    has one); None where a family is absent (motion needs frame pairs)."""
    out: dict = {}
    for key, (family, fig) in {**FLAT, **BASELINES, **DESCRIPTIVE}.items():
        fam = nested.get(family, {})
        out[key] = fam.get(fig)
        if f"{fig}_ci95" in fam:
            out[f"{key}_ci95"] = fam[f"{fig}_ci95"]
    return out
