"""Pairs/s and achieved model FLOP/s of the CroBo training step, beside this machine's matmul rate.

    python benchmarks/pretrain_step.py [--batch 16] [--steps 4] [--sizes tiny small]

Prints, for ViT-Ti/16 and ViT-S/16 at 224 px (CroBo preset: 90% masked target, [CLS] context,
decoder 512x8), the step's pairs/s in fp32 and bf16 autocast, its model FLOP/s (analytic count,
crobo.models.flops) and the ratio to the dense matmul rate measured in the same run.
"""

from __future__ import annotations

import argparse
import time

import torch

from crobo.config import OptimConfig
from crobo.models.flops import pretrain_step_flops
from crobo.models.pretrain import ModelConfig, PretrainModel
from crobo.training.optim import build_optimizer


def matmul_rate(dtype: torch.dtype, n: int = 2048, reps: int = 10) -> float:
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    for _ in range(2):
        a @ b
    t = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (time.perf_counter() - t)


def step_rate(size: str, batch: int, steps: int, precision: str) -> tuple[float, float]:
    torch.manual_seed(0)
    cfg = ModelConfig(size=size)
    model = PretrainModel(cfg)
    opt = build_optimizer(model, OptimConfig(global_batch=batch))
    src, tgt = torch.randn(batch, 3, 224, 224), torch.randn(batch, 3, 224, 224)
    noise = torch.rand(batch, cfg.vit.num_patches)

    def one() -> None:
        ctx = (
            torch.autocast("cpu", dtype=torch.bfloat16)
            if precision == "bf16"
            else torch.autocast("cpu", enabled=False)
        )
        with ctx:
            loss, _, _ = model(src, tgt, noise)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    one()  # warm-up
    t = time.perf_counter()
    for _ in range(steps):
        one()
    pairs_s = batch * steps / (time.perf_counter() - t)
    return pairs_s, pairs_s * pretrain_step_flops(cfg)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--sizes", nargs="+", default=["tiny", "small"])
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    rates = {"fp32": matmul_rate(torch.float32), "bf16": matmul_rate(torch.bfloat16)}
    for k, v in rates.items():
        print(f"matmul 2048^3 {k}: {v / 1e9:8.1f} GFLOP/s")
    print(
        f"{'model':<10}{'prec':<6}{'pairs/s':>9}{'GFLOP/pair':>12}{'GFLOP/s':>10}{'of matmul':>11}"
    )
    for size in args.sizes:
        flops = pretrain_step_flops(ModelConfig(size=size))
        for prec in ("fp32", "bf16"):
            pairs, achieved = step_rate(size, args.batch, args.steps, prec)
            print(
                f"ViT-{size[0].upper()}/16  "
                f"{prec:<6}{pairs:9.2f}{flops / 1e9:12.1f}{achieved / 1e9:10.1f}"
                f"{achieved / rates[prec]:10.1%}"
            )


if __name__ == "__main__":
    main()
