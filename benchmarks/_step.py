"""The measuring pieces benchmarks/pretrain_step.py and benchmarks/gpu_pretrain.py share.

A bf16 (or fp32) matmul rate; one CroBo training step on fixed synthetic views (median wall
time, FLOPs counted by torch.utils.flop_counter.FlopCounterMode and by crobo.models.flops, peak
memory); and the view pairs/s crobo's own data loader makes from a folder of videos.
"""

from __future__ import annotations

import gc
import resource
import statistics
import time
from collections.abc import Callable

import torch
from torch.utils.data import DataLoader
from torch.utils.flop_counter import FlopCounterMode

from crobo.config import load_config
from crobo.data.sources import build_source, worker_context
from crobo.models.flops import pretrain_step_flops
from crobo.models.pretrain import ModelConfig, PretrainModel
from crobo.training.loop import pretrain_dataset
from crobo.training.optim import build_optimizer

CPU = torch.device("cpu")


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def matmul_rate(
    dtype: torch.dtype, device: torch.device = CPU, n: int = 2048, reps: int = 10
) -> float:
    """FLOP/s of an n^3 matmul in `dtype` (two warm-up products first)."""
    a = torch.randn(n, n, dtype=dtype, device=device)
    b = torch.randn(n, n, dtype=dtype, device=device)
    for _ in range(2):
        a @ b
    sync(device)
    t = time.perf_counter()
    for _ in range(reps):
        a @ b
    sync(device)
    return 2 * n**3 * reps / (time.perf_counter() - t)


def make_step(
    preset: str,
    batch: int,
    precision: str,
    compile_model: bool,
    device: torch.device = CPU,
    overrides: tuple[str, ...] = (),
) -> tuple[Callable[[], None], ModelConfig]:
    """A closure running one training step (forward, backward, the loop's fused AdamW) on
    fixed synthetic views of `batch` pairs, and the model config. `precision`: bf16 or fp16
    autocast (fp16 with a dynamic GradScaler, as the loop) or fp32; `overrides`: config keys
    (e.g. "model.size=base")."""
    cfg = load_config(preset, list(overrides))
    torch.manual_seed(0)
    model = PretrainModel(cfg.model).to(device)
    opt = build_optimizer(model, cfg.optim)
    forward = torch.compile(model) if compile_model else model
    S = cfg.model.img_size
    src = torch.randn(batch, 3, S, S, device=device)  # (B, 3, S, S)
    tgt = torch.randn(batch, 3, S, S, device=device)
    noise = torch.rand(batch, cfg.model.vit.num_patches, device=device)  # (B, N)
    dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(precision, torch.float32)
    scaler = torch.amp.GradScaler(device.type, enabled=precision == "fp16")

    def one() -> None:
        with torch.autocast(device.type, dtype=dtype, enabled=precision != "fp32"):
            loss, _, _ = forward(src, tgt, noise)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
        opt.zero_grad(set_to_none=True)

    return one, cfg.model


def counted_flops(one: Callable[[], None]) -> float:
    with FlopCounterMode(display=False) as counter:
        one()
    return float(counter.get_total_flops())


def _rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB (Linux)


def measure(
    preset: str,
    batch: int,
    steps: int,
    precision: str,
    compile_model: bool,
    device: torch.device = CPU,
    overrides: tuple[str, ...] = (),
) -> dict:
    """pairs/s from the median of `steps` timed steps (after the first, which compiles when
    compiling, and one more); the first step's seconds; FLOPs per pair, counted on one step
    (None when compiled: the counter sees the compiled graph's calls, count the eager model)
    and analytic; peak memory: torch.cuda.max_memory_allocated on a GPU, the growth of the
    process's peak RSS on a CPU (a proxy, 0 once an earlier measurement went higher)."""
    torch._dynamo.reset()  # an earlier compiled model's graphs would hold its memory
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
    rss0 = _rss_gb()
    one, model_cfg = make_step(preset, batch, precision, compile_model, device, overrides)
    t = time.perf_counter()
    one()
    sync(device)
    first = time.perf_counter() - t
    one()
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        one()
        sync(device)
        times.append(time.perf_counter() - t)
    step = statistics.median(times)
    peak = (
        torch.cuda.max_memory_allocated(device) / 2**30
        if device.type == "cuda"
        else _rss_gb() - rss0
    )
    return {
        "pairs_s": batch / step,
        "step_s": step,
        "first_step_s": first,
        "peak_gb": peak,
        "counted": counted_flops(one) / batch if not compile_model else None,
        "analytic": pretrain_step_flops(model_cfg),
    }


def device_crop_ms(preset: str, device: torch.device, reps: int = 5) -> float:
    """Milliseconds to cut one micro-batch's views on `device` (data.crops device): the preset's
    micro-batch of view pairs from 398x224 frames (a 16:9 clip at short side 224), boxes drawn
    by the preset's ViewSampler; the median of `reps` after one warm-up."""
    import numpy as np

    from crobo.data.device_views import cut_batch
    from crobo.data.views import ViewSampler

    cfg = load_config(preset)
    pairs = cfg.optim.micro_batch * cfg.data.repeats
    views, rng = ViewSampler(cfg.views, cfg.model.img_size), np.random.default_rng(0)
    drawn = [(views.boxes(224, 398, rng), views.flips(rng)) for _ in range(pairs)]
    boxes = torch.tensor([b for b, _ in drawn], device=device)  # (B, 2, 4)
    flips = torch.tensor([f for _, f in drawn], device=device)  # (B, 2)
    frames = torch.randint(0, 256, (pairs, 224, 398, 3), dtype=torch.uint8, device=device)
    times = []
    for _ in range(reps + 1):
        sync(device)
        t = time.perf_counter()
        cut_batch(frames, boxes, flips, cfg.views, cfg.model.img_size)
        sync(device)
        times.append(time.perf_counter() - t)
    return statistics.median(times[1:]) * 1e3


def loader_rate(preset: str, videos: str, workers: int, batches: int) -> float:
    """View pairs/s of crobo's loader (the preset's source kind, views, repeats and micro-batch,
    the loop's DataLoader settings) over `videos`: `batches` micro-batches timed after each
    worker delivered its first, so worker start-up is left out. Clips are drawn in order,
    wrapping around."""
    cfg = load_config(preset, [f"data.path={videos}", "data.source=video_folder"])
    dataset = pretrain_dataset(cfg, build_source(cfg.data))
    clips, n = cfg.optim.micro_batch, len(dataset)
    keys = [
        [((b * clips + i) // n, (b * clips + i) % n) for i in range(clips)]  # (pass, index)
        for b in range(max(1, workers) + batches)
    ]
    loader = DataLoader(
        dataset,
        batch_sampler=keys,
        num_workers=workers,
        multiprocessing_context=worker_context(cfg.data),  # as the loop starts them
        persistent_workers=False,
        prefetch_factor=4 if workers else None,
    )
    it = iter(loader)
    for _ in range(max(1, workers)):
        next(it)
    t = time.perf_counter()
    pairs = sum(batch["source"].shape[0] * batch["source"].shape[1] for batch in it)  # b x R
    return pairs / (time.perf_counter() - t)
