"""The supervised ceiling, trained once per set, architecture and recipe, and cached.

    vit, info = ceiling_vit(data, ViTConfig(size="tiny", img_size=64, patch_size=8))

Cache layout (default root: DATA/ceilings/, next to the set it was trained on):

    <root>/<size>-p<patch>-<side>px-<key>/ceiling.pt   the trained ViT and heads, its curve
    <root>/<size>-p<patch>-<side>px-<key>/partial.pt   a training run in progress (resumed)
    <root>/<size>-p<patch>-<side>px-<key>/curve.json   the training curve, for people

`key` hashes the architecture, the recipe, the grid and the fit videos' names, label files and
video files, so a changed set or architecture trains a new ceiling and an unchanged one is
reused. Both files are written under temporary names and renamed; an interrupted training
resumes from partial.pt (saved every two minutes). A file whose recorded architecture or set does
not match its folder is refused, never silently retrained over.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import asdict
from pathlib import Path

import torch

from crobo.errors import CheckpointError
from crobo.evaluation import ceiling
from crobo.evaluation.ceiling_frames import load_frames
from crobo.evaluation.clevr_targets import ClevrSet, fit_val_split
from crobo.models.vit import VisionTransformer, ViTConfig, size_label
from crobo.runs import read_checkpoint, save_atomic

FORMAT = "crobo.ceiling"
# 2: frames resized by PIL's filter as the probe's encoders resize them (1: torch's interpolate,
# up to ~2 grey levels apart); a new version is a new cache folder, so old ceilings retrain
VERSION = 2


def arch_record(cfg: ViTConfig) -> dict:
    """The architecture as the cache stores it; `blocks` only when set, so files written before
    the field existed still match."""
    record = asdict(cfg)
    if not record["blocks"]:
        del record["blocks"]
    return record


def arch_label(cfg: ViTConfig) -> str:
    """'tiny/8@64': size (and blocks when not the size's, 'tiny-6'), patch and input side."""
    extra = f"+reg{cfg.num_registers}" if cfg.num_registers else ""
    return f"{size_label(cfg.size, cfg.blocks)}/{cfg.patch_size}@{cfg.img_size}{extra}"


def fingerprint(data: ClevrSet, cfg: ViTConfig, recipe: ceiling.CeilingRecipe) -> str:
    """What the ceiling depends on: architecture, recipe, targets' layout and the fit videos'
    files (labels and video bytes)."""
    fit, _ = fit_val_split(data)
    h = hashlib.sha1()
    head = {
        "format": VERSION,
        "arch": arch_record(cfg),
        "recipe": asdict(recipe),
        "grid": data.grid,
        "size": [data.width, data.height],
        "colors": data.colors,
        "shapes": data.shapes,
        "max_objects": data.max_objects,
    }
    h.update(json.dumps(head, sort_keys=True).encode())
    for v in fit:
        h.update(v.name.encode())
        for path in (v.labels, v.clip.path):
            if path is not None and path.is_file():
                h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir(root: Path, cfg: ViTConfig, key: str) -> Path:
    extra = f"-reg{cfg.num_registers}" if cfg.num_registers else ""
    return root / f"{cfg.size}-p{cfg.patch_size}-{cfg.img_size}px{extra}-{key}"


def _check(ckpt: dict, path: Path, cfg: ViTConfig, key: str, fmt: str) -> None:
    """The file must be a ceiling for exactly this architecture and set."""
    if ckpt.get("format") != fmt or ckpt.get("version") != VERSION:
        raise CheckpointError(
            f"{path} is not a crobo ceiling file (format {ckpt.get('format')!r}, version "
            f"{ckpt.get('version')!r}; expected {fmt!r} version {VERSION}); delete {path.parent} "
            "to train the ceiling again"
        )
    if ckpt.get("arch") != arch_record(cfg):
        got = ckpt.get("arch") or {}
        raise CheckpointError(
            f"{path} holds a ceiling for a {got.get('size')} ViT/{got.get('patch_size')} at "
            f"{got.get('img_size')} px, but this folder is for {arch_label(cfg)}; the cache was "
            f"copied or edited by hand. Delete {path.parent} to train the right one"
        )
    if ckpt.get("fingerprint") != key:
        raise CheckpointError(
            f"{path} was trained on another set or recipe (key {ckpt.get('fingerprint')!r}, this "
            f"folder's is {key!r}); delete {path.parent} to train the ceiling again"
        )


def _load_weights(vit: VisionTransformer, heads: torch.nn.Module, ckpt: dict, path: Path) -> None:
    try:
        vit.load_state_dict(ckpt["vit"])
        heads.load_state_dict(ckpt["heads"])
    except (KeyError, RuntimeError) as err:
        raise CheckpointError(
            f"{path}: the weights do not fit {arch_label(vit.cfg)} "
            f"({str(err).splitlines()[0]}); delete {path.parent} to train the ceiling again"
        ) from None


def ceiling_vit(
    data: ClevrSet,
    cfg: ViTConfig,
    root: str | Path | None = None,
    recipe: ceiling.CeilingRecipe | None = None,
    progress: bool = True,
    save_every_s: float = 120.0,
) -> tuple[VisionTransformer, dict]:
    """The cached ceiling for (set, architecture, recipe), trained first if there is none.

    Returns the ViT (eval mode) and facts about it: path, whether it was trained now, training
    seconds, steps, frames and the curve.
    """
    recipe = recipe or ceiling.CeilingRecipe()
    root = Path(root) if root is not None else data.root / "ceilings"
    key = fingerprint(data, cfg, recipe)
    folder = cache_dir(root, cfg, key)
    final, partial = folder / "ceiling.pt", folder / "partial.pt"
    with torch.random.fork_rng():  # seeded init without moving the caller's generator
        torch.manual_seed(recipe.seed)
        vit = VisionTransformer(cfg)
        heads = ceiling.heads_for(data, vit.embed_dim)
    label = f"ceiling {arch_label(cfg)}"
    if final.is_file():
        ckpt = read_checkpoint(final)
        _check(ckpt, final, cfg, key, FORMAT)
        _load_weights(vit, heads, ckpt, final)
        print(f"{label}: reusing {final}", file=sys.stderr)
        return vit.eval(), _info(ckpt, final, trained=False)
    state = None
    if partial.is_file():
        ckpt = read_checkpoint(partial)
        _check(ckpt, partial, cfg, key, FORMAT + ".partial")
        _load_weights(vit, heads, ckpt, partial)
        state = ckpt["state"]
        print(f"{label}: resuming {partial} at step {state['step']}", file=sys.stderr)
    fit, val = fit_val_split(data)
    if progress:
        print(
            f"{label}: training on {len(fit)} fit videos (curve on {len(val)}), cache {folder}",
            file=sys.stderr,
        )
    fit_frames = load_frames(data, fit, cfg.img_size, cfg.patch_size)
    val_frames = load_frames(data, val, cfg.img_size, cfg.patch_size)
    base = {"version": VERSION, "arch": arch_record(cfg), "fingerprint": key}
    base["recipe"] = asdict(recipe)

    def save(s: dict) -> None:
        save_atomic(
            {
                **base,
                "format": FORMAT + ".partial",
                "vit": vit.state_dict(),
                "heads": heads.state_dict(),
                "state": s,
            },
            partial,
        )

    done = ceiling.train(
        vit,
        heads,
        fit_frames,
        val_frames,
        recipe,
        data.grid,
        state,
        save,
        save_every_s=save_every_s,
        label=label,
        progress=progress,
    )
    ckpt = {
        **base,
        "format": FORMAT,
        "vit": vit.state_dict(),
        "heads": heads.state_dict(),
        "steps": done["steps"],
        "seconds": done["seconds"],
        "frames": len(fit_frames),
        "fit_videos": len(fit),
        "curve": done["curve"],
    }
    save_atomic(ckpt, final)
    tmp = folder / ".curve.json.tmp"
    tmp.write_text(
        json.dumps({k: v for k, v in ckpt.items() if k not in ("vit", "heads")}, indent=1)
    )
    os.replace(tmp, folder / "curve.json")
    partial.unlink(missing_ok=True)
    return vit.eval(), _info(ckpt, final, trained=True)


def _info(ckpt: dict, path: Path, trained: bool) -> dict:
    return {
        "path": str(path),
        "trained_now": trained,
        "train_seconds": ckpt["seconds"],
        "steps": ckpt["steps"],
        "frames": ckpt["frames"],
        "fit_videos": ckpt["fit_videos"],
        "recipe": ckpt["recipe"],
        "curve": ckpt["curve"],
    }
