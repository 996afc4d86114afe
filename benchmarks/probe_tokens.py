"""Is the what-is-where in the encoder but not in its [CLS]? The same ridge probe as
`crobo eval probe`, read out of different tokens of each frozen encoder:

  cls      the [CLS] after the final norm (what `crobo eval probe` reads)      D
  mean     the patch tokens averaged                                           D
  grid2    the patch tokens average-pooled to 2 x 2 cells, concatenated        4 D
  grid4    the same at 4 x 4 cells                                             16 D

for each `--encoder` and, by default, the set's supervised ceiling (cached by `crobo eval probe
--controls`) and a random ViT of the same architecture. If a trained encoder's patch tokens read
positions far better than its [CLS] while a random ViT's do not, the encoder has learned where
things are and the limit is what the [CLS] is made to carry; if its patch grid reads about what
the random ViT's does, the encoder has not learned it either.

    PYTHONPATH=src python benchmarks/probe_tokens.py --data CLEVR_SET --encoder RUN [...]
        [--no-controls] [--max-videos N] [--threads 2] [--cache FOLDER] [--val-fraction 0.2]

`--val-fraction` also reads each readout on a held-out share of the training videos (the
validation split of `crobo eval probe --val-fraction`), for choosing a readout or a recipe
without the test videos; the test column is unchanged by it.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from crobo.encoders import FrozenEncoder, load_encoder
from crobo.evaluation import controls as ctl
from crobo.evaluation.clevr_targets import load_clevr_set
from crobo.evaluation.common import embed_clips
from crobo.evaluation.probe_metrics import probe_features, validation_set

GRIDS = (2, 4)


class ReadoutViT(nn.Module):
    """A ViT whose forward gives its [CLS], its mean patch token and its patch tokens pooled to
    each grid in GRIDS, concatenated: (B, D * (2 + sum(g * g))). It replaces the ViT, not the
    encoder's forward: the probe's features pass (embed_clips) calls `encoder.vit` directly."""

    def __init__(self, vit: nn.Module):
        super().__init__()
        self.inner = vit
        self.cfg, self.embed_dim, self.patch_size = vit.cfg, vit.embed_dim, vit.patch_size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        tokens = self.inner.forward_features(x).float()  # (B, 1+N, D)
        B, n, D = tokens.shape
        side = math.isqrt(n - 1)
        patches = tokens[:, 1:].transpose(1, 2).reshape(B, D, side, side)  # (B, D, g, g)
        parts = [tokens[:, 0], tokens[:, 1:].mean(1)]
        parts += [F.adaptive_avg_pool2d(patches, g).flatten(1) for g in GRIDS]  # (B, D g g)
        return torch.cat(parts, 1)


def token_readout(enc: FrozenEncoder, name: str) -> FrozenEncoder:
    """`enc` with its ViT wrapped in ReadoutViT (same preprocessing)."""
    out = FrozenEncoder(ReadoutViT(enc.vit), name, crop=enc.crop, resize=enc.resize)
    return out.to(enc.mean.device)


def columns(dim: int) -> dict[str, slice]:
    """Which columns of a ReadoutViT's output each readout is, for a D = `dim` ViT."""
    out, at = {}, 0
    for name, width in (("cls", 1), ("mean", 1), *((f"grid{g}", g * g) for g in GRIDS)):
        out[name] = slice(at, at + width * dim)
        at += width * dim
    return out


def cached_features(readouts, data, cache: Path | None) -> tuple[dict, float]:
    """{encoder name: {video: (T', D*22)}} from the features pass, or from `cache` when it holds
    the same encoders (by cache_key) on the same videos."""
    keys = {r.name: r.cache_key for r in readouts}
    videos = [v.name for v in data.videos]
    if cache is not None and (cache / "meta.json").exists():
        meta = json.loads((cache / "meta.json").read_text())
        if meta["keys"] == keys and meta["videos"] == videos:
            with np.load(cache / "features.npz") as z:
                feats = {n: {v: z[f"{i}/{v}"] for v in videos} for i, n in enumerate(keys)}
            return feats, meta["seconds"]
    traj = embed_clips(readouts, [v.clip for v in data.videos], 0, 0, batch=64, stride=2)
    if traj.skipped:
        raise SystemExit(f"{len(traj.skipped)} videos could not be read: {traj.skipped[0]}")
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        arrays = {f"{i}/{v}": traj.features[n][v] for i, n in enumerate(keys) for v in videos}
        np.savez(cache / "features.npz", **arrays)
        meta = {"keys": keys, "videos": videos, "seconds": traj.seconds}
        (cache / "meta.json").write_text(json.dumps(meta))
    return traj.features, traj.seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, type=Path, help="a `crobo data clevr` folder")
    ap.add_argument("--encoder", action="append", default=[], help="run folder / checkpoint")
    ap.add_argument("--no-controls", action="store_true", help="leave out ceiling and random")
    ap.add_argument("--max-videos", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--cache", type=Path, help="keep the features here (.npz) and reuse them")
    ap.add_argument(
        "--val-fraction",
        type=float,
        default=0.0,
        help="also probe on this share of the training videos, held out (0 = none)",
    )
    ap.add_argument("--val-seed", type=int, default=0)
    ap.add_argument(
        "--readouts",
        default="cls,mean,grid2,grid4",
        help="which to probe, of cls, mean, grid2, grid4 (grid4's 3,072-d fits: ~4-5 min an "
        "encoder on 2 shared cores)",
    )
    args = ap.parse_args()
    wanted = args.readouts.split(",")
    known = list(columns(1))
    if unknown := [r for r in wanted if r not in known]:
        ap.error(f"--readouts: unknown {', '.join(unknown)}; valid: {', '.join(known)}")
    if args.threads:
        torch.set_num_threads(args.threads)
    start = time.perf_counter()
    data = load_clevr_set(args.data, 3, args.max_videos)
    val = validation_set(data, args.val_fraction, args.val_seed) if args.val_fraction else None
    encoders = [ctl.at_resolution(load_encoder(spec)) for spec in args.encoder]
    ceilings = set()  # trained on every training video: no val figure
    if not args.no_controls:
        cfg = ctl.probe_arch(encoders[0]) if encoders else ctl.parse_arch("tiny/8@64")
        ceiling, _ = ctl.ceiling(data, cfg, "cpu", args.data / "ceilings", progress=False)
        ceilings.add(len(encoders))
        encoders += [ceiling, ctl.floor(cfg, "cpu")]
    names = [f"{i}:{e.name}" for i, e in enumerate(encoders)]
    readouts = [token_readout(e, name) for e, name in zip(encoders, names)]
    feats_of, seconds = cached_features(readouts, data, args.cache)
    tests = sum(v.split == "test" for v in data.videos)
    print(
        f"\n{len(data.videos)} videos ({tests} test), every 2nd frame; ridge probe, 95% "
        f"bootstrap over test videos; features {seconds:.0f} s; motion (frame pairs) probed on "
        f"the [CLS] only\n"
    )
    head = f"{'encoder':<44} {'readout':<7} {'dim':>5}  {'positions R2 [95% CI]':<24} colour grid"
    head += "  val positions R2" if val else ""
    print(head + "\n" + "-" * len(head))
    for i, (r, name) in enumerate(zip(readouts, names)):
        feats, cols_of = feats_of[name], columns(r.embed_dim)
        width = next(iter(feats.values())).shape[1]
        if width != cols_of["grid4"].stop:
            raise SystemExit(f"{name}: features are {width}-d, not the readout's")
        for readout in wanted:
            cols = cols_of[readout]
            sub = {k: v[:, cols] for k, v in feats.items()}
            gap = 4 if readout == "cls" else 8  # 8: no pairs in 4 strided frames, no motion
            m = probe_features(data, sub, 2, gap, "ridge")["metrics"]
            pos, col = m["positions"], m["grid_color"]
            lo, hi = pos["r2_ci95"]
            line = (
                f"{name[:44]:<44} {readout:<7} {cols.stop - cols.start:>5}  "
                f"{pos['r2']:.3f} [{lo:.3f}, {hi:.3f}]     {col['accuracy']:<11.1%}"
            )
            if val and i not in ceilings:
                vpos = probe_features(val, sub, 2, gap, "ridge")["metrics"]["positions"]
                line += f"  {vpos['r2']:.3f} [{vpos['r2_ci95'][0]:.3f}, {vpos['r2_ci95'][1]:.3f}]"
            elif val:
                line += "  -"
            print(line, flush=True)
    print(f"\ntotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
