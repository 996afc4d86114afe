"""Ridge probes: closed-form linear least squares with an L2 penalty chosen on validation videos.

Features are standardised; the penalty with the lowest validation error (or the highest validation
accuracy) among ALPHAS is refit on training + validation rows. Classifiers are ridge regressions
on one-hot targets with an argmax per label column.
"""

from __future__ import annotations

import numpy as np
import torch

ALPHAS = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6)


def gram_eigh(Xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (D,) >= 0 and eigenvectors (D, D) of Xc^T Xc for centred rows Xc (n, D).

    Through torch: the (D, D) eigensolver on one thread takes ~50 ms for D = 384 where the
    multi-threaded BLAS numpy ships took 3 s on 2 busy cores."""
    X = torch.from_numpy(np.ascontiguousarray(Xc, dtype=np.float64))
    G = X.T @ X  # (D, D)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        lam, V = torch.linalg.eigh(G)
    finally:
        torch.set_num_threads(threads)
    return lam.clamp_min(0.0).numpy(), V.numpy()  # round-off can leave tiny negatives


class Ridge:
    """Linear least squares with an L2 penalty; targets may be missing (mask) per entry."""

    def __init__(self, alpha: float):
        self.alpha = alpha

    def fit(self, X: np.ndarray, Y: np.ndarray, mask: np.ndarray | None = None) -> Ridge:
        """X (n, D), Y (n, K), mask (n, K) bool or None (all present)."""
        fitted = RidgePath(X, Y, mask).at(self.alpha)
        self.mu, self.sd, self.W, self.b = fitted.mu, fitted.sd, fitted.W, fitted.b
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return ((np.asarray(X, np.float64) - self.mu) / self.sd) @ self.W + self.b


class RidgePath:
    """The part of a ridge fit that does not depend on the penalty, computed once: `at(alpha)`
    is then a (D, D) product per penalty, so choosing among ALPHAS costs one decomposition per
    group of targets instead of one per penalty (for 3,072-d features, minutes instead of tens
    of minutes).

    X (n, D), Y (n, K), mask (n, K) bool or None. Targets that share a mask column pattern are
    fitted together, on the rows where they are present."""

    def __init__(self, X: np.ndarray, Y: np.ndarray, mask: np.ndarray | None = None):
        X = np.asarray(X, np.float64)
        Y = np.asarray(Y, np.float64)
        self.mu, self.sd = X.mean(0), X.std(0) + 1e-8
        Xs = (X - self.mu) / self.sd
        self.D, self.K = X.shape[1], Y.shape[1]
        groups = {None: list(range(self.K))} if mask is None else {}
        if mask is not None:
            for k in range(self.K):
                groups.setdefault(mask[:, k].tobytes(), []).append(k)
        self.parts = []  # (cols, xm (D,), ym (k,), lam (D,), V (D, D), V^T Xc^T Yc (D, k))
        for key, cols in groups.items():
            rows = slice(None) if key is None else mask[:, cols[0]]
            Xr, Yr = Xs[rows], Y[rows][:, cols]
            if len(Xr) == 0:
                continue
            xm, ym = Xr.mean(0), Yr.mean(0)  # centre on the rows this group is fitted on
            # W = (Xc^T Xc + a I)^-1 Xc^T Yc = V diag(1 / (l + a)) V^T Xc^T Yc from the
            # eigenvectors of the (D, D) Gram matrix: an SVD of the tall (n, D) rows costs
            # seconds per fit (measured 15 s for 12,000 x 384 on 2 cores), this milliseconds
            Xc = Xr - xm
            lam, V = gram_eigh(Xc)  # (D,), (D, D)
            self.parts.append((cols, xm, ym, lam, V, V.T @ (Xc.T @ (Yr - ym))))

    def at(self, alpha: float) -> Ridge:
        out = Ridge(alpha)
        out.mu, out.sd = self.mu, self.sd
        out.W, out.b = np.zeros((self.D, self.K)), np.zeros(self.K)
        for cols, xm, ym, lam, V, proj in self.parts:
            out.W[:, cols] = V @ (proj / (lam + alpha)[:, None])
            out.b[cols] = ym - xm @ out.W[:, cols]
        return out


def fit_regression(Xtr, Ytr, Mtr, Xva, Yva, Mva, alphas=ALPHAS) -> Ridge:
    """The penalty with the lowest validation error, refit on train + validation."""
    path = RidgePath(Xtr, Ytr, Mtr)

    def err(a: float) -> float:
        p = path.at(a).predict(Xva)
        return float(np.nanmean(np.where(Mva, (p - Yva) ** 2, np.nan)))

    best = min(alphas, key=err)
    return Ridge(best).fit(
        np.concatenate([Xtr, Xva]), np.concatenate([Ytr, Yva]), np.concatenate([Mtr, Mva])
    )


def one_hot(labels: np.ndarray, classes: int) -> np.ndarray:
    """(n, C) int -> (n, C*classes)."""
    return np.eye(classes)[labels].reshape(len(labels), -1)


def predict_classes(model: Ridge, X: np.ndarray, classes: int) -> np.ndarray:
    """(n, C) labels: the argmax over each column's `classes` outputs."""
    return model.predict(X).reshape(len(X), -1, classes).argmax(-1)


def fit_classifier(Xtr, ytr, Xva, yva, classes: int, alphas=ALPHAS) -> Ridge:
    """Ridge on one-hot targets (several label columns at once), argmax per column to predict."""

    def acc(model: Ridge, X, y) -> float:
        return float((predict_classes(model, X, classes) == y).mean())

    path = RidgePath(Xtr, one_hot(ytr, classes))
    best = max(alphas, key=lambda a: acc(path.at(a), Xva, yva))
    return Ridge(best).fit(np.concatenate([Xtr, Xva]), one_hot(np.concatenate([ytr, yva]), classes))
