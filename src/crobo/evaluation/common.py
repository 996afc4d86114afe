"""What the analyses share: frozen encoders loaded and labelled, clips embedded frame by frame,
the output folder and its strict results.json, and the mean with a t-interval.

    encoders = load_encoders(["runs/crobo", "random:small"], "cpu", threads=0)
    traj = embed_clips(encoders, find_clips(["DAVIS/"]), frames=50, min_frames=50)
    out = prepare_out("out/straight", force=False)   # created later, by what writes into it
    write_json(out / "results.json", {"gain": mean_ci([0.1, 0.3, 0.2]).as_dict()})
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from crobo.encoders import FrozenEncoder, load_encoder
from crobo.errors import CroboError
from crobo.evaluation.clips import Chunk, Clip, iter_chunks, prefetch
from crobo.models.vit import size_label


def prepare_out(out: str | Path, force: bool) -> Path:
    """The output folder; an earlier result there is only replaced with --force. It is created
    when there is something to write, so a refused input leaves no empty folder behind."""
    out = Path(out)
    if (out / "results.json").exists() and not force:
        raise CroboError(
            f"{out}/results.json exists; choose another --out or pass --force to replace it"
        )
    return out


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


@dataclass(frozen=True)
class Interval:
    """mean ± half_width is the confidence interval (Student t, n - 1 degrees of freedom); a
    single value has no interval (half_width 0)."""

    mean: float
    half_width: float
    n: int
    std: float  # sample standard deviation (ddof 1; 0 for a single value)

    def __str__(self) -> str:
        return f"{self.mean:.1f} ± {self.half_width:.1f}" if self.n > 1 else f"{self.mean:.1f}"

    def as_dict(self) -> dict:
        """{"mean", "ci95" (the half-width, None for a single value), "std", "n"}."""
        half = self.half_width if self.n > 1 else None
        return {"mean": self.mean, "ci95": half, "std": self.std, "n": self.n}


def mean_ci(values, level: float = 0.95) -> Interval:
    """Mean of independent units (videos, clips, runs) with a two-sided t-interval."""
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("no values to average")
    if x.size == 1:
        return Interval(float(x[0]), 0.0, 1, 0.0)
    std = float(x.std(ddof=1))
    t = stats.t.ppf(0.5 + level / 2, df=x.size - 1)
    return Interval(float(x.mean()), float(t * std / np.sqrt(x.size)), int(x.size), std)


def labels_for(encoders: list[FrozenEncoder]) -> list[str]:
    """Unique report labels: the encoders' names, numbered where two share one."""
    names = [e.name for e in encoders]
    return [
        n if names.count(n) == 1 else f"{n}#{names[:i].count(n) + 1}" for i, n in enumerate(names)
    ]


def describe(enc: FrozenEncoder) -> str:
    """One line: which weights were used and at what input, so a wrong file is noticed before
    the numbers."""
    info = enc.load_info
    cfg = info.get("config") or {}
    at = f"at {enc.resolution} px (resize {enc.resize}, centre crop {enc.resolution})"
    if not cfg:
        seed = info.get("seed")
        return f"encoder {enc.name} ({info.get('spec')}): random init, seed {seed}, {at}"
    ignored = info.get("ignored") or []
    shown = f" ({', '.join(ignored[:4])}{' ...' if len(ignored) > 4 else ''})" if ignored else ""
    arch = f"{size_label(cfg['size'], cfg.get('blocks', 0))} ViT/{cfg['patch_size']}"
    return (
        f"encoder {enc.name} ({info.get('spec')}): {info.get('used')} tensors as a {arch} "
        f"({cfg['pos_embed']} positions, {cfg['num_registers']} registers, layer scale "
        f"{cfg['layer_scale']}), {at}; ignored {len(ignored)}{shown}"
    )


def load_encoders(specs: list[str], device: str, threads: int) -> list[FrozenEncoder]:
    """The encoders of `specs` on `device`, each described on stderr; threads 0 keeps torch's."""
    if threads:
        torch.set_num_threads(threads)
    encoders = [load_encoder(spec, device=device) for spec in specs]
    for enc in encoders:
        print(describe(enc), file=sys.stderr)
    return encoders


@dataclass
class Trajectories:
    """Per encoder label and video: the [CLS] features of its frames in order (T, D)."""

    features: dict[str, dict[str, np.ndarray]]
    skipped: list[tuple[str, str]]  # (video, reason)
    frames: int
    seconds: float


def embed_clips(
    encoders: list[FrozenEncoder],
    clips: list[Clip],
    frames: int,
    min_frames: int,
    batch: int = 25,
    progress: bool = True,
    stride: int = 1,
    desc: str = "features",
    tap: Callable[[Chunk], None] | None = None,
) -> Trajectories:
    """Decode (in a background thread), preprocess and encode the clips' first `frames` frames
    (every `stride`-th) with every encoder.

    Preprocessing happens in the loader thread once per distinct (crop, resize), so the main
    thread only runs the ViTs, on batches of up to `batch` frames gathered across clips (short
    clips, such as a probe set's 4 frames a video, would otherwise give the ViT tiny batches).
    `tap(chunk)` also runs in the loader thread, on every readable chunk in order (straightness
    accumulates its pixel baseline so). Clips shorter than `min_frames` or unreadable are left
    out and listed in `skipped`.
    """
    from tqdm import tqdm

    labels = labels_for(encoders)
    prep_of = {(e.crop, e.resize): e for e in encoders}

    def transform(stack: np.ndarray) -> dict:
        return {key: enc.preprocess(stack) for key, enc in prep_of.items()}

    skipped: list[tuple[str, str]] = []
    feats: dict[str, dict[str, np.ndarray]] = {label: {} for label in labels}
    parts: dict[int, dict[str, list[torch.Tensor]]] = {}  # clip -> label -> [(t, D)]
    pending: list[Chunk] = []  # readable chunks waiting for a full batch, in order
    n_frames, start = 0, time.perf_counter()
    bar = tqdm(total=len(clips), unit="video", desc=desc, disable=not progress)
    chunks = iter_chunks(clips, frames, batch, min_frames, transform, skipped, stride)

    def tapped(items: Iterator[Chunk]) -> Iterator[Chunk]:
        for chunk in items:  # runs in the loader thread too
            if tap is not None and not chunk.extra.get("broken"):
                tap(chunk)
            yield chunk

    def flush() -> None:
        """Encode the pending chunks as one batch per encoder and close the clips that ended."""
        full = [c for c in pending if len(c.frames)]
        sizes = [len(c.frames) for c in full]
        with torch.inference_mode():
            for label, enc in zip(labels, encoders) if full else ():
                key = (enc.crop, enc.resize)
                x = torch.cat([c.extra[key] for c in full]).to(enc.mean.device)  # (sum t, 3, S, S)
                out = enc.vit(x).float().cpu()  # (sum t, D)
                for c, part in zip(full, out.split(sizes)):
                    parts.setdefault(c.clip, {}).setdefault(label, []).append(part)
        for c in pending:
            if c.last:
                got = parts.pop(c.clip, {})
                for label in labels:
                    feats[label][clips[c.clip].name] = torch.cat(got[label]).numpy()  # (T, D)
        pending.clear()

    for chunk in prefetch(tapped(chunks)):
        if chunk.last:
            bar.update(1)
        if chunk.extra.get("broken"):  # drop what was read of this clip, encoded or not
            pending[:] = [c for c in pending if c.clip != chunk.clip]
            parts.pop(chunk.clip, None)
            continue
        pending.append(chunk)
        n_frames += len(chunk.frames)
        if sum(len(c.frames) for c in pending) >= batch:
            flush()
            bar.set_postfix(fps=f"{n_frames / (time.perf_counter() - start):.1f}")
    flush()
    bar.close()
    return Trajectories(feats, skipped, n_frames, time.perf_counter() - start)
