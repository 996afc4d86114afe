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

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from crobo.encoders import FrozenEncoder, load_encoder
from crobo.errors import CroboError, DataError
from crobo.evaluation.clips import Clip, find_clips, iter_chunks, prefetch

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


def mean_ci(values: list[float] | np.ndarray, level: float = 0.95) -> dict:
    """Mean and a Student-t confidence interval across videos (half-width None for one value)."""
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return {"mean": None, "ci95": None, "std": None, "n": 0}
    half = None
    if len(x) > 1:
        half = float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    return {
        "mean": float(x.mean()),
        "ci95": half,
        "std": float(x.std(ddof=1)) if len(x) > 1 else 0.0,
        "n": int(len(x)),
    }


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


@dataclass
class Trajectories:
    """Per encoder label and video: the [CLS] trajectory (T, D); per video: the pixel angles."""

    features: dict[str, dict[str, np.ndarray]]
    pixel_angles: dict[str, np.ndarray]
    skipped: list[tuple[str, str]]
    frames: int
    seconds: float


def labels_for(encoders: list[FrozenEncoder]) -> list[str]:
    """Unique report labels: the encoders' names, numbered where two share one."""
    names = [e.name for e in encoders]
    return [
        n if names.count(n) == 1 else f"{n}#{names[:i].count(n) + 1}" for i, n in enumerate(names)
    ]


def embed_clips(
    encoders: list[FrozenEncoder],
    clips: list[Clip],
    frames: int,
    min_frames: int,
    batch: int = 25,
    pixels: bool = True,
    progress: bool = True,
    stride: int = 1,
    desc: str = "straightness",
) -> Trajectories:
    """Decode (in a background thread), preprocess and encode the clips' first frames with every
    encoder.

    Preprocessing happens in the loader thread once per distinct (crop, resize), so the main
    thread only runs the ViTs; the pixel curvature is accumulated there as well.
    """
    from tqdm import tqdm

    labels = labels_for(encoders)
    prep_of = {(e.crop, e.resize): e for e in encoders}
    running: dict[int, RunningCurvature] = {}

    def transform(stack: np.ndarray) -> dict:
        return {key: enc.preprocess(stack) for key, enc in prep_of.items()}

    skipped: list[tuple[str, str]] = []
    feats: dict[str, dict[str, np.ndarray]] = {label: {} for label in labels}
    pix: dict[str, np.ndarray] = {}
    parts: dict[str, list[torch.Tensor]] = {label: [] for label in labels}
    n_frames, start = 0, time.perf_counter()
    bar = tqdm(total=len(clips), unit="video", desc=desc, disable=not progress)
    chunks = iter_chunks(clips, frames, batch, min_frames, transform, skipped, stride)

    def with_pixels(items):
        for chunk in items:  # runs in the loader thread too
            if pixels and not chunk.extra.get("broken"):
                running.setdefault(chunk.clip, RunningCurvature()).push(chunk.frames)
            yield chunk

    for chunk in prefetch(with_pixels(chunks)):
        name = clips[chunk.clip].name
        if chunk.last:
            bar.update(1)
        if chunk.extra.get("broken"):
            parts = {label: [] for label in labels}
            running.pop(chunk.clip, None)
            continue
        with torch.inference_mode():
            for label, enc in zip(labels, encoders) if len(chunk.frames) else ():
                x = chunk.extra[(enc.crop, enc.resize)].to(enc.mean.device)
                parts[label].append(enc.vit(x).float().cpu())  # (t, D)
        n_frames += len(chunk.frames)
        bar.set_postfix(fps=f"{n_frames / (time.perf_counter() - start):.1f}")
        if chunk.last:
            for label in labels:
                feats[label][name] = torch.cat(parts[label]).numpy()  # (T, D)
                parts[label] = []
            if pixels:
                pix[name] = np.asarray(running.pop(chunk.clip).angles)
    bar.close()
    return Trajectories(feats, pix, skipped, n_frames, time.perf_counter() - start)


def plot_trajectories(
    traj: dict[str, np.ndarray], curv: dict[str, float], video: str, path: Path
) -> Path:
    """One panel per encoder: the 2-D PCA of the video's trajectory, coloured by time, points
    joined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    return _save(fig, path)


def plot_summary(rows: dict[str, dict], path: Path) -> Path:
    """Mean curvature per encoder (and pixels) with 95% intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path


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
    traj = embed_clips(encoders, clips, frames, min_frames, batch, progress=progress)
    used = list(next(iter(traj.features.values())).keys()) if traj.features else []
    for v in [v for v in used if len(traj.pixel_angles[v]) < 1]:  # fewer than 3 frames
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
    per_video["pixels"] = {v: float(traj.pixel_angles[v].mean()) for v in used}
    summary = {label: mean_ci(list(per_video[label].values())) for label in per_video}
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


def _finite(obj):
    """NaN and infinities -> None, recursively (strict JSON has no NaN)."""
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_json(path: Path, obj) -> Path:
    """Strict JSON (a value that is not finite is written as null), written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(_finite(obj), indent=1, allow_nan=False))
    tmp.replace(path)
    return path


def prepare_out(out: str | Path, force: bool) -> Path:
    """The output folder; an earlier result there is only replaced with --force. It is created
    when there is something to write, so a refused input leaves no empty folder behind."""
    out = Path(out)
    if (out / "results.json").exists() and not force:
        raise CroboError(
            f"{out}/results.json exists; choose another --out or pass --force to replace it"
        )
    return out


def add_encoder_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--encoder",
        action="append",
        required=True,
        metavar="SPEC",
        help="run folder, checkpoint, .safetensors, DINOv2/MAE file or random:<size>[:<seed>]; "
        "repeatable",
    )
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    parser.add_argument(
        "--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)"
    )


def load_encoders(specs: list[str], device: str, threads: int) -> list[FrozenEncoder]:
    if threads:
        torch.set_num_threads(threads)
    encoders = [load_encoder(spec, device=device) for spec in specs]
    for enc in encoders:  # which keys were used, so a wrong file is noticed before the numbers
        info = enc.load_info
        ignored = info.get("ignored") or []
        cfg = info.get("config") or {}
        at = f"at {enc.resolution} px (resize {enc.resize}, centre crop {enc.resolution})"
        if not cfg:
            print(
                f"encoder {enc.name} ({info.get('spec')}): random init, seed "
                f"{info.get('seed')}, {at}",
                file=sys.stderr,
            )
            continue
        print(
            f"encoder {enc.name} ({info.get('spec')}): {info.get('used')} tensors as a "
            f"{cfg['size']} "
            f"ViT/{cfg['patch_size']} ({cfg['pos_embed']} positions, {cfg['num_registers']} "
            "registers, layer scale "
            f"{cfg['layer_scale']}), {at}; ignored {len(ignored)}"
            + (
                f" ({', '.join(ignored[:4])}{' ...' if len(ignored) > 4 else ''})"
                if ignored
                else ""
            ),
            file=sys.stderr,
        )
    return encoders


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="crobo eval straightness", description=__doc__.split("\n\n")[0]
    )
    add_encoder_args(parser)
    parser.add_argument(
        "--videos",
        nargs="+",
        required=True,
        metavar="PATH",
        help="video files, frame folders, folders of them, or a DAVIS root "
        "(ImageSets/2017/val.txt)",
    )
    parser.add_argument("--out", required=True, help="output folder (results.json, figures)")
    parser.add_argument(
        "--frames", type=int, default=50, help="first frames used per video (0 = all)"
    )
    parser.add_argument(
        "--min-frames", type=int, default=None, help="skip shorter videos (default: --frames)"
    )
    parser.add_argument("--davis-split", default="val", help="DAVIS ImageSets/2017/<split>.txt")
    parser.add_argument(
        "--max-videos", type=int, default=0, help="use at most this many videos (0 = all)"
    )
    parser.add_argument(
        "--plots", type=int, default=-1, help="PCA plots for the first N videos (-1 = all)"
    )
    parser.add_argument("--batch", type=int, default=25, help="frames per encoder batch")
    parser.add_argument(
        "--force", action="store_true", help="replace an earlier results.json in --out"
    )
    args = parser.parse_args(argv)
    if args.frames in (1, 2) or args.frames < 0:
        raise CroboError(
            f"--frames {args.frames}: a curvature needs at least 3 frames (0 = all frames)"
        )
    out = prepare_out(args.out, args.force)
    encoders = load_encoders(args.encoder, args.device, args.threads)
    res = run(
        encoders,
        args.videos,
        out,
        args.frames,
        args.min_frames,
        args.batch,
        args.max_videos,
        args.plots,
        args.davis_split,
    )
    for label, row in res["summary"].items():
        ci = f" ± {row['ci95']:.2f}" if row["ci95"] is not None else ""
        print(f"{label:>24}: {row['mean']:.2f}°{ci} over {row['n']} videos")
    print(
        f"wrote {out / 'results.json'} ({len(res['figures'])} figures, {len(res['skipped'])} "
        "videos skipped)"
    )
    return 0
