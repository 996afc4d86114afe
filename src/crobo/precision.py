"""Which autocast precision a run computes in: `auto` picks bf16 only where the hardware has it.

bf16 autocast pays on GPUs with bf16 units and on CPUs with AMX or AVX512-BF16. On other CPUs
torch emulates bf16 matmuls in software and a bf16 step is slower than an fp32 one: measured on a
2-core Xeon with AVX-512 but neither extension (benchmarks/pretrain_step.py, one run), matmul
2048^3 at 30 GFLOP/s in bf16 against 105-120 in fp32, and the `crobo_cpu` step at 8.0 view
pairs/s in bf16 against 19.5 in fp32. On the 2-core machine with AMX the project measured first,
bf16 ran at 1,030 GFLOP/s.

fp16 trains with torch's dynamic loss scaler (GradScaler at its defaults, as the official CroBo
code does); its scale and growth tracker go into every checkpoint, so a resumed run scales its
next step as the interrupted one would have.
"""

from __future__ import annotations

import contextlib

import torch

from crobo.errors import CheckpointError, ConfigError

PRECISIONS: tuple[str, ...] = ("auto", "bf16", "fp16", "fp32")


def cpu_has_native_bf16() -> bool:
    """AMX tiles or AVX512-BF16 on this CPU (torch's own probes)."""
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def resolve_precision(requested: str, device: torch.device) -> tuple[str, str]:
    """(precision to compute in, why) for `requested` in PRECISIONS on `device`.

    auto: bf16 on CUDA devices that support it (else fp16 with a loss scaler), bf16 on CPUs with
    native bf16, fp32 elsewhere. Explicit values are kept, except fp16 on a CPU (autocast there
    has no loss scaler), which is an error."""
    if requested not in PRECISIONS:
        raise ConfigError(f"precision '{requested}' is not one of {', '.join(PRECISIONS)}")
    if requested != "auto":
        if requested == "fp16" and device.type != "cuda":
            raise ConfigError("precision fp16 needs a CUDA device; use bf16, fp32 or auto on CPU")
        return requested, "as configured"
    if device.type == "cuda":
        if torch.cuda.is_bf16_supported():
            return "bf16", "auto: the GPU supports bf16"
        return "fp16", "auto: the GPU has no bf16, fp16 with a loss scaler"
    if device.type == "cpu":
        if cpu_has_native_bf16():
            return "bf16", "auto: the CPU has AMX or AVX512-BF16"
        return "fp32", "auto: the CPU has no native bf16 (AMX, AVX512-BF16), so fp32 is faster"
    return "fp32", f"auto: fp32 on {device.type}"


def autocast(device: torch.device | str, precision: str):
    """The autocast context for a resolved precision (bf16, fp16 or fp32) on `device`: fp32 is
    no autocast at all."""
    if precision not in PRECISIONS or precision == "auto":
        raise ConfigError(
            f"autocast needs a resolved precision (bf16, fp16, fp32), got '{precision}'"
        )
    if precision == "fp32":
        return contextlib.nullcontext()
    device_type = device if isinstance(device, str) else device.type
    dtype = torch.bfloat16 if precision == "bf16" else torch.float16
    return torch.autocast(device_type=device_type, dtype=dtype)


SCALER_KEYS: tuple[str, ...] = (
    "scale",
    "growth_factor",
    "backoff_factor",
    "growth_interval",
    "_growth_tracker",
)


def loss_scaler(device: torch.device | str, precision: str) -> torch.amp.GradScaler:
    """The loss scaler for a resolved precision on `device`: dynamic for fp16, disabled (scaling
    by 1, stepping plainly) for bf16 and fp32, which need none."""
    device_type = device if isinstance(device, str) else device.type
    return torch.amp.GradScaler(device_type, enabled=precision == "fp16")


def scaler_state(scaler: torch.amp.GradScaler) -> dict[str, float | int] | None:
    """What a checkpoint keeps of `scaler`: its state_dict (scale, growth tracker, growth and
    backoff settings) as Python numbers, which torch.load(weights_only=True) reads; None when the
    scaler is disabled (bf16, fp32). Call it after scaler.update(), as torch's state_dict says."""
    if not scaler.is_enabled():
        return None
    state = scaler.state_dict()
    return {
        k: int(state[k]) if k in ("growth_interval", "_growth_tracker") else float(state[k])
        for k in SCALER_KEYS
    }


def restore_scaler(scaler: torch.amp.GradScaler, state: dict | None) -> str:
    """Puts a checkpoint's scaler_state back into a fresh `scaler`; returns what happened, for the
    log ("" when neither has a scaler). A checkpoint without one (a bf16 or fp32 run, or one from
    before crobo stored it) leaves the scaler at its initial scale; a disabled scaler ignores a
    saved state (an fp16 run resumed in bf16 or fp32, as `auto` on a newer GPU, needs no scale)."""
    if not scaler.is_enabled():
        return "" if state is None else "the saved fp16 loss scale is unused"
    if state is None:
        return (
            f"loss scale {scaler.get_scale():.10g}, the initial one: the checkpoint holds no "
            "scaler state (a bf16 or fp32 run, or one saved before crobo stored it)"
        )
    missing = [k for k in SCALER_KEYS if k not in state]
    if missing:
        raise CheckpointError(
            f"the checkpoint's loss scaler state lacks {', '.join(missing)} (it holds "
            f"{', '.join(map(str, state)) or 'nothing'})"
        )
    scaler.load_state_dict({k: state[k] for k in SCALER_KEYS})
    return f"loss scale {scaler.get_scale():.10g} restored"
