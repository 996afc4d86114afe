"""95% intervals over videos for the probe's pooled figures.

Frames of one video are near-duplicates, so a figure's sampling unit is the video: every probe
metric is a ratio of sums over test videos (R^2 = 1 - sum SSE / sum SS, accuracy = sum correct /
sum cells), and its interval is the percentile bootstrap of that ratio with whole videos
resampled (Efron & Tibshirani 1993, ch. 13). The point estimate is the ratio on all videos, so it
equals the pooled figure computed frame by frame.

    num, den = per_video_sums(sq_err, groups), per_video_sums(sq_dev, groups)
    lo, hi = ratio_interval(num, den, complement=True)   # an interval for 1 - sum(num) / sum(den)
"""

from __future__ import annotations

import numpy as np

BOOTSTRAP = 2000  # resamples
LEVEL = 0.95


def per_video_sums(values: np.ndarray, groups: np.ndarray, videos: int) -> np.ndarray:
    """Sum of `values` (n, ...) per video: groups (n,) int in [0, videos) -> (videos,)."""
    values = np.asarray(values, np.float64).reshape(len(groups), -1).sum(1)  # (n,)
    return np.bincount(np.asarray(groups, np.int64), weights=values, minlength=videos)


def ratio_interval(
    num: np.ndarray,
    den: np.ndarray,
    complement: bool = False,
    resamples: int = BOOTSTRAP,
    seed: int = 0,
    level: float = LEVEL,
) -> tuple[float, float, float]:
    """(estimate, lo, hi) of sum(num) / sum(den) (or 1 minus it) with videos resampled.

    num, den (V,) per-video sums. Resamples whose denominator is 0 are dropped; with fewer than
    two videos the interval is (nan, nan).
    """
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    if num.shape != den.shape or num.ndim != 1:
        raise ValueError(
            f"num and den must be (V,) arrays of one shape, got {num.shape}, {den.shape}"
        )
    sign, offset = (-1.0, 1.0) if complement else (1.0, 0.0)
    total = den.sum()
    estimate = offset + sign * num.sum() / total if total > 0 else float("nan")
    if len(num) < 2 or not np.isfinite(estimate):
        return float(estimate), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(num), (resamples, len(num)))  # (R, V) video indices
    n, d = num[picks].sum(1), den[picks].sum(1)  # (R,)
    keep = d > 0
    stats = offset + sign * n[keep] / d[keep]
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return float(estimate), float(lo), float(hi)
