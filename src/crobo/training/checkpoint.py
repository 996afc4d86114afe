"""Checkpoints: plain, versioned dicts, written atomically, read with weights_only=True."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from crobo.errors import CheckpointError

FORMAT = "crobo.pretrain"
# 2: optim.global_batch / micro_batch count clips (were view pairs), model.mask_count and
# model.decoder_block exist (version-1 runs used masked_floor and the self_cross block).
VERSION = 2


def save_atomic(obj: dict[str, Any], path: str | Path) -> Path:
    """torch.save to a temporary name in the same folder, then rename: a crash never leaves half a
    file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load any torch checkpoint with weights_only=True; errors say which file and why."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(
            f"checkpoint {path} is empty (0 bytes); it was probably cut off while being written"
        )
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds for truncated or foreign files
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(
            f"{path} is not a readable torch checkpoint ({first}). It may be truncated or not a "
            "checkpoint; "
            "crobo reads checkpoints with weights_only=True, so pickled Python objects are refused"
        ) from None
    if not isinstance(obj, dict):
        raise CheckpointError(f"{path} holds a {type(obj).__name__}, not a checkpoint dict")
    return obj


def make_pretrain_checkpoint(
    model_state: dict[str, torch.Tensor],
    optimizer_state: dict,
    step: int,
    config: dict,
    extra: dict | None = None,
) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "version": VERSION,
        "model": model_state,
        "optimizer": optimizer_state,
        "step": step,
        "config": config,
        **(extra or {}),
    }


def load_pretrain_checkpoint(path: str | Path) -> dict[str, Any]:
    """A crobo pre-training checkpoint, checked for its format and version."""
    ckpt = read_checkpoint(path)
    if ckpt.get("format") != FORMAT:
        raise CheckpointError(
            f"{path} is not a crobo pre-training checkpoint (format {ckpt.get('format')!r}, "
            f"expected '{FORMAT}')"
        )
    if ckpt.get("version", 0) > VERSION:
        raise CheckpointError(
            f"{path} has checkpoint version {ckpt['version']}; this crobo reads up to {VERSION}"
        )
    for key in ("model", "step", "config"):
        if key not in ckpt:
            raise CheckpointError(f"{path} lacks the '{key}' entry of a crobo checkpoint")
    if ckpt.get("version", 0) < 2:
        ckpt = {**ckpt, "config": upgrade_v1_config(ckpt["config"], path)}
    return ckpt


def upgrade_v1_config(config: dict, path: str | Path) -> dict:
    """A version-1 run's config in version-2 terms, describing the same run: its batch counted
    view pairs (clips = pairs / repeats, exact because version 1 required multiples) and it used
    the masked_floor count and the self_cross block."""
    try:
        repeats = int(config.get("data", {}).get("repeats", 2))
        optim = dict(config.get("optim", {}))
        for key in ("global_batch", "micro_batch"):
            if key in optim:
                optim[key] = int(optim[key]) // repeats
        model = {"mask_count": "masked_floor", "decoder_block": "self_cross"}
        model.update(config.get("model", {}))
    except (AttributeError, TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: its version-1 config cannot be read ({err})") from None
    return {**config, "optim": optim, "model": model}
