"""Part 2 of benchmarks/gpu_check.py: crobo's loss and gradients on the device against the CPU
in fp32 on one fixed batch, and the device crops against Pillow on the CPU."""

from __future__ import annotations

import math

import torch
from gpu_check_parts import Context

# Stated tolerances of the device against the CPU in fp32 on one fixed batch: |loss - ref| / ref
# and the gradients' relative L2 error over all parameters. fp32 without TF32 differs only by
# the order of reductions; TF32 (the training loop's setting) rounds matmul inputs to 10 bits;
# bf16 autocast rounds them to 7.
TOLERANCES: dict[str, tuple[float, float]] = {
    "fp32": (1e-5, 1e-4),
    "tf32": (2e-3, 2e-2),
    "bf16": (2e-2, 1e-1),
}
CROP_TOLERANCE = 1  # grey levels, as tests/data/test_device_views.py states on the CPU


def fixed_batch(preset: str, pairs: int, seed: int = 0):
    """(config, source, target, noise) on the CPU: one fixed batch of `pairs` view pairs drawn
    from a seeded generator, the same wherever it is moved."""
    from crobo.config import load_config

    cfg = load_config(preset)
    g = torch.Generator().manual_seed(seed)
    S, N = cfg.model.img_size, cfg.model.vit.num_patches
    src = torch.randn(pairs, 3, S, S, generator=g)  # (B, 3, S, S), normalised units
    tgt = torch.randn(pairs, 3, S, S, generator=g)
    noise = torch.rand(pairs, N, generator=g)  # (B, N)
    return cfg, src, tgt, noise


def loss_and_grads(
    preset: str, pairs: int, device: torch.device, precision: str
) -> tuple[float, dict[str, torch.Tensor]]:
    """The loss and every parameter's gradient (on the CPU, fp32) of the seeded model on the
    fixed batch; precision fp32 (TF32 off), tf32 (the loop's matmul setting) or bf16 autocast."""
    from crobo.models.pretrain import PretrainModel

    cfg, src, tgt, noise = fixed_batch(preset, pairs)
    torch.manual_seed(0)
    model = PretrainModel(cfg.model).to(device)
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = precision == "tf32"
        torch.backends.cudnn.allow_tf32 = precision == "tf32"
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16"):
        loss, _, _ = model(src.to(device), tgt.to(device), noise.to(device))
    loss.backward()
    grads = {n: p.grad.detach().float().cpu() for n, p in model.named_parameters()}
    return float(loss), grads


def compare(ref: tuple[float, dict], got: tuple[float, dict], tolerance: tuple[float, float]):
    ref_loss, ref_g = ref
    loss, g = got
    diff = sum(float((g[n] - ref_g[n]).pow(2).sum()) for n in ref_g)
    norm = sum(float(ref_g[n].pow(2).sum()) for n in ref_g)
    dot = sum(float((g[n] * ref_g[n]).sum()) for n in ref_g)
    got_norm = sum(float(g[n].pow(2).sum()) for n in ref_g)
    worst = max(
        (float((g[n] - ref_g[n]).norm() / ref_g[n].norm()), n)
        for n in ref_g
        if float(ref_g[n].norm()) > 1e-6 * math.sqrt(norm)
    )
    loss_rel = abs(loss - ref_loss) / abs(ref_loss)
    grad_rel = math.sqrt(diff / norm)
    return {
        "loss": loss,
        "loss_rel": loss_rel,
        "grad_rel_l2": grad_rel,
        "grad_cosine": dot / math.sqrt(norm * got_norm),
        "worst_tensor": worst[1],
        "worst_tensor_rel": worst[0],
        "tolerance": {"loss_rel": tolerance[0], "grad_rel_l2": tolerance[1]},
        "ok": loss_rel <= tolerance[0] and grad_rel <= tolerance[1],
    }


def crops(ctx: Context) -> dict:
    """data.crops device on the check's device against Pillow on the CPU: the preset's views
    of textured frames of several sizes, every box and flip from the same draws."""
    import numpy as np

    from crobo.config import load_config
    from crobo.data.device_views import cut_batch
    from crobo.data.views import ViewSampler

    cfg = load_config(ctx.sizes.correctness_preset)
    S = cfg.model.img_size
    views = ViewSampler(cfg.views, S)
    sizes = [(256, 340), (224, 398), (256, 256), (240, 320)] if not ctx.smoke else [(48, 64)]
    rng = np.random.default_rng(0)
    frames, boxes, flips, want = [], [], [], []
    for k in range(16 if not ctx.smoke else 4):
        H, W = sizes[k % len(sizes)]
        base = rng.integers(0, 256, (H // 8 + 1, W // 8 + 1, 3)).astype(np.float64)
        frame = np.kron(base, np.ones((8, 8, 1)))[:H, :W]  # blocks, with edges to resample
        frame = np.clip(frame + rng.normal(0, 12, frame.shape), 0, 255).astype(np.uint8)
        want.append(views(frame, None, np.random.default_rng(k)))
        draw = np.random.default_rng(k)
        boxes.append(views.boxes(H, W, draw))
        flips.append(views.flips(draw))
        frames.append(frame)
    Hc, Wc = max(f.shape[0] for f in frames), max(f.shape[1] for f in frames)
    canvas = np.zeros((len(frames), Hc, Wc, 3), np.uint8)  # (B, Hc, Wc, 3)
    for k, frame in enumerate(frames):
        canvas[k, : frame.shape[0], : frame.shape[1]] = frame
    source, target = cut_batch(
        torch.from_numpy(canvas).to(ctx.device),
        torch.tensor(np.array(boxes)),
        torch.tensor(np.array(flips)),
        cfg.views,
        S,
    )
    out = {}
    for got, key in ((source, "source"), (target, "target")):
        ref = np.stack([getattr(p, key) for p in want]).astype(int)
        d = np.abs(got.cpu().numpy().astype(int) - ref)
        out[key] = {"max": int(d.max()), "mean": float(d.mean())}
    out["views"] = len(frames)
    out["tolerance_grey_levels"] = CROP_TOLERANCE
    out["ok"] = all(out[k]["max"] <= CROP_TOLERANCE for k in ("source", "target"))
    return out


def correctness(ctx: Context) -> None:
    rec, preset, pairs = ctx.record, ctx.sizes.correctness_preset, ctx.sizes.correctness_pairs
    rec.set("setup", {"preset": preset, "pairs": pairs, "seed": 0, "reference": "CPU fp32"})
    ref = loss_and_grads(preset, pairs, torch.device("cpu"), "fp32")
    rec.set("cpu_fp32_loss", ref[0])
    rec.set("crops", crops(ctx))
    for precision in ("fp32", "tf32", "bf16"):
        if precision == "tf32" and ctx.device.type != "cuda":
            continue  # TF32 is a CUDA matmul mode
        got = loss_and_grads(preset, pairs, ctx.device, precision)
        rec.add("runs", {"precision": precision, **compare(ref, got, TOLERANCES[precision])})
