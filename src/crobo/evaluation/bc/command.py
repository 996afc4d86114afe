"""`crobo eval bc`: behavior cloning with frozen encoders on a suite's tasks, or the paper's nine.

    crobo eval bc --suite dmc --tasks reacher/easy walker/stand --encoders runs/crobo random:small \
        --demos demos --out results/bc_dmc --budget quick
    crobo eval bc --suite dmc --tasks reacher/easy --encoders state \
        --demos demos --out results/ceiling
    crobo eval bc --suite all --encoders state random:tiny runs/crobo \
        --demos demos --out results/bc --budget quick          # the paper's nine tasks
    crobo eval bc --suite dmc_official --encoders runs/crobo \
        --demos demos --out results/bc_dmc5                    # eval_run.sh's five DMC tasks

Writes <out>/runs/<task>/<encoder>/seed<k>.json per run (a finished run is kept and reused when
the command is run again with the same settings), <out>/curves_<task>.png, and
<out>/summary.md + summary.json (rows = encoders, columns = tasks in the paper's order, mean ±
95% CI over runs). Without --tasks every default task of the chosen suites runs; `--suite all`
is the paper's nine: the kitchen's five, then DMC's four. cheetah/run, the fifth task of the
official eval-DMC/eval_run.sh, runs only when asked for: `--tasks cheetah/run` (with the dmc
suite, the default, or all) or `--suite dmc_official` (that script's five). Features are cached
in --cache (default <out>/features), so a second run encodes nothing. --out is created only once
the demos and encoders are accepted.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

import torch

from crobo.errors import ConfigError
from crobo.evaluation.bc.core import Budget, Evaluator, Suite, run_bc
from crobo.evaluation.bc.features import load_featurizer
from crobo.evaluation.bc.summary import plot_curves, summarize, write_summary


@dataclass(frozen=True)
class SuiteEntry:
    """One `--suite` name: what builds the suite, and how the command line treats it."""

    target: str  # "module:callable" returning the suite; the module is imported only when chosen
    paper: bool = True  # part of `--suite all`, the paper's nine tasks
    pickle_action_repeat: bool = False  # takes --pickle-action-repeat (reads CortexBench pickles)


# In the paper's order (its BC table has the kitchen's five tasks, then DMC's four).
SUITES = {
    "kitchen": SuiteEntry("crobo.evaluation.bc.kitchen:KitchenSuite"),
    "dmc": SuiteEntry("crobo.evaluation.bc.dmc:DMCSuite", pickle_action_repeat=True),
    # the five tasks of the official eval-DMC/eval_run.sh: DMC's four and cheetah/run
    "dmc_official": SuiteEntry(
        "crobo.evaluation.bc.dmc:official_suite", paper=False, pickle_action_repeat=True
    ),
}


def get_suite(name: str, **kwargs) -> Suite:
    """Instantiate a registered suite; unknown names fail with the list of valid names."""
    if name not in SUITES:
        raise ConfigError(f"unknown BC suite '{name}'. Valid: {', '.join(SUITES)}")
    module, cls = SUITES[name].target.split(":")
    return getattr(importlib.import_module(module), cls)(**kwargs)


def runnable_tasks(suite: Suite) -> tuple[str, ...]:
    """Every task a suite runs when named: its default `tasks`, then the `optional_tasks` that
    some suites have (DMC: cheetah/run)."""
    return tuple(suite.tasks) + tuple(getattr(suite, "optional_tasks", ()))


def slug(text: str) -> str:
    """A file-name-safe form of a task or encoder spec."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "encoder"


def resolve_budget(suite: Suite, args: argparse.Namespace) -> Budget:
    """The named budget with command-line overrides (numbers only; same code path). --epochs
    changes suites trained in epochs, --steps those trained in steps."""
    budget = suite.budget(args.budget)
    schedule = budget.schedule
    total = {"epoch": args.epochs, "step": args.steps}[schedule.unit]
    if total is not None:
        schedule = dataclasses.replace(schedule, total=total)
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


def choose_suites(args: argparse.Namespace) -> dict[str, tuple[Suite, list[str]]]:
    """Suite name -> (suite, its tasks to run) from --suite (a name, names joined by commas,
    or 'all': the paper's suites) and --tasks (default: the suites' default tasks; a suite's
    optional tasks run only when named), in the paper's order."""
    if args.suite == "all":
        names = [n for n, entry in SUITES.items() if entry.paper]
    else:
        names = args.suite.split(",")
    for name in names:
        if name not in SUITES:
            raise ConfigError(f"unknown BC suite '{name}'. Valid: {', '.join(SUITES)}, all")
    names = [n for n in SUITES if n in names]
    if args.pickle_action_repeat is not None:
        takers = [n for n, entry in SUITES.items() if entry.pickle_action_repeat]
        if not any(n in takers for n in names):
            raise ConfigError(
                f"--pickle-action-repeat applies to the {' and '.join(takers)} suites, "
                f"not '{args.suite}'"
            )
        if args.pickle_action_repeat < 1:
            raise ConfigError(
                f"--pickle-action-repeat must be >= 1, got {args.pickle_action_repeat}"
            )
    chosen = {}
    for name in names:
        options = {}
        if SUITES[name].pickle_action_repeat and args.pickle_action_repeat is not None:
            options["pickle_action_repeat"] = args.pickle_action_repeat
        suite = get_suite(name, **options)
        if args.tasks is None:
            tasks = list(suite.tasks)
        else:
            tasks = [t for t in runnable_tasks(suite) if t in args.tasks]
        chosen[name] = (suite, tasks)
    owner: dict[str, str] = {}
    for name, (suite, _) in chosen.items():
        for task in runnable_tasks(suite):
            if task in owner:
                raise ConfigError(
                    f"suites {owner[task]} and {name} both run {task}; choose one of them"
                )
            owner[task] = name
    for task in args.tasks or []:
        if task not in owner:
            raise ConfigError(f"unknown {args.suite} task '{task}'. Valid: {', '.join(owner)}")
    units = {suite.budget(args.budget).schedule.unit for suite, _ in chosen.values()}
    for flag, unit in (("--epochs", "epoch"), ("--steps", "step")):
        if getattr(args, flag[2:]) is not None and unit not in units:
            raise ConfigError(f"{flag} applies to suites trained in {unit}s, not '{args.suite}'")
    known = {v for suite, tasks in chosen.values() for t in tasks for v in suite.variants(t)}
    for variant in args.variants or []:
        if variant not in known:
            raise ConfigError(
                f"--variants {variant}: the chosen tasks' variants are "
                f"{', '.join(sorted(v for v in known if v)) or 'none'}"
            )
    return {name: (suite, tasks) for name, (suite, tasks) in chosen.items() if tasks}


def chosen_variants(suite, task: str, wanted: list[str] | None) -> list[str]:
    """The task's variants ('' for a task without), narrowed to --variants where it has them."""
    variants = list(suite.variants(task))
    picked = [v for v in variants if not wanted or v in wanted]
    return picked or variants


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="crobo eval bc", description=__doc__.split("\n")[0])
    p.add_argument(
        "--suite",
        default="dmc",
        help=f"one of {', '.join(SUITES)}, several joined by commas, or all (the paper's nine "
        "tasks); dmc_official: the official eval_run.sh's five DMC tasks, with cheetah/run",
    )
    p.add_argument(
        "--tasks",
        nargs="+",
        default=None,
        help="default: every default task of the suites (optional ones, e.g. cheetah/run, run "
        "only when named here)",
    )
    p.add_argument(
        "--variants",
        nargs="+",
        default=None,
        help="only these variants of tasks that have them (kitchen cameras: left_cap2, "
        "right_cap2); default: all, as the protocol pools them",
    )
    p.add_argument(
        "--encoders",
        nargs="+",
        required=True,
        help="encoder specs (run dir, .pt, .safetensors, local-dir:PATH, hf-hub:ORG/NAME, "
        "random:<size>[-<blocks>][/<patch>@<side>][:<seed>], py:module:function, state)",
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
        help="dmc suites only: the action repeat CortexBench demo pickles were recorded with "
        "(default 2, see docs/bc_dmc.md); crobo demo folders record their own",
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
    chosen = choose_suites(args)
    budgets = {name: resolve_budget(suite, args) for name, (suite, _) in chosen.items()}
    out = args.out
    cache = args.cache or out / "features"
    demo_sets = {  # every suite's demos opened before any training, so a wrong folder fails now
        name: {
            (task, v): suite.open_demos(task, args.demos, budgets[name].demos, v)
            for task in tasks
            for v in chosen_variants(suite, task, args.variants)
        }
        for name, (suite, tasks) in chosen.items()
    }
    featurizers = {spec: load_featurizer(spec) for spec in args.encoders}  # each spec checked
    out.mkdir(parents=True, exist_ok=True)  # only now: a refused input leaves no folder
    runs: list[dict] = []
    for spec, featurizer in featurizers.items():
        for name, (suite, _) in chosen.items():
            with Evaluator(suite, featurizer, args.workers) as evaluator:
                runs += run_encoder(
                    suite, spec, featurizer, evaluator, demo_sets[name], budgets[name], out, cache
                )
    tasks, notes, metrics = [], [], []
    for name, (suite, suite_tasks) in chosen.items():
        budget = budgets[name]
        for task in suite_tasks:
            by_encoder = {
                spec: [r for r in runs if r["task"] == task and r["encoder_spec"] == spec]
                for spec in args.encoders
            }
            path = out / f"curves_{slug(task)}.png"
            unit = budget.schedule.unit
            plot_curves(task, by_encoder, path, unit, suite.normalize, suite.report_name)
        tasks += suite_tasks
        metrics.append(f"{suite.name}: {suite.report_name}")
        notes += suite_notes(suite, budget, demo_sets[name])
    table = summarize(runs, tasks, args.encoders, mean=len(chosen) == 1)
    metric = metrics[0].split(": ", 1)[1] if len(metrics) == 1 else "; ".join(metrics)
    write_summary(out, table, tasks, notes, metric)
    print((out / "summary.md").read_text())
    return 0


def suite_notes(suite: Suite, budget: Budget, demo_sets: dict) -> list[str]:
    """Lines for the summary: the budget, and per task where its demos came from and the
    environment settings the rollouts used (render size, camera, action repeat, ...)."""
    sched = budget.schedule
    notes = [
        f"suite {suite.name}, budget {budget.name}: {budget.demos} demos, {sched.total} "
        f"{sched.unit}s, evaluations after {sched.unit}s {sched.eval_points()}, "
        f"{budget.rollouts} rollouts each, seeds {list(budget.seeds)}; {suite.report_name}"
    ]
    for (task, variant), ds in demo_sets.items():
        name = f"{task} {variant}" if variant else task
        expert = f", expert mean return {ds.expert_return:.1f}" if ds.expert_return else ""
        env = ", ".join(f"{k} {v}" for k, v in ds.env.items())
        notes.append(f"{name}: demos {ds.source}{expert}; env: {env}")
    return notes
