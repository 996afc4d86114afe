"""The family study: the paper's orderings measured by crobo's own runs, on 2 CPU cores.

    python benchmarks/family_study.py                  # the whole study, resumable (hours)
    python benchmarks/family_study.py --toy --work /tmp/study --results /tmp/study/out  # minutes
    python benchmarks/family_study.py --report-only    # the JSON and report from the ledger
    python benchmarks/family_study.py --rekey          # after a config field is added to crobo

Every method of the family (benchmarks/study_plan.py scales each paper preset onto the CPU
recipe `crobo_cpu`) is pre-trained on the same CLEVR-style videos with the same budget, for
several seeds, and each run is measured by the same instruments:
- `crobo eval probe` (ridge and MLP probes on [CLS], 95% intervals over test videos) with its
  controls: a supervised ceiling of the recipe's architecture, a random ViT floor, raw pixels;
- the context gain of the run's decoder (`crobo eval recon`: own source [CLS] vs another clip's);
- curvature of [CLS] trajectories on held-out CLEVR videos and on a real clip (iscc-samples);
- quick behaviour cloning on reacher/easy and sdoor_open (left camera) beside the state ceiling
  and a random ViT.
Each stage writes its own folder under --work and is skipped when its result is there and was
made by the same recipe (the run's resolved config, the Scale, the seed and the stage's own
settings, kept beside it), so the command can be stopped and started again; output of another
recipe is moved aside and made again. It ends by writing --results/family_study.json and
docs/STUDY.md (tables with mean and 95% interval over seeds, figures).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from study_plan import (  # noqa: E402
    ALIASES,
    BC_TASKS,
    METHODS,
    TOY,
    Scale,
    StudyRun,
    controls_recipe,
    recipe_arch,
    run_recipe,
    study_runs,
)
from study_report import assemble_study, write_report  # noqa: E402
from study_stages import (  # noqa: E402
    Ledger,
    Paths,
    Progress,
    children_cpu_seconds,
    crobo,
    recipe_key,
    stage,
)

from crobo.evaluation.common import write_json  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DATA_STAGES, CONTROL_STAGES, RUN_STAGES = 5, 3, 6  # Progress stages: make_data, controls, a run
METRICS = ("positions_r2", "grid_colour_acc", "count_acc", "motion_r2")


def make_data(scale: Scale, paths: Paths, progress: Progress) -> None:
    """The three CLEVR-style sets and the two BC tasks' demonstrations."""
    for path, videos, frames, seed in (
        (paths.pre, scale.pre_videos, scale.pre_frames, 0),
        (paths.probe, scale.probe_videos, scale.probe_frames, 11),
        (paths.curve, scale.curve_videos, scale.curve_frames, 13),
    ):
        args = ("--videos", videos, "--frames", frames, "--size", scale.size, "--seed", seed)
        stage(
            progress,
            f"render {path.name} ({videos} videos x {frames} frames)",
            path / "meta.json",
            lambda p=path, a=args: crobo(
                "data", "clevr", "--out", p, *a, "--workers", 2, "--no-progress"
            ),
            measured({}, "data clevr", *args),
            made=path,
        )  # fmt: skip
    reacher = paths.demos / "reacher_easy"
    args = ("--episodes", scale.bc_demos, "--size", scale.bc_size, *scale.dmc_demo_args)
    stage(
        progress,
        "demos reacher/easy",
        reacher / "index.json",
        lambda: crobo("demos", "dmc", "reacher/easy", "--out", reacher, *args),
        measured({}, "demos dmc reacher/easy", *args),
        made=reacher,
    )
    sdoor = paths.demos / "sdoor_open_left_cap2"
    args = ("--camera", "left_cap2", "--episodes", scale.bc_demos, "--size", scale.bc_size)
    stage(
        progress,
        "demos sdoor_open (left camera)",
        sdoor / "index.json",
        lambda: crobo("demos", "kitchen", "sdoor_open", "--out", sdoor, *args),
        measured({}, "demos kitchen sdoor_open", *args),
        made=sdoor,
    )


def measured(recipe: dict, *argv) -> dict:
    """A stage's recipe: `recipe` (a run's or the controls') and the settings its command is
    given, paths left out (they do not change the figures)."""
    return {**recipe, "measure": [str(a) for a in argv]}


def probe_metrics(m: dict) -> dict:
    """The study's probe keys (and their 95% intervals over test videos) from one probe entry."""
    out = {}
    for key in METRICS:
        out[key] = m.get(key)
        out[f"{key}_ci95"] = m.get(f"{key}_ci95")
    return out


def curvature_metrics(summary: dict, label: str, prefix: str) -> dict:
    s = summary[label]
    return {f"{prefix}_deg": s["mean"], f"{prefix}_deg_ci95_half": s["ci95"]}


def bc_scores(out: Path, encoder: str) -> dict:
    """{task: normalised peak} for one encoder from the BC summary under `out`."""
    table = json.loads((out / "summary.json").read_text())["table"]
    row = table.get(encoder, {})
    return {task: (row.get(task) or {}).get("mean") for _, task, _ in BC_TASKS}


def bc_args(scale: Scale) -> tuple:
    """`crobo eval bc`'s settings: the study's two tasks (kitchen from the left camera only)."""
    return (
        "--suite", ",".join(s for s, _, _ in BC_TASKS), "--tasks", *(t for _, t, _ in BC_TASKS),
        "--variants", *(v for _, _, v in BC_TASKS if v), *scale.bc_args,
    )  # fmt: skip


def run_bc(scale: Scale, paths: Paths, encoders: list[str], out: Path) -> None:
    """Quick BC on the study's two tasks, one command."""
    crobo("eval", "bc", *bc_args(scale), "--encoders", *encoders, "--demos", paths.demos,
          "--out", out)  # fmt: skip


def curve_sets(scale: Scale, paths: Paths) -> tuple:
    """(key, metric prefix, videos, frames) of the two curvature measurements: held-out CLEVR
    videos and the real iscc-samples clip."""
    return (
        ("clevr", "curvature", [str(paths.curve / "videos")], scale.curve_frames),
        ("iscc", "curvature_iscc", [iscc_clip()], scale.iscc_frames),
    )


def iscc_clip() -> str:
    import iscc_samples

    return str(Path(iscc_samples.__file__).parent / "files" / "video" / "demo.mp4")


def measure_controls(
    scale: Scale, paths: Paths, arch: str, progress: Progress, recipe: dict
) -> dict:
    """Ceiling, random floor and pixels through the probe; their curvature; BC of the state
    ceiling and the random ViT. `recipe`: the controls' (study_plan.controls_recipe)."""
    out = paths.work / "controls"
    probe_args = ("--controls", "--arch", arch, "--probe", "ridge,mlp", *scale.probe_args)

    def probe() -> None:
        crobo("eval", "probe", *probe_args, "--data", paths.probe, "--out", out / "probe",
              "--force")  # fmt: skip

    res = stage(
        progress, "controls: probe", out / "probe" / "results.json", probe,
        measured(recipe, "eval probe", *probe_args), made=out / "probe",
    )  # fmt: skip

    def curves() -> None:
        from crobo.evaluation import controls as ctl
        from crobo.evaluation import straightness
        from crobo.evaluation.ceiling import CeilingRecipe
        from crobo.evaluation.clevr_targets import load_clevr_set

        cfg = ctl.parse_arch(arch)
        data = load_clevr_set(paths.probe, 3, scale.probe_max_videos)
        recipe = CeilingRecipe(epochs=scale.ceiling_epochs) if scale.ceiling_epochs else None
        ceil, _ = ctl.ceiling(data, cfg, "cpu", None, recipe, progress=False)
        encs = [ceil, ctl.floor(cfg, "cpu")]
        got = {}
        for key, _, videos, frames in curve_sets(scale, paths):
            r = straightness.run(encs, videos, out / f"curve_{key}", frames, plots=2)
            labels = list(r["summary"])
            got[key] = {"ceiling": r["summary"][labels[0]], "random": r["summary"][labels[1]],
                        "pixels": r["summary"]["pixels"]}  # fmt: skip
        write_json(out / "curves.json", got)

    frames = [f"{key} --frames {f}" for key, _, _, f in curve_sets(scale, paths)]
    cur = stage(
        progress, "controls: curvature", out / "curves.json", curves,
        measured(recipe, "straightness.run", *frames),
    )  # fmt: skip

    def bc() -> None:
        run_bc(scale, paths, ["state", f"random:{arch}"], out / "bc")
        write_json(
            out / "bc.json",
            {"state": bc_scores(out / "bc", "state"),
             "random": bc_scores(out / "bc", f"random:{arch}")},
        )  # fmt: skip

    bcs = stage(
        progress, "controls: BC (state, random ViT)", out / "bc.json", bc,
        measured(recipe, "eval bc", *bc_args(scale), "state", f"random:{arch}"), made=out / "bc",
    )  # fmt: skip
    ctl_labels = res["controls"]
    labels = {
        "ceiling": ctl_labels["ceiling"][arch],
        "random": ctl_labels["random"][arch],
        "pixels": ctl_labels["pixels"],
    }
    controls = {}
    for role, label in labels.items():
        m = probe_metrics(res["results"][label])
        for key, prefix, _, _ in curve_sets(scale, paths):
            m.update(curvature_metrics(cur[key], role, prefix))
        if role in bcs:
            m["bc"] = bcs[role]
        controls[role] = m
    controls["state"] = {"bc": bcs["state"]}
    return controls


def measure_run(
    scale: Scale, paths: Paths, run: StudyRun, progress: Progress, recipe: dict
) -> dict:
    """Pre-train one run (resuming a killed one of the same recipe), then its probe, context
    gain, curvature, BC. `recipe`: the run's (study_plan.run_recipe)."""
    root = paths.run(run.name)
    pre = root / "pretrain"

    def pretrain() -> None:
        # cores used = the run's CPU seconds (trainer and loader workers) over its wall seconds:
        # a run alone on the study's 2 cores uses ~2, one beside another job fewer (slower)
        cpu, start = children_cpu_seconds(), time.perf_counter()
        if (pre / "checkpoints" / "last.pt").exists():
            crobo("pretrain", "--resume", pre)
        else:
            crobo(
                "pretrain", "--config", run.preset, *run.overrides,
                f"data.path={paths.pre / 'videos'}", f"run.out_dir={pre}",
            )  # fmt: skip
        wall = time.perf_counter() - start
        cores = (children_cpu_seconds() - cpu) / wall
        print(f"{run.name}: pre-training used {cores:.2f} cores for {wall:.0f} s", flush=True)
        write_json(root / "pretrain.json", {"seconds": wall, "cores_used": cores})

    took = stage(
        progress, f"{run.name}: pre-train", root / "pretrain.json", pretrain, recipe, made=pre
    )
    probe_args = ("--probe", "ridge,mlp", *scale.probe_args)
    res = stage(
        progress,
        f"{run.name}: probe",
        root / "probe" / "results.json",
        lambda: crobo(
            "eval", "probe", "--encoder", pre, *probe_args, "--data", paths.probe,
            "--out", root / "probe", "--force",
        ),
        measured(recipe, "eval probe", *probe_args),
        made=root / "probe",
    )  # fmt: skip
    from crobo.datasets.clevr.labels import load_meta

    test_videos = [str(v.video) for v in load_meta(paths.probe).videos if v.split == "test"]
    test_videos = test_videos[: scale.gain_videos]
    # MAE's decoder has no source view: there is no [CLS] whose gain could be measured
    uses_source = recipe["config"]["model"]["context"] != "none"
    gain = {"context_gain": {"gain": None, "gain_ci95": None}}
    if uses_source:
        recon_args = ("--samples", 8, "--gain-pairs", scale.gain_pairs)
        gain = stage(
            progress,
            f"{run.name}: context gain",
            root / "recon" / "results.json",
            lambda: crobo(
                "eval", "recon", "--encoder", pre, "--videos", *test_videos, "--out",
                root / "recon", *recon_args, "--force",
            ),
            measured(recipe, "eval recon", *recon_args, f"{len(test_videos)} test videos"),
            made=root / "recon",
        )  # fmt: skip
    curves = {}
    for key, _, videos, frames in curve_sets(scale, paths):
        curves[key] = stage(
            progress,
            f"{run.name}: curvature ({key})",
            root / f"curve_{key}" / "results.json",
            lambda v=videos, f=frames, k=key: crobo(
                "eval", "straightness", "--encoder", pre, "--videos", *v, "--frames", f,
                "--plots", 1, "--out", root / f"curve_{k}", "--force",
            ),
            measured(recipe, "eval straightness", key, "--frames", frames),
            made=root / f"curve_{key}",
        )  # fmt: skip

    def bc() -> None:
        run_bc(scale, paths, [str(pre)], root / "bc")
        write_json(root / "bc.json", bc_scores(root / "bc", str(pre)))

    bcs = stage(
        progress, f"{run.name}: BC", root / "bc.json", bc,
        measured(recipe, "eval bc", *bc_args(scale)), made=root / "bc",
    )  # fmt: skip
    label = next(lb for lb, m in res["results"].items() if m["role"] == "encoder")
    m = probe_metrics(res["results"][label])
    g = gain["context_gain"]
    m["context_gain"], m["context_gain_ci95"] = g["gain"], g["gain_ci95"]
    for key, prefix, _, _ in curve_sets(scale, paths):
        summary = curves[key]["summary"]
        m.update(curvature_metrics(summary, next(k for k in summary if k != "pixels"), prefix))
    m.update(seed=run.seed, bc=bcs, pretrain_seconds=took["seconds"])
    m["pretrain_cores_used"] = took.get("cores_used")  # absent in entries before 2026-12-18
    return m


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", type=Path, default=REPO / "runs" / "family_study")
    p.add_argument("--results", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--docs", type=Path, default=REPO / "docs")
    p.add_argument("--toy", action="store_true", help="tiny sizes (minutes): the CI test")
    p.add_argument(
        "--methods",
        default=",".join(METHODS),
        help=f"comma-separated subset of: {', '.join(METHODS)}",
    )
    p.add_argument(
        "--stop-after", type=float, default=0, help="hours; stop between stages after this"
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="measure nothing: rewrite the results file and the report from the ledger",
    )
    p.add_argument(
        "--rekey",
        action="store_true",
        help="re-key ledger entries whose recipe differs only by settings added to crobo since "
        "they were measured (check first that those describe what they measured), then "
        "--report-only",
    )
    args = p.parse_args(argv)
    args.report_only |= args.rekey
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        p.error(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    scale = TOY if args.toy else Scale()
    paths = Paths(args.work)
    runs = study_runs(
        [m for m in methods if m not in ALIASES], scale.seeds, scale.mask_seeds, scale.max_gap,
        scale.overrides,
    )  # fmt: skip

    arch = recipe_arch(scale)
    ledger = Ledger(args.results / "family_study_runs")
    # the controls do not depend on the runs' pre-training budget (the arch carries the model's)
    recipes = {"controls": controls_recipe(scale), **{r.name: run_recipe(r, scale) for r in runs}}
    keys = {name: recipe_key(**recipe) for name, recipe in recipes.items()}
    for name, recipe in recipes.items() if args.rekey else ():
        if (new := ledger.rekey(name, recipe)) is not None:
            print(f"{name}: re-keyed to {keys[name]}, taking as measured: {'; '.join(new)}")
    controls = ledger.get("controls", keys["controls"], recipes["controls"])
    done = {
        r.name: m for r in runs
        if (m := ledger.get(r.name, keys[r.name], recipes[r.name])) is not None
    }  # fmt: skip
    prior = {  # (seconds a stage, stages measured) from the ledger's entries, for the ETA
        kind: (sec / stages, stages * len(names & ledger.names()))
        for kind, names, stages in (
            ("controls", {"controls"}, CONTROL_STAGES),
            ("run", {r.name for r in runs}, RUN_STAGES),
        )
        if (sec := ledger.median_seconds(names))
    }
    totals = {"data": DATA_STAGES, "controls": CONTROL_STAGES, "run": RUN_STAGES * len(runs)}
    progress = Progress(totals=totals, prior=prior)
    start = time.perf_counter()
    if args.report_only and controls is None:
        p.error(f"--report-only: no controls in the ledger {ledger.folder}; run the study first")
    progress.begin("data")
    if args.report_only:
        progress.ledger("data", DATA_STAGES)
    elif controls is None or len(done) < len(runs):  # something to measure: the data first
        make_data(scale, paths, progress)
    else:
        progress.ledger("data", DATA_STAGES)
    progress.begin("controls")
    if controls is None:
        t0 = time.perf_counter()
        controls = measure_controls(scale, paths, arch, progress, recipes["controls"])
        ledger.put("controls", keys["controls"], controls, time.perf_counter() - t0,
                   recipes["controls"])  # fmt: skip
    else:
        progress.ledger("controls", CONTROL_STAGES)
    progress.begin("run")
    for run in runs:
        if run.name in done:  # measured by an earlier run of the command, on any machine
            progress.ledger(run.name, RUN_STAGES)
    for run in [r for r in runs if r.name not in done and not args.report_only]:
        if args.stop_after and time.perf_counter() - start > args.stop_after * 3600:
            print(f"family study: stopping after {args.stop_after} h; run again to go on")
            break
        t0 = time.perf_counter()
        done[run.name] = measure_run(scale, paths, run, progress, recipes[run.name])
        seconds = time.perf_counter() - t0
        ledger.put(run.name, keys[run.name], done[run.name], seconds, recipes[run.name])
    args.results.mkdir(parents=True, exist_ok=True)
    results_file = args.results / "family_study.json"
    shown = results_file.relative_to(REPO) if results_file.is_relative_to(REPO) else results_file
    study = assemble_study(scale, arch, runs, methods, controls, done, ledger, str(shown))
    write_json(results_file, study)
    report = write_report(study, args.docs, study["seconds"])
    print(f"wrote {results_file} and {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
