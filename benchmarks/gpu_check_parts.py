"""The measuring parts of benchmarks/gpu_check.py that run inside one process each, and what
they share (sizes, Record, Context): the environment and the bare training steps here;
correctness against the CPU in gpu_check_correctness.py; the real pipeline and torchrun in
gpu_check_pipeline.py.

Each part takes a Context and writes what it measured to its Record as it goes, so a part that
the orchestrator stops at its share keeps the rows it finished.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import torch

# Dense bf16 tensor-core peaks from the vendor's datasheets (TFLOP/s without sparsity), matched
# on the name torch reports; the first name found in it wins, so the longer names come first.
DATASHEET_BF16_TFLOPS: tuple[tuple[str, float], ...] = (
    ("H100 NVL", 835.5),
    ("H100 PCIe", 756.5),
    ("H200 NVL", 835.5),
    ("GH200", 989.4),
    ("H200", 989.4),
    ("H100", 989.4),  # SXM5 (torch reports "NVIDIA H100 80GB HBM3")
    ("B200", 2250.0),
    ("A100", 312.0),
    ("L40S", 362.1),
    ("A10", 125.0),
)


@dataclass(frozen=True)
class Sizes:
    """What each part measures: the GPU sizes, or the CPU smoke test's."""

    correctness_preset: str
    correctness_pairs: int
    step_presets: tuple[str, ...]
    timed_steps: int
    max_pairs: int  # the doubling search stops here
    compile: bool
    matmul_n: int
    matmul_reps: int
    clips: int  # the real pipeline's synthetic clips
    clip_frames: int
    clip_size: tuple[int, int]  # (W, H)
    train_seconds: float  # the real run's timed window
    workers: int


GPU_SIZES = Sizes(
    correctness_preset="crobo_vits16",
    correctness_pairs=8,
    step_presets=("crobo_vits16", "crobo_vitb16", "crobo_vitl16"),
    timed_steps=10,
    max_pairs=4096,
    compile=True,
    matmul_n=8192,
    matmul_reps=50,
    clips=192,
    clip_frames=16,
    clip_size=(340, 256),  # a Kinetics download's size
    train_seconds=60.0,
    workers=os.cpu_count() or 1,
)
SMOKE_SIZES = Sizes(
    correctness_preset="tiny_test",
    correctness_pairs=4,
    step_presets=("tiny_test",),
    timed_steps=1,
    max_pairs=8,
    compile=False,  # torch.compile takes minutes on a CPU
    matmul_n=256,
    matmul_reps=5,
    clips=4,
    clip_frames=6,
    clip_size=(64, 48),
    train_seconds=4.0,
    workers=1,
)


class Record:
    """A part's results, rewritten to its JSON file after every change."""

    def __init__(self, path: Path, deadline: float) -> None:
        self.path, self.deadline, self.data = path, deadline, {}

    def left(self) -> float:
        """Seconds left of the part's share (wall clock, so it crosses processes)."""
        return self.deadline - time.time()

    def set(self, key: str, value) -> None:
        self.data[key] = value
        self.flush()

    def add(self, key: str, row: dict) -> None:
        self.data.setdefault(key, []).append(row)
        self.flush()

    def flush(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.data, indent=1, default=str))
        os.replace(tmp, self.path)


@dataclass
class Context:
    device: torch.device
    sizes: Sizes
    smoke: bool
    out: Path  # the check's folder (parts read each other's JSON there)
    record: Record


def datasheet_tflops(name: str) -> float | None:
    for key, tflops in DATASHEET_BF16_TFLOPS:
        if key in name:
            return tflops
    return None


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    info = Path("/proc/cpuinfo")
    for line in info.read_text().splitlines() if info.exists() else []:
        if line.startswith("model name"):
            return f"CPU: {line.split(':', 1)[1].strip()}"
    return f"CPU: {platform.processor() or platform.machine()}"


# ---------------------------------------------------------------------------------------------
# 1. environment


def nvidia_smi() -> dict[str, str]:
    """Driver version and clocks as nvidia-smi reports them ({} where it is missing)."""
    query = "driver_version,memory.total,clocks.max.sm,power.limit"
    try:
        line = subprocess.run(
            ["nvidia-smi", f"--query-gpu={query}", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            timeout=20,
            check=True,
        ).stdout.splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError):
        return {}
    return dict(zip(query.split(","), (v.strip() for v in line.split(","))))


def nccl_version() -> str:
    v = torch.cuda.nccl.version()  # a tuple in recent torch, an int (2.18.3 -> 21803) before
    return ".".join(map(str, v)) if isinstance(v, tuple) else str(v)


def environment(ctx: Context) -> None:
    from _step import matmul_rate

    rec, dev = ctx.record, ctx.device
    env: dict[str, object] = {
        "device": device_name(dev),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "cpu_cores": os.cpu_count(),
    }
    if dev.type == "cuda":
        props = torch.cuda.get_device_properties(dev)
        env.update(
            memory_gib=round(props.total_memory / 2**30, 2),
            capability=f"{props.major}.{props.minor}",
            multiprocessors=props.multi_processor_count,
            cuda=torch.version.cuda,
            cudnn=torch.backends.cudnn.version(),
            nccl=nccl_version(),
            bf16=torch.cuda.is_bf16_supported(),
            tf32=props.major >= 8,  # Ampere and later
            **{f"smi_{k}": v for k, v in nvidia_smi().items()},
        )
    else:
        from crobo.precision import cpu_has_native_bf16

        env.update(bf16=cpu_has_native_bf16(), threads=torch.get_num_threads())
    env["datasheet_bf16_tflops"] = datasheet_tflops(str(env["device"]))
    rec.set("env", env)
    n, reps = ctx.sizes.matmul_n, ctx.sizes.matmul_reps
    rates = [matmul_rate(torch.bfloat16, dev, n, reps) / 1e12 for _ in range(3)]
    rec.set("matmul", {"n": n, "reps": reps, "bf16_tflops": rates, "best": max(rates)})
    if dev.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
        tf32 = matmul_rate(torch.float32, dev, n, max(1, reps // 5)) / 1e12
        rec.set("matmul_tf32_tflops", tf32)


# ---------------------------------------------------------------------------------------------
# 3. bare training steps


def memory_estimate(preset: str, pairs: int, device: torch.device) -> float:
    """GiB that benchmarks/gpu_memory_estimate.py counts for one step of `pairs` (its fixed
    bytes, its per-batch constant and its per-sample slope, counted on `device`)."""
    from gpu_memory_estimate import saved_bytes

    from crobo.config import load_config
    from crobo.models.pretrain import PretrainModel

    cfg = load_config(preset).model
    torch.manual_seed(0)
    model = PretrainModel(cfg).to(device)
    fixed = 16 * sum(p.numel() for p in model.parameters())  # weights, grads, AdamW moments
    small, large = (saved_bytes(model, b, cfg.img_size, device) for b in (2, 4))
    per_sample = (large - small) / 2
    return (fixed + small - 2 * per_sample + per_sample * pairs) / 2**30


def step_row(ctx: Context, preset: str, pairs: int, precision: str, comp: bool, steps: int):
    from _step import measure

    row: dict[str, object] = {"preset": preset, "pairs": pairs, "precision": precision}
    row["compile"] = comp
    try:
        r = measure(preset, pairs, steps, precision, comp, ctx.device)
    except torch.OutOfMemoryError as err:
        row["oom"] = str(err).splitlines()[0][:200]
        return row
    except Exception as err:  # one row's failure (a compiler error, say) spares the others
        row["error"] = f"{type(err).__name__}: {str(err).strip()[:300]}"
        return row
    finally:
        if ctx.device.type == "cuda":
            torch.cuda.empty_cache()
    row.update(r)
    row["model_tflops"] = r["pairs_s"] * r["analytic"] / 1e12
    return row


def steps(ctx: Context) -> None:
    from _step import matmul_rate

    from crobo.config import load_config
    from crobo.precision import resolve_precision

    rec, dev, sz = ctx.record, ctx.device, ctx.sizes
    if dev.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True  # as the training loop sets
        torch.backends.cudnn.allow_tf32 = True
    before = matmul_rate(torch.bfloat16, dev, sz.matmul_n, sz.matmul_reps) / 1e12
    rec.set("matmul_before_tflops", before)
    rec.set("datasheet_bf16_tflops", datasheet_tflops(device_name(dev)))

    def pairs_of(preset: str) -> int:
        cfg = load_config(preset)
        return cfg.optim.micro_batch * cfg.data.repeats

    # bf16 on a GPU; the smoke test's CPU computes in what it has natively (bf16 is emulated
    # on CPUs without AMX or AVX512-BF16, 4x slower than fp32 at the smoke sizes)
    main = "bf16" if dev.type == "cuda" else resolve_precision("auto", dev)[0]
    first = sz.step_presets[0]
    for preset in sz.step_presets:
        row = step_row(ctx, preset, pairs_of(preset), main, False, sz.timed_steps)
        if "oom" not in row and "error" not in row:
            row["estimate_gib"] = memory_estimate(preset, row["pairs"], dev)
        rec.add("rows", row)
    if dev.type == "cuda":  # fp16 autocast in crobo is CUDA's (crobo.precision)
        rec.add("rows", step_row(ctx, first, pairs_of(first), "fp16", False, sz.timed_steps))
    # the largest micro-batch that fits, doubling from the preset's; on a GPU it leaves the
    # compiled row a minute of the share
    pairs, largest = pairs_of(first), None
    reserve = 60.0 if sz.compile else 1.0
    while pairs * 2 <= sz.max_pairs and rec.left() > reserve:
        pairs *= 2
        row = step_row(ctx, first, pairs, main, False, min(3, sz.timed_steps))
        rec.add("doubling", row)
        if "oom" in row or "error" in row:
            break
        largest = pairs
    rec.set(
        "largest_fit",
        {"pairs": largest, "searched_to": pairs, "limit": sz.max_pairs, "time_left_s": rec.left()},
    )
    if sz.compile:
        if rec.left() > 45:
            rec.add("rows", step_row(ctx, first, pairs_of(first), main, True, sz.timed_steps))
        else:
            rec.set("compile_skipped", f"{rec.left():.0f} s of the share left, 45 needed")
    else:
        rec.set("compile_skipped", "--smoke leaves out torch.compile (minutes on a CPU)")
    after = matmul_rate(torch.bfloat16, dev, sz.matmul_n, sz.matmul_reps) / 1e12
    rec.set("matmul_after_tflops", after)
