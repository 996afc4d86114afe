"""Per-GPU micro-batch that fits a GPU's memory, estimated on a CPU from what autograd keeps.

    PYTHONPATH=src python benchmarks/gpu_memory_estimate.py                      # ViT-S/B/L, 80 GB
    PYTHONPATH=src python benchmarks/gpu_memory_estimate.py \
        --sizes small --gpu-gb 40 --config crobo_vits16

Without a GPU, the memory of one CroBo training step at 224 px is counted rather than timed:
  - fixed: fp32 parameters, their gradients and AdamW's two moments (16 bytes per parameter);
  - per sample: the bytes of every tensor autograd saves for the backward pass during one bf16
    autocast forward (`torch.autograd.graph.saved_tensors_hooks`, storages counted once,
    parameters excluded), measured at two batch sizes so that the per-batch constant (autocast's
    bf16 weight copies) and the per-sample slope separate. Attention is counted as
    `scaled_dot_product_attention` saves it (q, k, v, output, log-sum-exp: the fused kernels a
    GPU runs), not the CPU's bf16 matmul form, which keeps the (L x L) probabilities.
The largest batch is (usable - fixed - constant) / per-sample, with `--headroom` of the card
left for the backward pass's transient gradients, the allocator's fragmentation and the CUDA
context. It is an estimate: on a GPU, `benchmarks/gpu_pretrain.py` measures the real peak.
"""

from __future__ import annotations

import argparse
import sys

import torch
import torch.nn.functional as F

import crobo.models.vit as vit
from crobo.config import load_config
from crobo.models.pretrain import PretrainModel


def saved_bytes(
    model: PretrainModel, batch: int, img: int, device: torch.device | None = None
) -> int:
    """Bytes of the distinct non-parameter storages autograd saves in one bf16 forward at
    `batch`, the model and inputs on `device` (on a GPU: what its kernels save)."""
    params = {p.untyped_storage().data_ptr() for p in model.parameters()}
    seen: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        storage = t.untyped_storage()
        if storage.data_ptr() not in params:
            seen[storage.data_ptr()] = storage.nbytes()
        return t

    n = model.cfg.vit.num_patches
    device = device or torch.device("cpu")
    src = torch.randn(batch, 3, img, img, device=device)
    tgt = torch.randn(batch, 3, img, img, device=device)
    noise = torch.rand(batch, n, device=device)
    with (
        torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t),
        torch.autocast(device.type, dtype=torch.bfloat16),
    ):
        loss, _, _ = model(src, tgt, noise)
    del loss
    return sum(seen.values())


def estimate(
    config: str, size: str, gpu_gb: float, headroom: float, batches: tuple[int, int]
) -> dict:
    cfg = load_config(config, [f"model.size={size}"]).model
    torch.manual_seed(0)
    model = PretrainModel(cfg)
    n_params = sum(p.numel() for p in model.parameters())
    fixed = 16 * n_params  # fp32 weights + grads + AdamW exp_avg + exp_avg_sq
    small, large = (saved_bytes(model, b, cfg.img_size) for b in batches)
    per_sample = (large - small) / (batches[1] - batches[0])
    constant = small - per_sample * batches[0]
    usable = gpu_gb * 1e9 * (1.0 - headroom)
    fit = int((usable - fixed - constant) // per_sample)
    power = 2 ** (fit.bit_length() - 1) if fit > 0 else 0
    return {
        "params_m": n_params / 1e6,
        "fixed_gb": fixed / 1e9,
        "constant_gb": constant / 1e9,
        "per_sample_mb": per_sample / 1e6,
        "fit": fit,
        "power_of_two": power,
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--config", default="crobo_vits16", help="preset whose method and decoder are counted"
    )
    p.add_argument("--sizes", nargs="+", default=["small", "base", "large"])
    p.add_argument("--gpu-gb", type=float, default=80.0)
    p.add_argument("--headroom", type=float, default=0.2, help="share of the card kept free")
    p.add_argument(
        "--batches", nargs=2, type=int, default=[2, 4], help="the two batch sizes counted"
    )
    args = p.parse_args(argv)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    # what a GPU runs (see the docstring)
    vit.attention = lambda q, k, v, dropout=0.0: F.scaled_dot_product_attention(
        q, k, v, dropout_p=dropout
    )
    img = load_config(args.config).model.img_size
    print(
        f"{args.config}, {img} px, bf16 autocast, AdamW; {args.gpu_gb:.0f} GB card, "
        f"{args.headroom:.0%} kept free"
    )
    print(
        f"{'model':<10}{'params':>9}{'fixed GB':>10}{'const GB':>10}"
        f"{'MB/sample':>11}{'fits':>7}{'use':>6}"
    )
    for size in args.sizes:
        r = estimate(args.config, size, args.gpu_gb, args.headroom, tuple(args.batches))
        print(
            f"ViT-{size[0].upper()}/16 "
            f"{r['params_m']:8.1f}M{r['fixed_gb']:10.2f}{r['constant_gb']:10.2f}"
            f"{r['per_sample_mb']:11.1f}{r['fit']:7d}{r['power_of_two']:6d}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
