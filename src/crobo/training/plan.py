"""A run's numbers before it runs: batch in clips and pairs, steps, lr, visible patches, decoder.

The training loop and `crobo pretrain --plan` both take their schedule from `make_plan`, so the
printout is what the run will do:

    crobo pretrain --config crobo_vits16 --plan --clips 240000
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from crobo.config import PretrainConfig
from crobo.data.sampler import BatchPlan
from crobo.errors import ConfigError


@dataclass(frozen=True)
class RunPlan:
    batch: BatchPlan
    total_steps: int
    warmup_steps: int


def make_plan(cfg: PretrainConfig, num_clips: int, world_size: int) -> RunPlan:
    """The batch split and schedule of `cfg` on `num_clips` clips and `world_size` processes."""
    batch = BatchPlan(
        num_clips, cfg.data.repeats, cfg.optim.global_batch, cfg.optim.micro_batch, world_size
    )
    total = batch.steps_for(cfg.optim.epochs)
    if total < 1:
        raise ConfigError(
            f"optim.epochs={cfg.optim.epochs} gives no optimiser step with {num_clips} clips "
            f"({batch.steps_per_pass} steps per pass of {batch.clips_per_step} clips)"
        )
    return RunPlan(batch, total, batch.steps_for(cfg.optim.warmup_epochs))


def decoder_summary(cfg: PretrainConfig) -> dict[str, Any]:
    m = cfg.model
    cross = m.context == "patches" or m.aux_patches_loss
    return {
        "dim": m.decoder_dim,
        "depth": m.decoder_depth,
        "heads": m.decoder_heads,
        "mlp_hidden": m.decoder_mlp_width,
        "block": m.decoder_block if cross else "self_attention",
        "dropout": m.decoder_dropout,
        "source_positions": m.source_positions if cross else None,
        "second_pass": "patches" if m.aux_patches_loss else None,
    }


def plan_summary(cfg: PretrainConfig, plan: RunPlan) -> dict[str, Any]:
    """The JSON object `crobo pretrain --plan` prints."""
    b, m = plan.batch, cfg.model
    return {
        "method": cfg.method,
        "clips": b.num_clips,
        "repeats": b.repeats,
        "clips_per_step": b.clips_per_step,
        "pairs_per_step": b.pairs_per_step,
        "micro_batch": b.micro_batch,
        "pairs_per_micro_batch": b.micro_batch * b.repeats,
        "accum_steps": b.accum_steps,
        "world_size": b.world_size,
        "peak_lr": cfg.optim.peak_lr,
        "steps_total": plan.total_steps,
        "steps_warmup": plan.warmup_steps,
        "steps_per_pass": b.steps_per_pass,
        "epochs": cfg.optim.epochs,
        "passes": cfg.optim.epochs / b.repeats,
        "warmup_passes": cfg.optim.warmup_epochs / b.repeats,
        "img_size": m.img_size,
        "patch_size": m.patch_size,
        "num_patches": m.vit.num_patches,
        "mask_ratio": m.mask_ratio,
        "mask_count": m.mask_count,
        "visible_patches": m.num_visible,
        "target": cfg.views.target,
        "local_from": cfg.views.local_from,
        "resize_mode": cfg.views.resize_mode,
        "context": m.context,
        "decoder": decoder_summary(cfg),
    }
