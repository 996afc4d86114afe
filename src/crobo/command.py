"""`crobo export`: the command of the top-level modules.

    crobo export runs/demo --out encoder.safetensors
    crobo export runs/demo --hub out/crobo-demo --hub-id ORG/crobo-demo   # timm's hub layout

The work is `crobo.encoders.export_encoder` and `crobo.hub_export.export_hub`; this module
parses and prints.
"""

from __future__ import annotations

import argparse
import json

from crobo.encoders import export_encoder
from crobo.errors import CroboError


def export_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="crobo export",
        description="Write a run's encoder alone (timm keys): as safetensors (--out) and/or as a "
        "folder in timm's hub layout (--hub: config.json, model.safetensors, README.md) that "
        "crobo.load_encoder('local-dir:DIR') and timm.create_model('local-dir:DIR', "
        "pretrained=True) read, ready for `hf upload ORG/NAME DIR`.",
    )
    parser.add_argument("source", help="run folder or checkpoint")
    parser.add_argument("--out", help="FILE.safetensors")
    parser.add_argument("--hub", metavar="DIR", help="hub folder to write")
    parser.add_argument(
        "--hub-id", metavar="ORG/NAME", help="the id the model card's load commands name"
    )
    parser.add_argument(
        "--license", default="apache-2.0", help="the weights' license for the card (apache-2.0)"
    )
    parser.add_argument(
        "--force", action="store_true", help="overwrite an existing file or hub folder"
    )
    args = parser.parse_args(argv)
    if not (args.out or args.hub):
        raise CroboError("give --out FILE.safetensors, --hub DIR, or both")
    result: dict = {}
    if args.out:
        result = export_encoder(args.source, args.out, args.force)
    if args.hub:
        from crobo.hub_export import export_hub

        hub = export_hub(args.source, args.hub, args.force, args.hub_id, args.license)
        result = {**result, **hub} if result else hub
    print(json.dumps(result))
    return 0
