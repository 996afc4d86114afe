"""`crobo export`: the command of the top-level modules.

    crobo export runs/demo --out encoder.safetensors

The work is `crobo.encoders.export_encoder`; this module parses and prints.
"""

from __future__ import annotations

import argparse
import json

from crobo.encoders import export_encoder


def export_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="crobo export", description="Write a run's encoder alone (timm keys) as safetensors."
    )
    parser.add_argument("source", help="run folder or checkpoint")
    parser.add_argument("--out", required=True, help="FILE.safetensors")
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")
    args = parser.parse_args(argv)
    print(json.dumps(export_encoder(args.source, args.out, args.force)))
    return 0
