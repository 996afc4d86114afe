"""Part 5 of benchmarks/gpu_check.py, run by torchrun: one DDP training step of the fixed
correctness batch (fp32, TF32 off) over the given backend, its loss beside the same batch's
loss without DDP in this process, an all-reduce checked, and the step's gradient norm.

    python -m torch.distributed.run --standalone --nproc_per_node=1 benchmarks/gpu_check_ddp.py \
        --preset crobo_vits16 --pairs 8 --device cuda --backend nccl --json OUT.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
import torch.distributed as dist
from gpu_check_correctness import fixed_batch
from torch.nn.parallel import DistributedDataParallel

from crobo.models.pretrain import PretrainModel


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", required=True)
    p.add_argument("--pairs", type=int, required=True)
    p.add_argument("--device", choices=("cuda", "cpu"), required=True)
    p.add_argument("--backend", choices=("nccl", "gloo"), required=True)
    p.add_argument("--json", required=True)
    args = p.parse_args()
    local = int(os.environ["LOCAL_RANK"])
    device = torch.device("cuda", local) if args.device == "cuda" else torch.device("cpu")
    if device.type == "cuda":
        torch.cuda.set_device(device)
        torch.backends.cuda.matmul.allow_tf32 = False  # as part 2's fp32 run
        torch.backends.cudnn.allow_tf32 = False
    t = time.time()
    dist.init_process_group(backend=args.backend)
    init_s = time.time() - t
    cfg, src, tgt, noise = fixed_batch(args.preset, args.pairs)
    src, tgt, noise = src.to(device), tgt.to(device), noise.to(device)

    torch.manual_seed(0)
    plain = PretrainModel(cfg.model).to(device)
    with torch.no_grad():
        plain_loss = float(plain(src, tgt, noise)[0])

    torch.manual_seed(0)
    model = PretrainModel(cfg.model).to(device)
    ddp = DistributedDataParallel(model, device_ids=[local] if device.type == "cuda" else None)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    loss, _, _ = ddp(src, tgt, noise)
    loss.backward()  # the gradients are all-reduced here
    grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), float("inf")))
    opt.step()
    reduced = torch.tensor([float(dist.get_rank() + 1)], device=device)
    dist.all_reduce(reduced)
    result = {
        "backend": dist.get_backend(),
        "world_size": dist.get_world_size(),
        "init_s": init_s,
        "ddp_loss": float(loss.detach()),
        "plain_loss": plain_loss,
        "rel": abs(float(loss.detach()) - plain_loss) / abs(plain_loss),
        "grad_norm": grad_norm,
        "all_reduce_ok": float(reduced) == sum(range(1, dist.get_world_size() + 1)),
    }
    result["ok"] = result["rel"] <= 1e-6 and result["all_reduce_ok"]
    if dist.get_rank() == 0:
        Path(args.json).write_text(json.dumps(result, indent=1))
    dist.destroy_process_group()


if __name__ == "__main__":
    main()
