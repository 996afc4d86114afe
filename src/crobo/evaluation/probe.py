"""`crobo eval probe`: what-is-where linear probes on frozen [CLS] features of CLEVR-style videos.

    crobo data clevr --out data/clevr --videos 24 --frames 48 --size 128
    crobo eval probe --encoder runs/crobo --encoder random:small --data data/clevr --out out/probe

Ridge probes (closed form, features standardised, the penalty picked on the last 20% of the
training videos, then refit on all of them) are fitted on the set's training videos and scored on
its test videos (the split in meta.json):
- positions: the pixel centre of the object of each colour (see clevr_targets): R^2 (against the
  training mean, so > 0 means better than guessing it) and mean error in pixels;
- grid: which colour and which shape sits in each cell of a G x G grid (or none): accuracy;
- count: how many objects are visible: accuracy;
- motion: each colour's object's displacement between frames t and t+gap from both frames' [CLS]:
  R^2 and mean error in pixels.
Each metric has a baseline that ignores the image (training mean, majority class, no motion).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from crobo.errors import CroboError
from crobo.evaluation.clevr_targets import ClevrSet, VideoTargets, load_clevr_set
from crobo.evaluation.straightness import (
    _save,
    add_encoder_args,
    embed_clips,
    labels_for,
    load_encoders,
    prepare_out,
)

ALPHAS = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6)


class Ridge:
    """Linear least squares with an L2 penalty; targets may be missing (mask) per entry."""

    def __init__(self, alpha: float):
        self.alpha = alpha

    def fit(self, X: np.ndarray, Y: np.ndarray, mask: np.ndarray | None = None) -> Ridge:
        """X (n, D), Y (n, K), mask (n, K) bool or None (all present)."""
        X = np.asarray(X, np.float64)
        Y = np.asarray(Y, np.float64)
        self.mu, self.sd = X.mean(0), X.std(0) + 1e-8
        Xs = (X - self.mu) / self.sd
        D, K = X.shape[1], Y.shape[1]
        self.W, self.b = np.zeros((D, K)), np.zeros(K)
        groups = {None: list(range(K))} if mask is None else {}
        if mask is not None:
            for k in range(K):
                groups.setdefault(mask[:, k].tobytes(), []).append(k)
        for key, cols in groups.items():
            rows = slice(None) if key is None else mask[:, cols[0]]
            Xr, Yr = Xs[rows], Y[rows][:, cols]
            if len(Xr) == 0:
                continue
            xm, ym = Xr.mean(0), Yr.mean(0)  # centre on the rows this group is fitted on
            # W = (Xc^T Xc + a I)^-1 Xc^T Yc = V diag(s / (s^2 + a)) U^T Yc, cheap for n << D too
            U, sv, Vt = np.linalg.svd(Xr - xm, full_matrices=False)
            self.W[:, cols] = Vt.T @ ((sv / (sv**2 + self.alpha))[:, None] * (U.T @ (Yr - ym)))
            self.b[cols] = ym - xm @ self.W[:, cols]
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return ((np.asarray(X, np.float64) - self.mu) / self.sd) @ self.W + self.b


def r2(
    y: np.ndarray, pred: np.ndarray, mask: np.ndarray, reference: np.ndarray | None = None
) -> float:
    """Pooled R^2 over the present entries: 1 - SSE / SS about `reference` per column (the training
    mean: out-of-sample R^2, > 0 exactly when the probe beats guessing the training mean; default:
    the test mean, the textbook R^2)."""
    if reference is None:
        reference = np.nanmean(np.where(mask, y, np.nan), axis=0)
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


def fit_regression(Xtr, Ytr, Mtr, Xva, Yva, Mva, alphas=ALPHAS) -> Ridge:
    """The penalty with the lowest validation error, refit on train + validation."""

    def err(a: float) -> float:
        p = Ridge(a).fit(Xtr, Ytr, Mtr).predict(Xva)
        return float(np.nanmean(np.where(Mva, (p - Yva) ** 2, np.nan)))

    best = min(alphas, key=err)
    return Ridge(best).fit(
        np.concatenate([Xtr, Xva]), np.concatenate([Ytr, Yva]), np.concatenate([Mtr, Mva])
    )


def one_hot(labels: np.ndarray, classes: int) -> np.ndarray:
    """(n, C) int -> (n, C*classes)."""
    return np.eye(classes)[labels].reshape(len(labels), -1)


def fit_classifier(Xtr, ytr, Xva, yva, classes: int, alphas=ALPHAS) -> Ridge:
    """Ridge on one-hot targets (several label columns at once), argmax per column to predict."""

    def acc(model: Ridge, X, y) -> float:
        return float((predict_classes(model, X, classes) == y).mean())

    Ttr = one_hot(ytr, classes)
    best = max(alphas, key=lambda a: acc(Ridge(a).fit(Xtr, Ttr), Xva, yva))
    return Ridge(best).fit(np.concatenate([Xtr, Xva]), one_hot(np.concatenate([ytr, yva]), classes))


def predict_classes(model: Ridge, X: np.ndarray, classes: int) -> np.ndarray:
    return model.predict(X).reshape(len(X), -1, classes).argmax(-1)


def majority(ytr: np.ndarray, yte: np.ndarray) -> float:
    """Accuracy of predicting each column's most common training label."""
    modes = np.array([np.bincount(ytr[:, c]).argmax() for c in range(ytr.shape[1])])
    return float((yte == modes).mean())


def stack(
    videos: list[VideoTargets], feats: dict[str, np.ndarray], stride: int, gap: int
) -> dict[str, np.ndarray]:
    """Rows for all strided frames (and frame pairs t, t+gap) of the given videos."""
    out: dict[str, list] = {
        k: [] for k in ("X", "pix", "valid", "count", "color", "shape", "Xpair", "disp", "dvalid")
    }
    for v in videos:
        z = feats[v.name]  # (T', D) for frames 0, stride, ...
        idx = np.arange(len(z)) * stride
        out["X"].append(z)
        out["pix"].append(np.nan_to_num(v.pixels[idx]).reshape(len(idx), -1))
        out["valid"].append(v.valid[idx])
        out["count"].append(v.count[idx])
        out["color"].append(v.cell_color[idx])
        out["shape"].append(v.cell_shape[idx])
        k = gap // stride
        if len(z) > k:
            a, b = idx[:-k], idx[k:]
            out["Xpair"].append(np.concatenate([z[:-k], z[k:]], axis=1))  # (P, 2D)
            out["disp"].append(np.nan_to_num(v.pixels[b] - v.pixels[a]).reshape(len(a), -1))
            out["dvalid"].append(v.valid[a] & v.valid[b])
    return {k: np.concatenate(x) for k, x in out.items() if x}


def probe_features(data: ClevrSet, feats: dict[str, np.ndarray], stride: int, gap: int) -> dict:
    """All four probes for one encoder's features; returns the metrics and test predictions."""
    train = sorted(data.split("train"), key=lambda v: v.name)
    n_val = max(1, len(train) // 5) if len(train) > 1 else 0
    parts = {
        "fit": stack(train[: len(train) - n_val] or train, feats, stride, gap),
        "val": stack(train[len(train) - n_val :] or train, feats, stride, gap),
        "test": stack(data.split("test"), feats, stride, gap),
    }
    f, va, te = parts["fit"], parts["val"], parts["test"]

    def rep(mask: np.ndarray) -> np.ndarray:
        return np.repeat(mask, 2, axis=1)  # (n, S) -> (n, S*2): x and y share a slot's validity

    res: dict = {}
    m = fit_regression(f["X"], f["pix"], rep(f["valid"]), va["X"], va["pix"], rep(va["valid"]))
    pred = m.predict(te["X"])
    train_mean = column_mean(
        np.concatenate([f["pix"], va["pix"]]), rep(np.concatenate([f["valid"], va["valid"]]))
    )
    base = np.nan_to_num(train_mean)[None].repeat(len(te["X"]), 0)
    res["positions"] = {
        "r2": r2(te["pix"], pred, rep(te["valid"]), train_mean),
        "error_px": pixel_error(te["pix"], pred, te["valid"]),
        "baseline_error_px": pixel_error(te["pix"], np.nan_to_num(base), te["valid"]),
        "alpha": m.alpha,
    }
    preds = {"positions": (te["pix"], pred, te["valid"])}
    C = len(data.colors) + 1
    for key, classes in (("color", C), ("shape", len(data.shapes) + 1)):
        c = fit_classifier(f["X"], f[key], va["X"], va[key], classes)
        res[f"grid_{key}"] = {
            "accuracy": float((predict_classes(c, te["X"], classes) == te[key]).mean()),
            "baseline": majority(np.concatenate([f[key], va[key]]), te[key]),
            "alpha": c.alpha,
        }
    K = data.max_objects + 1
    c = fit_classifier(f["X"], f["count"][:, None], va["X"], va["count"][:, None], K)
    res["count"] = {
        "accuracy": float((predict_classes(c, te["X"], K)[:, 0] == te["count"]).mean()),
        "baseline": majority(
            np.concatenate([f["count"], va["count"]])[:, None], te["count"][:, None]
        ),
        "alpha": c.alpha,
    }
    if "Xpair" in f and "Xpair" in va and "Xpair" in te:
        m = fit_regression(
            f["Xpair"], f["disp"], rep(f["dvalid"]), va["Xpair"], va["disp"], rep(va["dvalid"])
        )
        pred = m.predict(te["Xpair"])
        disp_mean = column_mean(
            np.concatenate([f["disp"], va["disp"]]),
            rep(np.concatenate([f["dvalid"], va["dvalid"]])),
        )
        res["motion"] = {
            "r2": r2(te["disp"], pred, rep(te["dvalid"]), disp_mean),
            "error_px": pixel_error(te["disp"], pred, te["dvalid"]),
            "baseline_error_px": pixel_error(te["disp"], np.zeros_like(pred), te["dvalid"]),
            "gap_frames": gap,
            "alpha": m.alpha,
        }
        preds["motion"] = (te["disp"], pred, te["dvalid"])
    res["rows"] = {"fit": int(len(f["X"])), "val": int(len(va["X"])), "test": int(len(te["X"]))}
    return {"metrics": res, "predictions": preds}


def plot_predictions(preds: dict[str, dict], key: str, title: str, path: Path) -> Path:
    """Predicted against true x and y (test frames, valid slots), one panel per encoder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(preds), figsize=(3.2 * len(preds), 3.2), squeeze=False)
    for ax, (label, p) in zip(axes[0], preds.items()):
        y, pred, valid = p[key]
        v = np.repeat(valid, 2, axis=1)
        for j, (name, color) in enumerate((("x", "tab:blue"), ("y", "tab:orange"))):
            ax.scatter(
                y[:, j::2][v[:, j::2]],
                pred[:, j::2][v[:, j::2]],
                s=3,
                alpha=0.4,
                color=color,
                label=name,
            )
        lo, hi = float(y[v].min()), float(y[v].max())
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.7)
        ax.set_title(label, fontsize=8)
        ax.set_xlabel("true (px)", fontsize=7)
        ax.set_ylabel("predicted (px)", fontsize=7)
        ax.legend(fontsize=6)
    fig.suptitle(title, fontsize=9, y=1.04)
    fig.tight_layout()
    return _save(fig, path)


def run(
    encoders,
    data_dir: str | Path,
    out: Path,
    grid: int = 3,
    stride: int = 2,
    gap: int = 4,
    max_videos: int = 0,
    progress: bool = True,
) -> dict:
    """Features for every video, the probes per encoder, figures and results.json under `out`."""
    if gap < 1 or gap % stride:
        raise CroboError(f"--gap {gap} must be a positive multiple of --stride {stride}")
    data = load_clevr_set(data_dir, grid, max_videos)
    out.mkdir(parents=True, exist_ok=True)
    clips = [v.clip for v in data.videos]
    traj = embed_clips(
        encoders,
        clips,
        0,
        0,
        batch=32,
        pixels=False,
        progress=progress,
        stride=stride,
        desc="probe features",
    )
    if traj.skipped:
        raise CroboError(
            f"{len(traj.skipped)} videos of {data_dir} could not be read: {traj.skipped[0]}"
        )
    labels = labels_for(encoders)
    results, preds = {}, {}
    for label in labels:
        out_ = probe_features(data, traj.features[label], stride, gap)
        results[label] = out_["metrics"]
        preds[label] = out_["predictions"]
    figures = {
        "positions": str(
            plot_predictions(
                preds, "positions", "object positions (test videos)", out / "probe_positions.png"
            ).relative_to(out)
        )
    }
    if all("motion" in p for p in preds.values()):
        figures["motion"] = str(
            plot_predictions(
                preds,
                "motion",
                f"displacement over {gap} frames (test videos)",
                out / "probe_motion.png",
            ).relative_to(out)
        )
    res = {
        "analysis": "probe",
        "data": str(data_dir),
        "grid": grid,
        "stride": stride,
        "videos": {s: [v.name for v in data.split(s)] for s in ("train", "test")},
        "slots": "one per colour (the most visible object of that colour in a video's first frame)",
        "encoders": {
            lb: {"name": e.name, "spec": e.load_info.get("spec", e.name)}
            for lb, e in zip(labels, encoders)
        },
        "results": results,
        "figures": figures,
    }
    (out / "results.json").write_text(json.dumps(res, indent=1))
    return res


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="crobo eval probe", description=__doc__.split("\n\n")[0])
    add_encoder_args(parser)
    parser.add_argument("--data", required=True, help="a `crobo data clevr` output folder")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument(
        "--grid", type=int, default=3, help="cells per side of the what-is-where grid"
    )
    parser.add_argument("--stride", type=int, default=2, help="use every N-th frame")
    parser.add_argument(
        "--gap", type=int, default=4, help="frames between the two frames of the motion probe"
    )
    parser.add_argument(
        "--max-videos", type=int, default=0, help="use the first N videos of each split (0 = all)"
    )
    parser.add_argument(
        "--force", action="store_true", help="replace an earlier results.json in --out"
    )
    args = parser.parse_args(argv)
    if args.grid < 1 or args.stride < 1:
        raise CroboError("--grid and --stride must be >= 1")
    out = prepare_out(args.out, args.force)
    encoders = load_encoders(args.encoder, args.device, args.threads)
    res = run(encoders, args.data, out, args.grid, args.stride, args.gap, args.max_videos)
    for label, m in res["results"].items():
        line = (
            f"{label}: positions R2 {m['positions']['r2']:.3f} ({m['positions']['error_px']:.1f} "
            "px), "
            f"colour grid {m['grid_color']['accuracy']:.1%}, shape grid "
            f"{m['grid_shape']['accuracy']:.1%}, "
            f"count {m['count']['accuracy']:.1%}"
        )
        if "motion" in m:
            line += f", motion R2 {m['motion']['r2']:.3f} ({m['motion']['error_px']:.1f} px)"
        print(line)
    print(f"wrote {out / 'results.json'}")
    return 0
