"""CroBo training-step throughput, model FLOP/s over the measured bf16 matmul rate, and peak memory.

    # GPU: ViT-S/16 and ViT-B/16, batch 128 and 256
    python benchmarks/gpu_pretrain.py
    # small, on a CPU
    python benchmarks/gpu_pretrain.py --device cpu --sizes tiny --batches 2 4 --steps 2

Uses the training loop's settings: bf16 autocast, fused AdamW on CUDA, TF32 matmuls, optional
torch.compile. Peak memory is torch.cuda.max_memory_allocated on a GPU, the process's peak RSS
growth on a CPU (a proxy).
"""

from __future__ import annotations

import argparse
import resource
import time

import torch

from crobo.config import OptimConfig
from crobo.models.flops import pretrain_step_flops
from crobo.models.pretrain import ModelConfig, PretrainModel
from crobo.training.optim import build_optimizer


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def matmul_rate(device: torch.device, n: int, reps: int = 20) -> float:
    a = torch.randn(n, n, device=device, dtype=torch.bfloat16)
    b = torch.randn(n, n, device=device, dtype=torch.bfloat16)
    for _ in range(3):
        a @ b
    sync(device)
    t = time.perf_counter()
    for _ in range(reps):
        a @ b
    sync(device)
    return 2 * n**3 * reps / (time.perf_counter() - t)


def rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB (Linux)


def measure(size: str, batch: int, steps: int, device: torch.device, compile_model: bool) -> dict:
    torch.manual_seed(0)
    cfg = ModelConfig(size=size)
    model = PretrainModel(cfg).to(device)
    opt = build_optimizer(model, OptimConfig(global_batch=batch))
    fwd = torch.compile(model) if compile_model else model
    src = torch.randn(batch, 3, 224, 224, device=device)
    tgt = torch.randn(batch, 3, 224, 224, device=device)
    noise = torch.rand(batch, cfg.vit.num_patches, device=device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    rss0 = rss_gb()

    def one() -> None:
        with torch.autocast(device.type, dtype=torch.bfloat16):
            loss, _, _ = fwd(src, tgt, noise)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    for _ in range(2):
        one()
    sync(device)
    t = time.perf_counter()
    for _ in range(steps):
        one()
    sync(device)
    rate = batch * steps / (time.perf_counter() - t)
    peak = (
        torch.cuda.max_memory_allocated(device) / 2**30
        if device.type == "cuda"
        else rss_gb() - rss0
    )
    return {"pairs_s": rate, "flops_s": rate * pretrain_step_flops(cfg), "peak_gb": peak}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--sizes", nargs="+", default=["small", "base"])
    parser.add_argument("--batches", nargs="+", type=int, default=[128, 256])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--compile", action="store_true")
    args = parser.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
        print(f"device: {torch.cuda.get_device_name(device)}")
    else:
        print(f"device: cpu, {torch.get_num_threads()} threads")
    peak_rate = matmul_rate(device, 8192 if device.type == "cuda" else 1024)
    print(f"bf16 matmul: {peak_rate / 1e12:.3f} TFLOP/s")
    print(f"{'model':<10}{'batch':>6}{'pairs/s':>10}{'TFLOP/s':>9}{'of bf16':>9}{'peak GB':>9}")
    for size in args.sizes:
        for batch in args.batches:
            try:
                r = measure(size, batch, args.steps, device, args.compile)
                if device.type == "cuda":
                    torch.cuda.empty_cache()  # the step's tensors died with measure()
            except torch.OutOfMemoryError:
                print(f"ViT-{size[0].upper()}/16 {batch:>6}  out of memory")
                torch.cuda.empty_cache()
                continue
            print(
                f"ViT-{size[0].upper()}/16 {batch:>6}{r['pairs_s']:10.1f}{r['flops_s'] / 1e12:9.3f}"
                f"{r['flops_s'] / peak_rate:9.1%}{r['peak_gb']:9.2f}"
            )


if __name__ == "__main__":
    main()
