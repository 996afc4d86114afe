"""`crobo eval straightness`: perceptual straightness of [CLS] trajectories (Hénaff et al. 2019).

    crobo eval straightness --encoder runs/crobo --encoder random:small \
        --videos DAVIS/ --out out/straight

For each video the frames' [CLS] features z(t) form a trajectory; its local curvature is
    v_t = z(t+1) - z(t),  u_t = v_t / (|v_t| + 1e-8),  c_t = arccos(clip(u_t . u_(t+1), -1, 1)),
in degrees,
averaged over t per video, then over videos, with a 95% t-interval across videos. The paper's
protocol (the default): videos with at least 50 frames, their first 50 (48 angles each). The same
curvature of the raw frames (flattened pixels) is reported beside it as the pixel-space baseline.
Writes results.json, a PCA trajectory plot per video and a summary bar plot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from crobo.encoders import FrozenEncoder
from crobo.errors import DataError
from crobo.evaluation.clips import Chunk, Clip, find_clips
from crobo.evaluation.common import embed_clips, mean_ci, write_json
from crobo.figures import pyplot, save_figure

EPS = 1e-8


def curvature(z: np.ndarray | torch.Tensor) -> np.ndarray:
    """Trajectory (T, ...) -> (T-2,) local curvature angles in degrees."""
    z = (
        torch.as_tensor(np.asarray(z) if not isinstance(z, torch.Tensor) else z).double().flatten(1)
    )  # (T, D)
    v = z[1:] - z[:-1]  # (T-1, D)
    u = v / (v.norm(dim=1, keepdim=True) + EPS)
    cos = (u[:-1] * u[1:]).sum(dim=1).clamp(-1.0, 1.0)  # (T-2,)
    return torch.rad2deg(torch.arccos(cos)).numpy()


class RunningCurvature:
    """The same angles for a stream of large frames, holding only the last frame and step."""

    def __init__(self) -> None:
        self.prev: torch.Tensor | None = None
        self.prev_u: torch.Tensor | None = None
        self.angles: list[float] = []

    def push(self, frames: np.ndarray) -> None:
        """frames (T, ...) in order; may be called chunk by chunk."""
        for x in torch.from_numpy(np.ascontiguousarray(frames)).flatten(1):
            x = x.double()
            if self.prev is not None:
                v = x - self.prev
                u = v / (v.norm() + EPS)
                if self.prev_u is not None:
                    self.angles.append(
                        float(torch.rad2deg(torch.arccos((self.prev_u @ u).clamp(-1.0, 1.0))))
                    )
                self.prev_u = u
            self.prev = x


def pca_2d(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, D) -> (T, 2) coordinates on the first two principal components, and their variance
    shares."""
    z = np.asarray(z, dtype=np.float64)
    zc = z - z.mean(axis=0, keepdims=True)
    _, s, vt = np.linalg.svd(zc, full_matrices=False)
    share = s**2 / max((s**2).sum(), 1e-12)
    k = min(2, vt.shape[0])
    coords = zc @ vt[:k].T
    if k < 2:
        coords = np.pad(coords, ((0, 0), (0, 2 - k)))
    return coords, np.pad(share[:k], (0, 2 - k))


class PixelCurvatures:
    """The raw frames' curvature angles per clip: `embed_clips`' tap, fed chunk by chunk in the
    loader thread, one frame held per clip."""

    def __init__(self) -> None:
        self.running: dict[int, RunningCurvature] = {}

    def __call__(self, chunk: Chunk) -> None:
        self.running.setdefault(chunk.clip, RunningCurvature()).push(chunk.frames)

    def angles(self, clips: list[Clip]) -> dict[str, np.ndarray]:
        """{video name: (T-2,) angles in degrees} of the clips seen."""
        return {clips[i].name: np.asarray(r.angles) for i, r in self.running.items()}


def plot_trajectories(
    traj: dict[str, np.ndarray], curv: dict[str, float], video: str, path: Path
) -> Path:
    """One panel per encoder: the 2-D PCA of the video's trajectory, coloured by time, points
    joined."""
    plt = pyplot()
    n = len(traj)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 0.6, 3.2), squeeze=False)
    for ax, (label, z) in zip(axes[0], traj.items()):
        xy, share = pca_2d(z)
        ax.plot(xy[:, 0], xy[:, 1], color="0.6", lw=0.8, zorder=1)
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=np.arange(len(xy)), cmap="viridis", s=14, zorder=2)
        ax.set_title(f"{label}\ncurvature {curv[label]:.1f}°", fontsize=8)
        ax.set_xlabel(f"PC1 ({share[0]:.0%})", fontsize=7)
        ax.set_ylabel(f"PC2 ({share[1]:.0%})", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.colorbar(sc, ax=axes[0].tolist(), label="frame", shrink=0.8)
    fig.suptitle(video, fontsize=9, y=1.08)
    return save_figure(fig, path)


def plot_summary(rows: dict[str, dict], path: Path) -> Path:
    """Mean curvature per encoder (and pixels) with 95% intervals."""
    plt = pyplot()
    names = list(rows)
    means = [rows[n]["mean"] or 0.0 for n in names]
    errs = [rows[n]["ci95"] or 0.0 for n in names]
    fig, ax = plt.subplots(figsize=(1.1 * len(names) + 2, 3.2))
    ax.bar(
        names,
        means,
        yerr=errs,
        capsize=4,
        color=["0.6" if n == "pixels" else "tab:blue" for n in names],
    )
    ax.axhline(90, color="k", lw=0.6, ls="--")
    ax.set_ylabel("mean curvature (degrees)")
    ax.set_title("perceptual straightness (lower = straighter; 90° = random steps)", fontsize=8)
    ax.tick_params(axis="x", labelsize=7, rotation=20)
    fig.tight_layout()
    return save_figure(fig, path)


def run(
    encoders: list[FrozenEncoder],
    videos: list[str],
    out: Path,
    frames: int = 50,
    min_frames: int | None = None,
    batch: int = 25,
    max_videos: int = 0,
    plots: int = -1,
    davis_split: str = "val",
    progress: bool = True,
) -> dict:
    """The whole analysis; writes results.json and figures under `out`, returns the results."""
    clips = find_clips(videos, davis_split)
    if max_videos:
        clips = clips[:max_videos]
    min_frames = frames if min_frames is None else min_frames
    pixels = PixelCurvatures()
    traj = embed_clips(
        encoders, clips, frames, min_frames, batch, progress, desc="straightness", tap=pixels
    )
    pixel_angles = pixels.angles(clips)
    used = list(next(iter(traj.features.values())).keys()) if traj.features else []
    for v in [v for v in used if len(pixel_angles[v]) < 1]:  # fewer than 3 frames
        used.remove(v)
        traj.skipped.append((v, "fewer than 3 frames: a curvature needs two steps"))
    if not used:
        reasons = "; ".join(f"{n}: {r}" for n, r in traj.skipped[:5])
        raise DataError(
            f"no video had at least {max(min_frames, 3)} readable frames ({reasons}); a "
            "curvature needs 3 frames or more"
        )
    out.mkdir(parents=True, exist_ok=True)
    labels = list(traj.features)
    per_video = {
        label: {v: float(curvature(traj.features[label][v]).mean()) for v in used}
        for label in labels
    }
    per_video["pixels"] = {v: float(pixel_angles[v].mean()) for v in used}
    summary = {label: mean_ci(list(per_video[label].values())).as_dict() for label in per_video}
    figures = {
        "summary": str(plot_summary(summary, out / "straightness_summary.png").relative_to(out))
    }
    for i, v in enumerate(used):
        if plots >= 0 and i >= plots:
            break
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in v)
        path = plot_trajectories(
            {lb: traj.features[lb][v] for lb in labels},
            {lb: per_video[lb][v] for lb in labels},
            v,
            out / "trajectories" / f"{safe}.png",
        )
        figures[f"pca/{v}"] = str(path.relative_to(out))
    results = {
        "analysis": "straightness",
        "protocol": {
            "frames": frames,
            "min_frames": min_frames,
            "angles_per_video": frames - 2 if frames else None,
            "feature": "[CLS] after the final norm",
            "pixel_baseline": "raw decoded frames, flattened",
        },
        "encoders": {
            lb: {"name": e.name, "spec": e.load_info.get("spec", e.name), "embed_dim": e.embed_dim}
            for lb, e in zip(labels, encoders)
        },
        "summary": summary,
        "per_video": per_video,
        "videos": used,
        "skipped": [{"video": n, "reason": r} for n, r in traj.skipped],
        "throughput": {
            "frames": traj.frames,
            "seconds": traj.seconds,
            "frames_per_second": traj.frames / traj.seconds if traj.seconds else None,
        },
        "figures": figures,
    }
    write_json(out / "results.json", results)
    return results
