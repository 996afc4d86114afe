"""Score the shipped DMC experts on held-out seeds and record the result in their JSON.

    MUJOCO_GL=egl PYTHONPATH=src python scripts/score_dmc_experts.py --episodes 100
    MUJOCO_GL=egl PYTHONPATH=src python scripts/score_dmc_experts.py --action-repeat 2
    MUJOCO_GL=egl PYTHONPATH=src python scripts/score_dmc_experts.py --tasks finger/spin \
        --root runs/dmc_experts/candidates          # a candidate before it is shipped

The training script keeps the best checkpoint by its mean return on 10 fixed evaluation seeds,
so that figure is chosen on those seeds and flatters the expert. This scores each expert on
seeds no training run looks at (20000 upward by default), acting every `--action-repeat`
control steps (the demos' setting: 2 by default, as CortexBench's), and writes them under
"held_out" (action repeat 1) or "held_out_action_repeat_<n>" in
`src/crobo/assets/experts/<domain>_<task>.json` (temp file + rename), beside the reference
experts' mean demo returns (CortexBench's DMC pickles). A task without a shipped expert is
reported and skipped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from crobo.envs.dmc import DEFAULT_ACTION_REPEAT, TASKS
from crobo.envs.dmc_experts import evaluate_expert, expert_path, load_expert, write_expert_info
from crobo.errors import CheckpointError

# The paper's four; cheetah/run has neither yet (its CortexBench demo return is not measured here).
REFERENCE = {"walker/stand": 971, "walker/walk": 918, "reacher/easy": 963, "finger/spin": 743}
TARGET = {"walker/stand": 900, "walker/walk": 850, "reacher/easy": 900, "finger/spin": 700}


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", nargs="+", default=list(TASKS))
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=20_000)
    p.add_argument("--action-repeat", type=int, default=DEFAULT_ACTION_REPEAT)
    p.add_argument("--no-write", action="store_true", help="print only")
    p.add_argument(
        "--root",
        type=Path,
        default=None,
        help="experts' folder (default: the shipped ones); the scores go into its JSONs",
    )
    args = p.parse_args(argv)
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    print(f"action repeat {args.action_repeat}, seeds {seeds[0]}-{seeds[-1]}")
    print(
        f"{'task':<14}{'held-out mean':>14}{'std':>7}{'min':>7}{'target':>8}{'reference':>10}  "
        "seconds"
    )
    for task in args.tasks:
        try:
            expert = load_expert(task, args.root)
        except CheckpointError as err:
            print(f"{task:<14} no expert: {err}")
            continue
        start = time.time()
        returns = [float(r) for r in evaluate_expert(expert, task, seeds, args.action_repeat)]
        mean = float(np.mean(returns))
        print(
            f"{task:<14}{mean:14.1f}{np.std(returns):7.1f}{min(returns):7.1f}"
            f"{TARGET.get(task, '-'):>8}{REFERENCE.get(task, '-'):>10}  {time.time() - start:.0f}"
        )
        path = expert_path(task, args.root).with_suffix(".json")
        if args.no_write or not path.is_file():
            continue
        info = json.loads(path.read_text())
        key = (
            "held_out"
            if args.action_repeat == 1
            else f"held_out_action_repeat_{args.action_repeat}"
        )
        info[key] = {
            "mean_return": mean,
            "returns": returns,
            "seeds": seeds,
            "action_repeat": args.action_repeat,
        }
        write_expert_info(task, info, args.root)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
