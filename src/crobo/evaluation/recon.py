"""`crobo eval recon`: what the reference view's [CLS] carries, shown as reconstructions.

    crobo eval recon --encoder runs/crobo --videos clip.mp4 --out out/recon --samples 8

The training setup at inference (the paper's reconstruction analysis): the reference (global)
view is encoded whole, the target crop is encoded from its visible patches (90% removed by
default), and the run's own decoder reconstructs the target from `[reference CLS ; visible target
tokens]`. The context gain (`context_gain`) is measured on `--gain-pairs` pairs: the masked-patch
loss with another clip's reference minus the loss with the pair's own; > 0 means the decoder uses
the reference [CLS]. Needs a crobo pre-training checkpoint (encoder + decoder). One figure per
sample (reference | masked target | reconstruction | ground truth) with its masked-patch error, a
grid of all samples and results.json. Sample i draws its frame, crops, flip and mask from
np.random.default_rng([seed, i]).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from crobo.config import PretrainConfig
from crobo.data.transforms import normalize_uint8
from crobo.data.views import ViewSampler
from crobo.errors import CheckpointError, ConfigError, CroboError
from crobo.evaluation import context_gain
from crobo.evaluation.clips import Clip, frames_at
from crobo.evaluation.common import write_json
from crobo.models.pretrain import PretrainModel
from crobo.models.recon_figure import masked_patch_error, save_reconstruction_figure
from crobo.runs import load_pretrain


def load_pretrain_model(spec: str | Path) -> tuple[PretrainModel, PretrainConfig, str]:
    """(model with its decoder, the run's config, a name) from a run folder or pre-training
    checkpoint."""
    text = str(spec)
    path = Path(text)
    if text.startswith("random:") or path.suffix == ".safetensors":
        raise CheckpointError(
            f"'{spec}' is a bare encoder; reconstructions need the run's decoder too: give a crobo "
            "run folder or its checkpoints/*.pt"
        )
    model, cfg, ckpt = load_pretrain(path)
    return model, cfg, f"{cfg.method}@{ckpt['step']}"


def override_config(
    cfg: PretrainConfig,
    mask_ratio: float | None,
    target: str | None,
    global_scale: list[float] | None,
    local_scale: list[float] | None,
    flip_prob: float | None,
) -> PretrainConfig:
    """The run's config with the figure's settings replaced (validated like any config)."""
    model = (
        cfg.model if mask_ratio is None else dataclasses.replace(cfg.model, mask_ratio=mask_ratio)
    )
    changes = {
        k: v
        for k, v in (
            ("target", target),
            ("flip_prob", flip_prob),
            ("global_scale", tuple(global_scale) if global_scale else None),
            ("local_scale", tuple(local_scale) if local_scale else None),
        )
        if v is not None
    }
    try:
        views = dataclasses.replace(cfg.views, **changes)
        return dataclasses.replace(cfg, model=model, views=views)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def sample_pairs(
    clips: list[Clip], views: ViewSampler, count: int, num_patches: int, seed: int
) -> list[dict]:
    """`count` view pairs, sample i from clip i mod len(clips) with np.random.default_rng([seed,
    i])."""
    out = []
    for i in range(count):
        rng = np.random.default_rng([seed, i])
        clip = clips[i % len(clips)]
        total = len(clip.files) if clip.files else clip.num_frames()
        later = None
        if views.cfg.needs_later_frame:
            lo, hi = views.cfg.frame_gap
            if total <= lo:
                raise CroboError(
                    f"{clip.path} has {total} frames, too few for views.frame_gap {lo}-{hi}"
                )
            gap = int(rng.integers(lo, min(hi, total - 1) + 1))
            index = int(rng.integers(0, total - gap))
            got = frames_at(clip, [index, index + gap])
            frame, later = got[index], got[index + gap]
        else:
            index = int(rng.integers(0, total))
            frame = frames_at(clip, [index])[index]
        pair = views(frame, later, rng)
        out.append(
            {
                "clip": clip.name,
                "frame": index,
                "source": pair.source,
                "target": pair.target,
                "source_box": pair.source_box,
                "target_box": pair.target_box,
                "noise": rng.random(num_patches, dtype=np.float32),
            }
        )
    return out


@torch.no_grad()
def run(
    spec: str,
    clips: list[Clip],
    out: Path,
    samples: int = 8,
    seed: int = 0,
    mask_ratio: float | None = None,
    target: str | None = None,
    global_scale=None,
    local_scale=None,
    flip_prob: float | None = None,
    gain_pairs: int = 256,
) -> dict:
    """Reconstruct `samples` view pairs; measure the context gain on `gain_pairs` pairs (the
    first `samples` of them are the figure's; 0: no gain); write figures and results.json under
    `out`."""
    model, cfg, name = load_pretrain_model(spec)
    out.mkdir(parents=True, exist_ok=True)
    cfg = override_config(cfg, mask_ratio, target, global_scale, local_scale, flip_prob)
    model.cfg = cfg.model  # same weights; only the mask ratio of the figure changes
    if not model.uses_source:
        raise CroboError(
            f"{spec} was trained without a source view (context 'none', e.g. MAE): there is no "
            "reference [CLS] to reconstruct from"
        )
    vit = cfg.model.vit
    every = sample_pairs(
        clips, ViewSampler(cfg.views, vit.img_size), max(samples, gain_pairs), vit.num_patches, seed
    )
    src_all = normalize_uint8(torch.from_numpy(np.stack([p["source"] for p in every])))
    tgt_all = normalize_uint8(torch.from_numpy(np.stack([p["target"] for p in every])))
    noise_all = torch.from_numpy(np.stack([p["noise"] for p in every]))  # (n, N)
    gain = None
    if gain_pairs:
        names = [p["clip"] for p in every[:gain_pairs]]
        per_pair = context_gain.losses(
            model, src_all[:gain_pairs], tgt_all[:gain_pairs], noise_all[:gain_pairs], names
        )
        gain = context_gain.summarise(per_pair, names)
    pairs = every[:samples]
    src, tgt, noise = src_all[:samples], tgt_all[:samples], noise_all[:samples]  # (B, 3, S, S)
    _, pred, mask = model(src, tgt, noise)
    errors = masked_patch_error(tgt, pred, mask, vit.patch_size, cfg.model.norm_pix_loss).tolist()
    figures, rows = {}, []
    for i, p in enumerate(pairs):
        path = save_reconstruction_figure(
            src[i : i + 1],
            tgt[i : i + 1],
            pred[i : i + 1],
            mask[i : i + 1],
            vit.patch_size,
            cfg.model.norm_pix_loss,
            out / "samples" / f"sample_{i:03d}.png",
            title=f"{name}: {p['clip']} frame {p['frame']}",
            errors=[errors[i]],
        )
        figures[f"sample/{i}"] = str(path.relative_to(out))
        rows.append(
            {
                "clip": p["clip"],
                "frame": p["frame"],
                "source_box": list(p["source_box"]),
                "target_box": list(p["target_box"]),
                "masked_mse": errors[i],
            }
        )
    k = min(samples, 8)
    grid = save_reconstruction_figure(
        src[:k],
        tgt[:k],
        pred[:k],
        mask[:k],
        vit.patch_size,
        cfg.model.norm_pix_loss,
        out / "reconstructions.png",
        title=f"{name}, mask {cfg.model.mask_ratio:.0%}",
        errors=errors[:k],
    )
    figures = {"grid": str(grid.relative_to(out)), **figures}
    results = {
        "analysis": "recon",
        "encoder": {"name": name, "spec": str(spec)},
        "seed": seed,
        "mask_ratio": cfg.model.mask_ratio,
        "views": dataclasses.asdict(cfg.views),
        "img_size": vit.img_size,
        "masked_mse": {"mean": float(np.mean(errors)), "per_sample": errors},
        "error_space": "per-patch normalised pixels"
        if cfg.model.norm_pix_loss
        else "ImageNet-normalised pixels",
        "context_gain": gain,
        "samples": rows,
        "figures": figures,
    }
    write_json(out / "results.json", results)
    return results
