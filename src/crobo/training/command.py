"""`crobo pretrain`: start a run from a preset / YAML file, resume one, or print its plan."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

from crobo.config import PretrainConfig, load_config, preset_names
from crobo.errors import CroboError


def print_plan(cfg: PretrainConfig, clips: int | None, world_size: int) -> None:
    """One JSON object: the run's batch, schedule, lr, visible patches and decoder. Reads the
    data source only to count its clips (without a manifest, so nothing is written)."""
    from crobo.training.plan import make_plan, plan_summary

    if clips is None:
        from crobo.data.sources import build_source

        clips = len(build_source(dataclasses.replace(cfg.data, manifest=None)))
    if clips < 1:
        raise CroboError(f"--clips must be >= 1, got {clips}")
    print(json.dumps(plan_summary(cfg, make_plan(cfg, clips, world_size)), indent=1))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="crobo pretrain",
        description="Pre-train an encoder. Settings: defaults <- --config (preset or YAML) <- "
        "key=value overrides.",
        epilog="presets: " + ", ".join(preset_names()),
    )
    parser.add_argument("--config", help="a preset name or a YAML file")
    parser.add_argument(
        "--resume", metavar="RUN_OR_CKPT", help="continue a run folder (or checkpoint) exactly"
    )
    parser.add_argument(
        "--plan",
        action="store_true",
        help="print the run's plan (batch in clips and pairs, steps, lr, visible patches, "
        "decoder) as JSON and exit; writes nothing",
    )
    parser.add_argument(
        "--clips", type=int, help="with --plan: the number of clips, instead of counting the data"
    )
    parser.add_argument(
        "--world-size",
        type=int,
        default=int(os.environ.get("WORLD_SIZE", 1)),
        help="with --plan: processes (default: $WORLD_SIZE under torchrun, else 1)",
    )
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="key=value",
        help="e.g. optim.global_batch=256 data.path=/data",
    )
    args = parser.parse_args(argv)
    if args.clips is not None and not args.plan:
        raise CroboError("--clips only goes with --plan")
    if args.world_size < 1:
        raise CroboError(f"--world-size must be >= 1, got {args.world_size}")

    from crobo.runs import last_checkpoint, load_pretrain_checkpoint, resolve_run
    from crobo.training.loop import train

    if args.resume:
        if args.config:
            raise CroboError(
                "--resume continues the run's own config; give overrides as key=value, not --config"
            )
        path = resolve_run(args.resume)
        ckpt = load_pretrain_checkpoint(path)
        cfg = load_config(None, args.overrides, base=ckpt["config"])
        if args.plan:
            print_plan(cfg, args.clips, args.world_size)
            return 0
        if ckpt["step"] >= ckpt.get("total_steps", float("inf")):
            print(f"{path}: the run already finished ({ckpt['step']} steps); nothing to do")
            return 0
        train(cfg, resume=ckpt)
        return 0
    if not args.config:
        raise CroboError(
            "give --config PRESET_OR_FILE (presets: "
            + ", ".join(preset_names())
            + ") or --resume RUN"
        )
    cfg = load_config(args.config, args.overrides)
    if args.plan:
        print_plan(cfg, args.clips, args.world_size)
        return 0
    existing = last_checkpoint(cfg.run.out_dir)
    if existing.exists():
        raise CroboError(
            f"run folder {cfg.run.out_dir} already holds {existing}; continue it with "
            f"'crobo pretrain --resume {cfg.run.out_dir}' or choose another run.out_dir"
        )
    train(cfg)
    return 0
