"""The command line of the agreement harness (scripts/lerobot_agreement.py): `row` makes or
finishes one row, `table` prints every finished row under a cache folder."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from crobo.errors import ConfigError, CroboError
from crobo.evaluation.lerobot import report
from crobo.evaluation.lerobot.agreement import Row, run_row


def rows_in(cache: Path) -> list[dict]:
    return [json.loads(f.read_text()) for f in sorted(Path(cache).glob("runs/*/eval-*/row.json"))]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description="lerobot-eval against crobo's own rollout, episode by episode"
    )
    sub = p.add_subparsers(dest="what", required=True)
    r = sub.add_parser("row", help="make (or finish) one row; prints it as markdown")
    t = sub.add_parser("table", help="print every finished row under --cache as one table")
    for q in (r, t):
        q.add_argument("--cache", type=Path, required=True, help="where every stage writes")
    r.add_argument("--task", required=True, help="a kitchen task or a DMC domain/task")
    r.add_argument("--camera", default=None, help="kitchen: left_cap2 (default) or right_cap2")
    r.add_argument("--encoder", required=True, help="a crobo run folder or random:... spec")
    r.add_argument("--demos", type=int, required=True, help="expert demonstrations to train on")
    r.add_argument("--steps", type=int, required=True, help="lerobot-train steps")
    r.add_argument("--episodes", type=int, required=True, help="evaluation episodes")
    r.add_argument(
        "--seed", type=int, default=None,
        help="lerobot-eval --seed S: episode i is seeded S + i (default: crobo eval bc's first, "
        "100000 kitchen, 1000 DMC)",
    )  # fmt: skip
    r.add_argument("--size", type=int, default=64, help="rendered side in pixels (default 64)")
    r.add_argument("--batch-size", type=int, default=32, help="lerobot-train --batch_size")
    r.add_argument("--demo-seed", type=int, default=0, help="crobo demos --seed")
    r.add_argument("--demo-steps", type=int, default=None, help="DMC: cut each demo (tests)")
    r.add_argument("--writer", default="auto", help="crobo demos export --writer")
    r.add_argument("--device", default="cpu", help="lerobot-train --policy.device")
    args = vars(p.parse_args(argv))
    what, cache = args.pop("what"), args.pop("cache")
    try:
        if what == "table":
            rows = rows_in(cache)
            if not rows:
                raise ConfigError(f"no finished rows under {cache}/runs/*/eval-*/row.json")
            print(report.table(rows))
            return 0
        done = run_row(cache, Row(**args))
    except ConfigError as err:
        sys.stderr.write(f"lerobot_agreement: error: {err}\n")
        return 2
    except CroboError as err:  # a failed stage (its log is named) or a bad demo folder
        sys.stderr.write(f"lerobot_agreement: error: {' '.join(str(err).split())}\n")
        return 1
    print(report.table([done]))
    print(f"row: {Path(done['paths']['row'])}")
    return 0
