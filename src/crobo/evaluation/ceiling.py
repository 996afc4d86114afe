"""The probe's supervised ceiling: the encoder's own ViT architecture trained on the set's labels.

    vit, info = ceiling_vit(data, ViTConfig(size="tiny", img_size=64, patch_size=8), cache_root)

Linear heads on the [CLS] after the final norm are trained, with the ViT, to predict the probe's
targets in every frame of the set's fit videos (the first 80% of its training videos; the test
videos are never read, the last 20% give the training curve):
- positions: each colour slot's pixel centre, (x / W - 0.5) / 0.25 (about unit variance), mean
  squared error over the slots that are visible;
- grid colour, grid shape (per cell) and the object count: cross-entropy;
and a linear head on every patch token names the colour of the object centred in that patch (or
none), cross-entropy weighted by `dense`. The patch term gives 64 labels a frame instead of one
set: on the 4000-scene set it lifted the heads' validation positions R^2 after one epoch from
0.07 to 0.47 (docs/ANALYSIS.md). Frames are fed whole, resized to the architecture's input side
(as the probe feeds them); `flip` mirrors a frame and its labels (x -> W - x, grid and patch
columns reversed). AdamW, linear warm-up then cosine decay, bf16 autocast on CPUs that compute in
it (about 1.8x faster than fp32 on one with AMX), fp32 on others (`crobo.precision`).

Because the heads are linear in the [CLS], a linear probe on the trained [CLS] can read the same
targets; what the probe then measures is what this architecture can be made to hold at this
resolution on this set: the ceiling. The frames and their targets are in `ceiling_frames`, the
cache in `ceiling_cache`.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from crobo.evaluation.ceiling_frames import Frames, flip_batch, normalise, targets
from crobo.evaluation.clevr_targets import ClevrSet
from crobo.models.vit import VisionTransformer
from crobo.precision import autocast, resolve_precision


@dataclass(frozen=True)
class CeilingRecipe:
    """How the ceiling is trained (every field is part of the cache key).

    Args:
        epochs: passes over the fit frames.
        batch: frames per step.
        lr, min_lr: peak and final learning rate (linear warm-up, cosine decay).
        warmup: share of the steps spent warming up.
        weight_decay: AdamW's, on weights (not on biases, norms, tokens).
        flip: mirror half the frames, labels with them.
        dense: weight of the patch-token loss (each patch token names the colour of the object
            centred in it, or none); 0 = [CLS] heads only.
        precision: auto (bf16 where the CPU has AMX or AVX512-BF16, else fp32), bf16 or fp32.
        seed: initialisation, frame order and flips.
    """

    epochs: float = 10.0
    batch: int = 64
    lr: float = 1e-3
    min_lr: float = 1e-5
    warmup: float = 0.05
    weight_decay: float = 0.05
    flip: bool = True
    dense: float = 1.0
    precision: str = "auto"
    seed: int = 0

    def __post_init__(self) -> None:
        # one canonical type per field, so 10 and 10.0 epochs give the same cache key
        for f in dataclasses.fields(self):
            kind = {"float": float, "int": int, "bool": bool, "str": str}[str(f.type)]
            object.__setattr__(self, f.name, kind(getattr(self, f.name)))
        if self.epochs <= 0 or self.batch < 1 or self.lr <= 0 or not 0 <= self.warmup < 1:
            raise ValueError(
                f"ceiling recipe needs epochs > 0, batch >= 1, lr > 0, 0 <= warmup < 1 ({self})"
            )
        if self.precision not in ("auto", "bf16", "fp32"):
            raise ValueError(
                f"ceiling precision must be auto, bf16 or fp32, got {self.precision!r}"
            )


class CeilingHeads(nn.Module):
    """Linear read-outs of the tokens (B, 1+N, D): from the [CLS] positions (B, 2S), grid colour
    (B, G*G, C+1), grid shape (B, G*G, H+1), count (B, K); from each patch token the colour
    centred in it (B, N, C+1)."""

    def __init__(self, dim: int, slots: int, cells: int, colours: int, shapes: int, counts: int):
        super().__init__()
        self.cells, self.colours, self.shapes = cells, colours, shapes
        self.positions = nn.Linear(dim, 2 * slots)
        self.grid_colour = nn.Linear(dim, cells * colours)
        self.grid_shape = nn.Linear(dim, cells * shapes)
        self.count = nn.Linear(dim, counts)
        self.patch_colour = nn.Linear(dim, colours)

    def forward(self, tokens: torch.Tensor) -> dict[str, torch.Tensor]:
        z, B = tokens[:, 0], len(tokens)  # (B, D) the [CLS]
        return {
            "patch_colour": self.patch_colour(tokens[:, 1:]),  # (B, N, C+1)
            "positions": self.positions(z),
            "grid_colour": self.grid_colour(z).reshape(B, self.cells, self.colours),
            "grid_shape": self.grid_shape(z).reshape(B, self.cells, self.shapes),
            "count": self.count(z),
        }


def heads_for(data: ClevrSet, dim: int) -> CeilingHeads:
    return CeilingHeads(
        dim,
        data.slots,
        data.grid**2,
        len(data.colors) + 1,
        len(data.shapes) + 1,
        data.max_objects + 1,
    )


def loss_terms(out: dict[str, torch.Tensor], t: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    m = t["valid"].float()
    return {
        "positions": ((out["positions"].float() - t["positions"]) ** 2 * m).sum()
        / m.sum().clamp(min=1),
        "grid_colour": F.cross_entropy(
            out["grid_colour"].float().flatten(0, 1), t["grid_colour"].flatten()
        ),
        "grid_shape": F.cross_entropy(
            out["grid_shape"].float().flatten(0, 1), t["grid_shape"].flatten()
        ),
        "count": F.cross_entropy(out["count"].float(), t["count"]),
        "patch_colour": F.cross_entropy(
            out["patch_colour"].float().flatten(0, 1), t["patch_colour"].flatten()
        ),
    }


def total_loss(terms: dict[str, torch.Tensor], dense: float) -> torch.Tensor:
    """The [CLS] terms plus `dense` times the patch-token term."""
    return sum(v for k, v in terms.items() if k != "patch_colour") + dense * terms["patch_colour"]


@torch.no_grad()
def evaluate(
    vit: VisionTransformer,
    heads: CeilingHeads,
    frames: Frames,
    precision: str,
    reference: torch.Tensor,
) -> dict:
    """The heads' own figures on held-out frames: positions R^2 about `reference` (2S,) (the fit
    frames' mean position; the probe's figure is computed the same way), accuracies, losses."""
    vit.eval(), heads.eval()
    sums: dict[str, float] = {}
    sse = sst = hit_c = hit_n = 0.0
    for idx in torch.arange(len(frames)).split(256):
        t = targets(frames, idx)
        with autocast("cpu", precision):
            out = heads(vit.forward_features(normalise(frames.images[idx])).float())
        for k, v in loss_terms(out, t).items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(idx)
        m = t["valid"].float()
        sse += float(((out["positions"].float() - t["positions"]) ** 2 * m).sum())
        sst += float(((t["positions"] - reference) ** 2 * m).sum())
        hit_c += float((out["grid_colour"].argmax(-1) == t["grid_colour"]).float().mean()) * len(
            idx
        )
        hit_n += float((out["count"].argmax(-1) == t["count"]).float().mean()) * len(idx)
    n = len(frames)
    return {
        "val_loss": sum(v for k, v in sums.items() if k != "patch_colour") / n,  # [CLS] terms
        **{f"val_{k}_loss": v / n for k, v in sums.items()},
        "val_positions_r2": 1 - sse / sst if sst else float("nan"),
        "val_grid_colour_acc": hit_c / n,
        "val_count_acc": hit_n / n,
    }


def lr_at(step: int, total: int, r: CeilingRecipe) -> float:
    warm = int(r.warmup * total)
    if step < warm:
        return r.lr * (step + 1) / warm
    progress = (step - warm) / max(1, total - warm)
    return r.min_lr + 0.5 * (r.lr - r.min_lr) * (1 + math.cos(math.pi * progress))


def param_groups(modules: list[nn.Module], weight_decay: float) -> list[dict]:
    """Weight decay on matrices only (MAE's rule: no decay on biases, norms, tokens)."""
    decay, plain = [], []
    for module in modules:
        for p in module.parameters():
            (decay if p.ndim >= 2 and p.shape[0] > 1 else plain).append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": plain, "weight_decay": 0.0}]


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr, flush=True)


def train(
    vit: VisionTransformer,
    heads: CeilingHeads,
    fit: Frames,
    val: Frames,
    recipe: CeilingRecipe,
    grid: int,
    state: dict | None = None,
    save: Callable[[dict], None] | None = None,
    save_every_s: float = 120.0,
    evals: int = 10,
    label: str = "ceiling",
    progress: bool = True,
) -> dict:
    """Train, or resume from `state` (what `save` was given), and return the final state:
    {step, steps, seconds, curve, optimizer}. `save(state)` runs every `save_every_s` seconds.

    Step s of epoch e takes rows [s*B, (s+1)*B) of a permutation drawn from
    np.random.default_rng([seed, e]) (flips too), so a resumed run sees the same batches."""
    per_epoch = math.ceil(len(fit) / recipe.batch)
    total = max(1, round(recipe.epochs * per_epoch))
    opt = torch.optim.AdamW(param_groups([vit, heads], recipe.weight_decay), lr=recipe.lr)
    state = state or {"step": 0, "seconds": 0.0, "curve": []}
    if "optimizer" in state:
        opt.load_state_dict(state["optimizer"])
    m = fit.valid.float()
    reference = (fit.positions * m).sum(0) / m.sum(0).clamp(min=1)  # (2S,) fit mean position
    eval_at = {round(total * (i + 1) / evals) for i in range(evals)}
    step, curve = state["step"], state["curve"]
    start = last_save = last_print = time.perf_counter()
    first, run_loss, run_n, order = step, 0.0, 0, {}
    precision = resolve_precision(recipe.precision, torch.device("cpu"))[0]

    def snapshot() -> dict:
        seconds = state["seconds"] + time.perf_counter() - start
        return {
            "step": step,
            "steps": total,
            "seconds": seconds,
            "curve": curve,
            "optimizer": opt.state_dict(),
        }

    while step < total:
        epoch, b = divmod(step, per_epoch)
        if epoch not in order:
            rng = np.random.default_rng([recipe.seed, epoch])
            perm, flips = rng.permutation(len(fit)), rng.random(len(fit)) < 0.5
            order = {epoch: (torch.from_numpy(perm), torch.from_numpy(flips))}
        perm, flips = order[epoch]
        idx = perm[b * recipe.batch : (b + 1) * recipe.batch]
        x, t = normalise(fit.images[idx]), targets(fit, idx)
        if recipe.flip:
            x, t = flip_batch(x, t, grid, flips[idx])
        for g in opt.param_groups:
            g["lr"] = lr_at(step, total, recipe)
        vit.train(), heads.train()
        with autocast("cpu", precision):
            out = heads(vit.forward_features(x).float())
        loss = total_loss(loss_terms(out, t), recipe.dense)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        run_loss, run_n = run_loss + loss.item(), run_n + 1
        now = time.perf_counter()
        if step in eval_at:
            row = {
                "step": step,
                "epoch": round(step / per_epoch, 3),
                "seconds": round(snapshot()["seconds"], 1),
                "train_loss": run_loss / run_n,
                **evaluate(vit, heads, val, precision, reference),
            }
            curve.append(row)
            run_loss, run_n = 0.0, 0
            _say(
                progress,
                f"{label}: step {step}/{total}, train loss {row['train_loss']:.3f}, "
                f"val loss {row['val_loss']:.3f}, val positions R2 (heads) "
                f"{row['val_positions_r2']:.3f}, colour grid {row['val_grid_colour_acc']:.1%}",
            )
        if now - last_print > 30:
            rate = (step - first) * recipe.batch / (now - start)
            _say(
                progress,
                f"{label}: step {step}/{total} ({step / total:.0%}), loss "
                f"{loss.item():.3f}, {rate:.0f} frames/s, ETA "
                f"{(total - step) * recipe.batch / rate / 60:.1f} min",
            )
            last_print = now
        if save is not None and now - last_save > save_every_s and step < total:
            save(snapshot())
            last_save = now
    return snapshot()
