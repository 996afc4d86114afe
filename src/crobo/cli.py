"""The `crobo` command line.

Each command lives in the module that owns its work; this file only routes.
Modules are imported when their command runs, so `crobo --help` stays fast and a
missing optional dependency only affects the command that needs it.

    crobo data clevr --out data/clevr --videos 16 --frames 32 --size 128
    crobo pretrain --config crobo_demo run.out_dir=runs/demo
    torchrun --nproc_per_node=2 -m crobo pretrain --config crobo_vits16 data.path=/data/k400
    crobo export runs/demo --out encoder.safetensors
"""

from __future__ import annotations

import importlib
import re
import sys

from crobo.errors import CroboError, RunStopped  # a tiny module: importing it keeps --help fast

# name -> (module:function taking argv, one-line help). Groups nest one level.
COMMANDS: dict[str, tuple[str, str] | dict[str, tuple[str, str]]] = {
    "pretrain": ("crobo.training.command:main", "pre-train an encoder (any preset)"),
    "export": (
        "crobo.command:export_main",
        "write a run's encoder alone as safetensors (timm keys)",
    ),
    "data": {
        "clevr": (
            "crobo.datasets.clevr.command:main",
            "generate CLEVR-style videos with labels (MuJoCo, no download)",
        ),
        "prepare": ("crobo.data.command:prepare_main", "re-encode videos for fast sampling"),
        "index": ("crobo.data.command:index_main", "build or refresh a video manifest"),
        "verify": (
            "crobo.data.command:verify_main",
            "read every frame of a shard folder, list the broken clips",
        ),
    },
    "demos": {
        "dmc": ("crobo.evaluation.bc.dmc_demos:main", "record expert demonstrations on a DMC task"),
        "kitchen": (
            "crobo.evaluation.bc.kitchen_demos:main",
            "record expert demonstrations in Franka Kitchen",
        ),
        "export": (
            "crobo.evaluation.bc.demo_export:main",
            "write demo folders as a LeRobot v3.0 dataset (docs/lerobot.md)",
        ),
    },
    "eval": {
        "bc": (
            "crobo.evaluation.bc.command:main",
            "behavior cloning with a frozen encoder (dmc / kitchen)",
        ),
        "straightness": (
            "crobo.evaluation.command:straightness_main",
            "perceptual straightness of [CLS] trajectories",
        ),
        "recon": (
            "crobo.evaluation.command:recon_main",
            "reconstructions from the reference [CLS]",
        ),
        "probe": (
            "crobo.evaluation.command:probe_main",
            "linear what-is-where probes on CLEVR-style data",
        ),
    },
    "compare": (
        "crobo.evaluation.command:compare_main",
        "run analyses for several encoders, write one HTML report",
    ),
}


def _usage(table: dict, prefix: str) -> str:
    lines = [f"usage: {prefix} COMMAND [ARGS...]", "", "commands:"]
    for name, entry in table.items():
        if isinstance(entry, dict):
            lines.append(f"  {name:<14}" + ", ".join(entry))
        else:
            lines.append(f"  {name:<14}{entry[1]}")
    lines.append("")
    lines.append(f"'{prefix} COMMAND --help' shows a command's options.")
    return "\n".join(lines)


def error_line(err: BaseException) -> str:
    """A crobo error's message as one line. An error raised in a data-loader worker reaches the
    main process re-raised with the worker's traceback as its message (torch's ExceptionWrapper:
    "Caught DataError in DataLoader worker process 0.\nOriginal Traceback ...\n
    crobo.errors.DataError: MESSAGE"); the message is what follows the last exception line."""
    text = str(err)
    if "\nOriginal Traceback" in text:
        # where the traceback names the error at column 0: "crobo.errors.DataError: "
        name = re.compile(rf"^(?:[\w.]+\.)?{re.escape(type(err).__name__)}: ", re.MULTILINE)
        starts = list(name.finditer(text))
        if starts:
            text = text[starts[-1].end() :]
    return " ".join(text.split())


def _call(target: str, argv: list[str]) -> int:
    module_name, func_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name and err.name.startswith("crobo"):
            raise
        sys.stderr.write(
            f"crobo: this command needs the Python package '{err.name}', which is not installed.\n"
            "Install the extras with: pip install 'crobo[all]'\n"
        )
        return 2
    result = getattr(module, func_name)(argv)
    return int(result or 0)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    table: dict = COMMANDS
    prefix = "crobo"
    while True:
        if not argv or argv[0] in ("-h", "--help"):
            print(_usage(table, prefix))
            return 0 if argv else 2
        name, argv = argv[0], argv[1:]
        if name not in table:
            sys.stderr.write(f"{prefix}: unknown command '{name}'. Valid: {', '.join(table)}\n")
            return 2
        entry = table[name]
        prefix = f"{prefix} {name}"
        if isinstance(entry, dict):
            table = entry
            continue
        try:
            return _call(entry[0], argv)
        except KeyboardInterrupt:
            sys.stderr.write("interrupted\n")
            return 130
        except RunStopped as stop:  # its message, with the resume command, is in the run's log
            return stop.exit_code
        except CroboError as err:
            sys.stderr.write(f"{prefix}: error: {error_line(err)}\n")
            return 1


if __name__ == "__main__":
    sys.exit(main())
