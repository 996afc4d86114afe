"""`crobo pretrain`: start a run from a preset / YAML file, or resume one."""

from __future__ import annotations

import argparse
from pathlib import Path

from crobo.errors import CroboError
from crobo.training.config import load_config, preset_names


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
        "overrides",
        nargs="*",
        metavar="key=value",
        help="e.g. optim.global_batch=256 data.path=/data",
    )
    args = parser.parse_args(argv)

    from crobo.training.loop import resume_checkpoint, train

    if args.resume:
        if args.config:
            raise CroboError(
                "--resume continues the run's own config; give overrides as key=value, not --config"
            )
        ckpt, path = resume_checkpoint(args.resume)
        cfg = load_config(None, args.overrides, base=ckpt["config"])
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
    existing = Path(cfg.run.out_dir) / "checkpoints" / "last.pt"
    if existing.exists():
        raise CroboError(
            f"run folder {cfg.run.out_dir} already holds {existing}; continue it with "
            f"'crobo pretrain --resume {cfg.run.out_dir}' or choose another run.out_dir"
        )
    train(cfg)
    return 0
