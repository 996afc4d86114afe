"""Feature statistics as LeRobot v3.0 stores them: per episode in ``meta/episodes/...parquet``
(columns ``stats/<feature>/<stat>``) and aggregated over the dataset in ``meta/stats.json``.

    stats = [episode_stats({"action": actions}, {"observation.images.top": frames})]
    dataset = aggregate(stats)   # {"action": {"min", "max", "mean", "std", "count", "q01", ...}}

The layout follows LeRobot 0.6.1 (``lerobot/datasets/compute_stats.py``): a vector feature's
statistics have its shape (D,); a video's are per channel, shape (3, 1, 1), on frames scaled to
[0, 1] and sampled (``sample_indices``: 100 evenly spaced frames for up to ~500, T^0.75 above,
downsampled to ~150 px when 300 px or more). ``count`` is the number of rows (frames, or sampled
frames for videos), shape (1,). The dataset's mean and std combine the episodes' exactly; its
quantiles are the episodes' weighted by count, as LeRobot aggregates them. An episode's
quantiles here are exact (LeRobot estimates them from a histogram).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


def sample_indices(length: int) -> np.ndarray:
    """The frames of an episode of `length` that LeRobot samples for image statistics."""
    count = max(min(length, 100), min(int(length**0.75), 10_000))
    return np.round(np.linspace(0, length - 1, count)).astype(int)


def vector_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of (T, D) values over the T rows: each (D,), count (1,)."""
    values = np.asarray(values, np.float64)
    stats = {
        "min": values.min(0),
        "max": values.max(0),
        "mean": values.mean(0),
        "std": values.std(0),
        "count": np.array([len(values)]),
    }
    for key, q in QUANTILES.items():
        stats[key] = np.quantile(values, q, axis=0)
    return stats


def video_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel statistics of (T, H, W, 3) uint8 frames on LeRobot's sample, in [0, 1]:
    each (3, 1, 1), count (1,) = the frames sampled."""
    picked = frames[sample_indices(len(frames))]  # (N, H, W, 3)
    height, width = picked.shape[1:3]
    if max(height, width) >= 300:  # LeRobot's auto_downsample_height_width
        step = int(max(height, width) / 150)
        picked = picked[:, ::step, ::step]
    pixels = picked.reshape(-1, 3)  # (N*H*W, 3) uint8
    per_channel = []
    for c in range(3):
        # a histogram of the 256 levels gives every statistic exactly, without a float copy
        hist = np.bincount(pixels[:, c], minlength=256).astype(np.float64)  # (256,)
        levels = np.arange(256) / 255.0
        total = hist.sum()
        mean = (hist * levels).sum() / total
        cdf = np.cumsum(hist) / total
        stats = {
            "min": levels[np.flatnonzero(hist)[0]],
            "max": levels[np.flatnonzero(hist)[-1]],
            "mean": mean,
            "std": np.sqrt((hist * (levels - mean) ** 2).sum() / total),
        }
        for key, q in QUANTILES.items():
            stats[key] = levels[np.searchsorted(cdf, q)]
        per_channel.append(stats)
    out = {k: np.array([s[k] for s in per_channel]).reshape(3, 1, 1) for k in per_channel[0]}
    out["count"] = np.array([len(picked)])
    return out


def episode_stats(
    vectors: Mapping[str, np.ndarray], videos: Mapping[str, np.ndarray]
) -> dict[str, dict[str, np.ndarray]]:
    """One episode's statistics: vectors {key: (T, D)}, videos {key: (T, H, W, 3) uint8}."""
    stats = {key: vector_stats(v) for key, v in vectors.items()}
    return stats | {key: video_stats(f) for key, f in videos.items()}


def aggregate(episodes: Sequence[Mapping[str, Mapping[str, np.ndarray]]]) -> dict[str, dict]:
    """The dataset's statistics from its episodes' (LeRobot's aggregate_stats)."""
    out = {}
    for key in episodes[0]:
        parts = [e[key] for e in episodes]
        counts = np.stack([p["count"] for p in parts]).astype(np.float64)  # (E, 1)
        means = np.stack([p["mean"] for p in parts])  # (E, *shape)
        weights = counts.reshape(-1, *[1] * (means.ndim - 1))  # (E, 1, ...) broadcasts
        total = counts.sum()
        mean = (means * weights).sum(0) / total
        variance = ((np.stack([p["std"] for p in parts]) ** 2 + (means - mean) ** 2) * weights).sum(
            0
        ) / total
        out[key] = {
            "min": np.min(np.stack([p["min"] for p in parts]), 0),
            "max": np.max(np.stack([p["max"] for p in parts]), 0),
            "mean": mean,
            "std": np.sqrt(variance),
            "count": np.array([int(total)]),
        }
        for q in QUANTILES:
            out[key][q] = (np.stack([p[q] for p in parts]) * weights).sum(0) / total
    return out


def as_lists(stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, list]]:
    """Statistics as nested lists (JSON, or parquet cells)."""
    return {key: {k: np.asarray(v).tolist() for k, v in s.items()} for key, s in stats.items()}
