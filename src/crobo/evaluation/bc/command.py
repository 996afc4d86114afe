"""`crobo eval bc`: behavior cloning with frozen encoders on a suite's tasks.

    crobo eval bc --suite dmc --tasks reacher/easy walker/stand --encoders runs/crobo random:small \
        --demos demos --out results/bc_dmc --budget quick
    crobo eval bc --suite dmc --tasks reacher/easy --encoders state \
        --demos demos --out results/ceiling

Writes <out>/runs/<task>/<encoder>/seed<k>.json per run (a finished run is kept and reused when
the command is run again with the same settings), <out>/curves_<task>.png, and
<out>/summary.md + summary.json (rows = encoders, columns = tasks, mean ± 95% CI over seeds).
Features are cached in --cache (default <out>/features), so a second run encodes nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import re
from pathlib import Path

import torch

from crobo.errors import ConfigError
from crobo.evaluation.bc.core import Budget, Evaluator, Suite, run_bc
from crobo.evaluation.bc.features import load_featurizer
from crobo.evaluation.bc.summary import plot_curves, summarize, write_summary

# name -> "module:class"; a suite module is imported only when chosen.
SUITES = {
    "dmc": "crobo.evaluation.bc.dmc:DMCSuite",
    "kitchen": "crobo.evaluation.bc.kitchen:KitchenSuite",
}


def get_suite(name: str, **kwargs) -> Suite:
    """Instantiate a registered suite; unknown names fail with the list of valid names."""
    if name not in SUITES:
        raise ConfigError(f"unknown BC suite '{name}'. Valid: {', '.join(SUITES)}")
    module, cls = SUITES[name].split(":")
    return getattr(importlib.import_module(module), cls)(**kwargs)


def slug(text: str) -> str:
    """A file-name-safe form of a task or encoder spec."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "encoder"


def resolve_budget(suite: Suite, args: argparse.Namespace) -> Budget:
    """The named budget with command-line overrides (numbers only; same code path)."""
    budget = suite.budget(args.budget)
    schedule = budget.schedule
    if args.epochs is not None or args.steps is not None:
        schedule = dataclasses.replace(
            schedule, total=args.epochs if args.epochs is not None else args.steps
        )
    if args.eval_every is not None:
        schedule = dataclasses.replace(schedule, eval_every=args.eval_every)
    changes = {"schedule": schedule}
    if args.seeds is not None:
        changes["seeds"] = tuple(args.seeds)
    if args.rollouts is not None:
        changes["rollouts"] = args.rollouts
    if args.max_demos is not None:
        changes["demos"] = args.max_demos
    return dataclasses.replace(budget, **changes)


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="crobo eval bc", description=__doc__.split("\n")[0])
    p.add_argument("--suite", default="dmc", help=f"one of: {', '.join(SUITES)}")
    p.add_argument("--tasks", nargs="+", required=True)
    p.add_argument(
        "--encoders",
        nargs="+",
        required=True,
        help="encoder specs (run dir, .pt, .safetensors, random:<size>[:<seed>], "
        "py:module:function, state)",
    )
    p.add_argument("--out", type=Path, required=True)
    p.add_argument(
        "--demos",
        type=Path,
        default=None,
        help="demo root (<root>/<domain>_<task>/ or CortexBench pickles)",
    )
    p.add_argument("--budget", default="paper", help="paper or quick")
    p.add_argument(
        "--seeds", type=int, nargs="+", default=None, help="run seeds (default: the budget's)"
    )
    p.add_argument(
        "--epochs", type=int, default=None, help="override the schedule length (epoch suites)"
    )
    p.add_argument(
        "--steps", type=int, default=None, help="override the schedule length (step suites)"
    )
    p.add_argument("--eval-every", type=int, default=None)
    p.add_argument("--rollouts", type=int, default=None, help="rollouts per evaluation")
    p.add_argument(
        "--max-demos", type=int, default=None, help="demos used per task (default: the budget's)"
    )
    p.add_argument("--workers", type=int, default=2, help="rollout processes (0 = in this process)")
    p.add_argument(
        "--cache", type=Path, default=None, help="feature cache folder (default <out>/features)"
    )
    p.add_argument("--threads", type=int, default=None, help="torch threads in this process")
    p.add_argument(
        "--pickle-action-repeat",
        type=int,
        default=None,
        help="dmc only: the action repeat CortexBench demo pickles were recorded with (default 2, "
        "see docs/bc_dmc.md); crobo demo folders record their own",
    )
    return p.parse_args(argv)


def run_encoder(
    suite: Suite,
    spec: str,
    featurizer,
    evaluator: Evaluator,
    demo_sets: dict,
    budget: Budget,
    out: Path,
    cache: Path,
) -> list[dict]:
    """All runs of one encoder ((task, variant) x seeds); finished runs on disk are kept and
    reused."""
    runs: list[dict] = []
    for (task, variant), demos in demo_sets.items():
        for seed in budget.seeds:
            name = f"{slug(variant)}_seed{seed}.json" if variant else f"seed{seed}.json"
            path = out / "runs" / slug(task) / slug(spec) / name
            label = f"{task}{' ' + variant if variant else ''} | {spec} | seed {seed}"
            settings = {
                "budget": dataclasses.asdict(budget),
                "env": demos.env,
                "demo_source": demos.source,
            }
            if path.is_file():
                old = json.loads(path.read_text())
                if old.get("settings") != json.loads(json.dumps(settings)):
                    raise ConfigError(
                        f"{path} holds a run with other settings; use another --out "
                        "(existing results were left as they are)"
                    )
                print(f"{label}: kept {path} (peak {old['normalized_peak']:.1f})")
                runs.append(old)
                continue
            print(f"{label}: training ({budget.name} budget)", flush=True)
            result = run_bc(suite, task, featurizer, demos, budget, seed, cache, evaluator)
            record = result.to_dict() | {
                "encoder_spec": spec,
                "variant": variant,
                "settings": settings,
            }
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(record, indent=1) + "\n")
            tmp.replace(path)
            print(
                f"  peak {result.peak:.1f} ({suite.score_name}), normalized "
                f"{result.normalized_peak:.1f}, "
                f"{result.seconds:.0f} s, {result.feature_frames_encoded} demo frames encoded",
                flush=True,
            )
            runs.append(record)
    return runs


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    options = {}
    if args.pickle_action_repeat is not None:
        if args.suite != "dmc":
            raise ConfigError(
                f"--pickle-action-repeat applies to the dmc suite, not '{args.suite}'"
            )
        if args.pickle_action_repeat < 1:
            raise ConfigError(
                f"--pickle-action-repeat must be >= 1, got {args.pickle_action_repeat}"
            )
        options["pickle_action_repeat"] = args.pickle_action_repeat
    suite = get_suite(args.suite, **options)
    for task in args.tasks:
        if task not in suite.tasks:
            raise ConfigError(
                f"unknown {suite.name} task '{task}'. Valid: {', '.join(suite.tasks)}"
            )
    budget = resolve_budget(suite, args)
    out = args.out
    cache = args.cache or out / "features"
    demo_sets = {
        (task, v): suite.open_demos(task, args.demos, budget.demos, v)  # fail before any training
        for task in args.tasks
        for v in suite.variants(task)
    }
    featurizers = {spec: load_featurizer(spec) for spec in args.encoders}  # each spec checked
    out.mkdir(parents=True, exist_ok=True)  # only now: a refused input leaves no folder
    runs: list[dict] = []
    for spec, featurizer in featurizers.items():
        with Evaluator(suite, featurizer, args.workers) as evaluator:
            runs += run_encoder(suite, spec, featurizer, evaluator, demo_sets, budget, out, cache)
    for task in args.tasks:
        by_encoder = {
            spec: [r for r in runs if r["task"] == task and r["encoder_spec"] == spec]
            for spec in args.encoders
        }
        plot_curves(
            task,
            by_encoder,
            out / f"curves_{slug(task)}.png",
            budget.schedule.unit,
            suite.normalize,
            suite.report_name,
        )
    table = summarize(runs, args.tasks, args.encoders)
    notes = [
        f"suite {suite.name}, budget {budget.name}: {budget.demos} demos, {budget.schedule.total} "
        f"{budget.schedule.unit}s, evaluation every {budget.schedule.eval_every}, "
        f"{budget.rollouts} rollouts, "
        f"seeds {list(budget.seeds)}"
    ]
    for (task, variant), ds in demo_sets.items():
        expert = f"{ds.expert_return:.1f}" if ds.expert_return is not None else "unknown"
        name = f"{task} {variant}" if variant else task
        notes.append(
            f"{name}: demos {ds.source} (expert mean return {expert}), render "
            f"{ds.env.get('size')} px, "
            f"action repeat {ds.env.get('action_repeat')}, horizon "
            f"{ds.env.get('max_steps') or 'full'}"
        )
    write_summary(out, table, args.tasks, notes, suite.report_name)
    print((out / "summary.md").read_text())
    return 0
