"""The run format: checkpoints as plain, versioned dicts, written atomically, read with
weights_only=True; a run folder resolved to its checkpoint; a pre-training model rebuilt from it.

    ckpt = load_pretrain_checkpoint(resolve_run("runs/demo/pretrain"))   # .../checkpoints/last.pt
    model, cfg, ckpt = load_pretrain("runs/demo/pretrain")               # encoder + decoder, eval

A run folder holds `checkpoints/last.pt` (and numbered ones with run.keep_every); training,
resuming, the encoders and the analyses all find it through `resolve_run`.
"""

from __future__ import annotations

import os
import pickle
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from crobo.errors import CheckpointError

if TYPE_CHECKING:
    from crobo.config import PretrainConfig
    from crobo.models.pretrain import PretrainModel

LAST = Path("checkpoints") / "last.pt"

FORMAT = "crobo.pretrain"
# 2: optim.global_batch / micro_batch count clips (were view pairs), model.mask_count and
# model.decoder_block exist (version-1 runs used masked_floor and the self_cross block).
# 3: views.resize_mode exists (version-1 and -2 runs cut their views with box_filter); the CroBo
# presets follow the official code (visible_int, local_from global_view), which older runs keep
# because their configs name their own mask_count and local_from.
VERSION = 3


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
    except pickle.UnpicklingError as err:
        found = re.search(r"GLOBAL ([\w.]+)", str(err))
        what = f" ({found.group(1)})" if found else ""
        raise CheckpointError(
            f"crobo will not load {path}: besides tensors it holds pickled Python objects{what}, "
            "and unpickling those can run arbitrary code, so crobo only reads checkpoints made of "
            "tensors, numbers, strings, lists and dicts (torch.load with weights_only=True). If "
            "you trust the file, re-save just its tensors, e.g. torch.save({'model': "
            "ckpt['model']}, 'clean.pt') in your own session, and load that."
        ) from None
    except Exception as err:  # torch raises many kinds for truncated or foreign files
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(
            f"{path} is not a readable torch checkpoint ({first}); it may be truncated or not a "
            "checkpoint at all"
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
            f"expected '{FORMAT}'): it holds no crobo decoder or training state"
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
    if ckpt.get("version", 0) < 3:
        ckpt = {**ckpt, "config": upgrade_v2_config(ckpt["config"], path)}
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


def upgrade_v2_config(config: dict, path: str | Path) -> dict:
    """A version-2 (or upgraded version-1) config in version-3 terms, describing the same run: its
    views were cut with box_filter (PIL's resize with box=), and a config that names no
    mask_count or local_from ran with masked_floor and frame, the defaults of its day."""
    if not isinstance(config.get("views", {}), dict) or not isinstance(
        config.get("model", {}), dict
    ):
        raise CheckpointError(f"{path}: its version-2 config cannot be read (views or model)")
    views = {"resize_mode": "box_filter", "local_from": "frame", **config.get("views", {})}
    model = {"mask_count": "masked_floor", **config.get("model", {})}
    return {**config, "views": views, "model": model}


def last_checkpoint(run_dir: str | Path) -> Path:
    """Where a run folder keeps its latest checkpoint (it may not exist yet)."""
    return Path(run_dir) / LAST


def resolve_run(path: str | Path, also: tuple[str, ...] = ()) -> Path:
    """A run folder -> its checkpoints/last.pt (or the first of `also` inside it that exists);
    a file -> itself. CheckpointError naming what is missing."""
    path = Path(path)
    if path.is_dir():
        for cand in (LAST, *also):
            if (path / cand).is_file():
                return path / cand
        wanted = " or ".join(map(str, (LAST, *also)))
        raise CheckpointError(f"{path} is a folder without {wanted}")
    if not path.exists():
        raise CheckpointError(f"{path} does not exist (give a run folder or a checkpoint file)")
    return path


def load_pretrain(run: str | Path) -> tuple[PretrainModel, PretrainConfig, dict[str, Any]]:
    """(the model with its decoder in eval mode, its config, the checkpoint) of a run folder or a
    pre-training checkpoint file."""
    from crobo.config import PretrainConfig, build
    from crobo.models.pretrain import PretrainModel

    path = resolve_run(run)
    ckpt = load_pretrain_checkpoint(path)
    cfg = build(PretrainConfig, ckpt["config"])
    model = PretrainModel(cfg.model)
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as err:
        raise CheckpointError(
            f"{path}: the weights do not fit the model its config describes "
            f"({str(err).splitlines()[0]})"
        ) from None
    return model.eval().requires_grad_(False), cfg, ckpt
