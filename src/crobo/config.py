"""Typed pre-training configs: defaults here, then a YAML preset or file, then key=value overrides.

    cfg = load_config("crobo_vits16", ["optim.global_batch=256", "data.path=/data/k400"])

A preset may name another with `extends:`; its keys are applied on top. Unknown keys and values
of the wrong type are ConfigErrors that name the key. Configs are frozen once built.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from crobo.data.sources import DataConfig
from crobo.data.views import ViewConfig
from crobo.errors import ConfigError
from crobo.models.pretrain import ModelConfig
from crobo.precision import PRECISIONS

PRESET_DIR = Path(__file__).resolve().parent / "configs"
__all__ = ["DataConfig", "ModelConfig", "OptimConfig", "PretrainConfig", "RunConfig", "ViewConfig"]


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with per-iteration linear warm-up then cosine decay.

    The batch counts clips, as RSP's and ToBo's `eff_batch_size = batch_size * accum_iter *
    world_size` counts dataset items: each clip gives data.repeats view pairs, so the paper's
    batch 1536 with repeated sampling 2 is 3,072 view pairs per optimiser step.

    Args:
        base_lr: lr per 256 clips; the lr is base_lr * global_batch / 256 (unless `lr` is set).
        lr: absolute lr, overriding the scaling rule.
        global_batch: clips per optimiser step over all processes (view pairs = clips x
            data.repeats); reached with gradient accumulation.
        micro_batch: clips per process per forward pass (view pairs = clips x data.repeats).
        epochs: samples seen / clips. With repeated sampling R a pass over the clips is R epochs,
            so 400 epochs with R=2 are 200 passes (the paper's recipe).
        warmup_epochs: counted the same way.
        weight_decay, betas, min_lr: AdamW and schedule settings (no decay on biases and norms).
    """

    base_lr: float = 1.5e-4
    lr: float | None = None
    global_batch: int = 1536
    micro_batch: int = 32
    epochs: float = 400
    warmup_epochs: float = 40
    weight_decay: float = 0.05
    betas: tuple[float, float] = (0.9, 0.95)
    min_lr: float = 0.0

    def __post_init__(self) -> None:
        if self.global_batch < 1 or self.micro_batch < 1:
            raise ConfigError(
                "optim.global_batch and optim.micro_batch must be positive (clips), got "
                f"{self.global_batch} and {self.micro_batch}"
            )
        if self.epochs <= 0:
            raise ConfigError(f"optim.epochs must be > 0, got {self.epochs}")
        if not 0 <= self.warmup_epochs <= self.epochs:
            raise ConfigError(
                f"optim.warmup_epochs ({self.warmup_epochs}) must lie in [0, optim.epochs "
                f"({self.epochs})]"
            )
        if (self.lr is not None and self.lr <= 0) or self.base_lr <= 0:
            raise ConfigError("optim.lr and optim.base_lr must be > 0")

    @property
    def peak_lr(self) -> float:
        return self.lr if self.lr is not None else self.base_lr * self.global_batch / 256


@dataclass(frozen=True)
class RunConfig:
    """Args:
    out_dir: the run folder (config.yaml, metrics.jsonl, TensorBoard events, checkpoints/,
    previews/).
    seed: seeds the model init and every data draw.
    device: auto | cpu | cuda.
    precision: auto | bf16 (autocast) | fp16 (autocast + loss scaler, GPU) | fp32. auto: bf16 where
        the device computes in it (bf16 GPUs, CPUs with AMX or AVX512-BF16), else fp32 (or fp16
        on GPUs without bf16); see crobo.precision.
    compile: torch.compile the model.
    log_every: optimiser steps between progress lines.
    ckpt_every: steps between `checkpoints/last.pt` writes (always at the end).
    keep_every: steps between kept numbered checkpoints (0 = none; last.pt is written then too).
    preview_every: steps between reconstruction previews (0 = only at the end).
    threads: torch CPU threads (0 = torch's default).
    """

    out_dir: str = "runs/crobo"
    seed: int = 0
    device: str = "auto"
    precision: str = "auto"
    compile: bool = False
    log_every: int = 20
    ckpt_every: int = 1000
    keep_every: int = 0
    preview_every: int = 2000
    threads: int = 0

    def __post_init__(self) -> None:
        if self.device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"run.device '{self.device}' is not one of auto, cpu, cuda")
        if self.precision not in PRECISIONS:
            raise ConfigError(
                f"run.precision '{self.precision}' is not one of {', '.join(PRECISIONS)}"
            )
        if min(self.log_every, self.ckpt_every) < 1:
            raise ConfigError("run.log_every and run.ckpt_every must be >= 1")
        if self.threads < 0:
            raise ConfigError(f"run.threads must be >= 0 (0 = torch's default), got {self.threads}")
        if self.keep_every < 0:
            raise ConfigError(f"run.keep_every must be >= 0 (0 = none), got {self.keep_every}")


@dataclass(frozen=True)
class PretrainConfig:
    """A whole pre-training run. `method` is a label for reports (the settings define the
    method)."""

    method: str = "crobo"
    model: ModelConfig = field(default_factory=ModelConfig)
    views: ViewConfig = field(default_factory=ViewConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        if self.data.gap_unit == "frames" and not all(
            float(g).is_integer() for g in self.views.frame_gap
        ):
            raise ConfigError(
                f"views.frame_gap {list(self.views.frame_gap)} must be whole frames (or set "
                "data.gap_unit=seconds)"
            )
        if self.model.context == "none" and self.views.target != "frame":
            raise ConfigError(
                "model.context 'none' uses no source view: set views.target to 'frame'"
            )


# ---------------------------------------------------------------------------------------------
# Building configs from nested dicts, strictly.


_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _coerce(value: Any, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value in choices and isinstance(value, str):
            return value
        raise ConfigError(f"{key} '{value}' is not one of {', '.join(map(str, choices))}")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if errors else f"{key}: bad value {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{key} must be a list of {len(args)} values, got {value!r}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key} must be true or false, got {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{key} must be an integer, got {value!r}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str) and _DECIMAL.fullmatch(value.strip()):
            # YAML 1.1 (PyYAML) reads 5e-4 and 1e3 as strings: it wants a dot and a signed exponent
            return float(value)
        raise ConfigError(f"{key} must be a number, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key} must be a string, got {value!r}")
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key)
    raise ConfigError(f"{key}: unsupported type {tp}")


def build(cls: type, data: dict[str, Any] | None, prefix: str = "") -> Any:
    """Instantiate dataclass `cls` from a nested dict, rejecting unknown keys and wrong types."""
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'} must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            where = f"{prefix}.{key}" if prefix else key
            raise ConfigError(f"unknown config key '{where}'; valid keys here: {', '.join(names)}")
    kwargs = {}
    for name in names:
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], f"{prefix}.{name}" if prefix else name)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as err:  # validation inside model dataclasses: name the dotted key
        message = str(err)
        if prefix and not message.startswith(f"{prefix}."):
            message = f"{prefix}: {message}"
        raise ConfigError(message) from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of primitives (tuples as lists): YAML- and weights_only-safe."""

    def plain(v: Any) -> Any:
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(dataclasses.asdict(cfg))


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def _read_yaml(name_or_path: str, seen: tuple[str, ...] = ()) -> dict:
    path = Path(name_or_path)
    if not path.suffix:
        path = PRESET_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ConfigError(
            f"config '{name_or_path}' is neither a file nor a preset; presets: "
            f"{', '.join(preset_names())}"
        )
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config file must be a mapping of keys")
    parent = data.pop("extends", None)
    if parent is not None:
        if str(parent) in seen:
            raise ConfigError(f"{path}: 'extends' loops back to {parent}")
        base_ref = str(parent) if Path(str(parent)).suffix == "" else str(path.parent / str(parent))
        data = _merge(_read_yaml(base_ref, seen + (str(parent),)), data)
    return data


def parse_override(text: str) -> dict:
    """'optim.global_batch=256' -> {'optim': {'global_batch': 256}} (value parsed as YAML)."""
    if "=" not in text:
        raise ConfigError(
            f"override '{text}' is not of the form key=value (e.g. optim.global_batch=256)"
        )
    key, raw = text.split("=", 1)
    try:
        value = yaml.safe_load(raw) if raw != "" else ""
    except yaml.YAMLError:
        value = raw
    out: dict = {}
    node = out
    parts = key.strip().split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return out


def load_config(
    config: str | None, overrides: list[str] | tuple[str, ...] = (), base: dict | None = None
) -> PretrainConfig:
    """Defaults <- `base` (e.g. a checkpoint's resolved config) <- YAML preset/file <- overrides."""
    data: dict = dict(base or {})
    if config:
        data = _merge(data, _read_yaml(config))
    for text in overrides:
        data = _merge(data, parse_override(text))
    return build(PretrainConfig, data)


def dump_yaml(cfg: PretrainConfig) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
