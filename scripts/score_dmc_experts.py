"""Score the shipped DMC experts on held-out seeds and record the result in their JSON.

    MUJOCO_GL=egl PYTHONPATH=src python scripts/score_dmc_experts.py --episodes 100
    MUJOCO_GL=egl PYTHONPATH=src python scripts/score_dmc_experts.py --action-repeat 2
    MUJOCO_GL=egl PYTHONPATH=src python scripts/score_dmc_experts.py --tasks finger/spin \
        --root runs/dmc_experts/candidates          # a candidate before it is shipped
    ... --root runs/dmc_experts/candidates --promote   # and ship it if it reaches its target

The training script keeps the best checkpoint by its mean return on 10 fixed evaluation seeds,
so that figure is chosen on those seeds and flatters the expert. This scores each expert on
seeds no training run looks at (20000 upward by default), acting every `--action-repeat`
control steps (the demos' setting: 2 by default, as CortexBench's), and writes them under
"held_out" (action repeat 1) or "held_out_action_repeat_<n>" in
`src/crobo/assets/experts/<domain>_<task>.json` (temp file + rename), beside the reference
experts' mean demo returns (CortexBench's DMC pickles). A task without a shipped expert is
reported and skipped.

`--promote` (with `--root`, a candidates folder) copies each candidate that reaches its task's
target on these held-out seeds over the shipped pair (weights and JSON, which then holds this
score; each through a temp file renamed into place), and leaves the shipped one where it does not.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from crobo.envs import dmc_experts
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
    p.add_argument(
        "--promote",
        action="store_true",
        help="ship each candidate under --root that reaches its target (see above)",
    )
    args = p.parse_args(argv)
    shipped = dmc_experts.EXPERT_DIR.resolve()
    if args.promote and (args.root is None or args.root.resolve() == shipped):
        p.error("--promote ships candidates from --root: name a folder other than the shipped one")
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
        if args.promote:
            promote(task, mean, args.root)
    return 0


def promote(task: str, mean: float, root: Path) -> None:
    """Copy `root`'s expert for `task` over the shipped one when `mean` reaches the target."""
    if task not in TARGET:
        print(f"{task:<14} not promoted: it has no target")
        return
    if mean < TARGET[task]:
        print(f"{task:<14} not promoted: {mean:.1f} < target {TARGET[task]}; the shipped one stays")
        return
    src, dst = expert_path(task, root), expert_path(task)
    pairs = [(src.with_suffix(x), dst.with_suffix(x)) for x in (".safetensors", ".json")]
    for a, b in pairs:  # both copied before either replaces the shipped file
        shutil.copyfile(a, b.with_name(b.name + ".tmp"))
    for _, b in pairs:
        b.with_name(b.name + ".tmp").replace(b)
    print(f"{task:<14} promoted: {mean:.1f} >= target {TARGET[task]}; {src} -> {dst.parent}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
