"""The family study: the paper's orderings measured by crobo's own runs, on 2 CPU cores.

    python benchmarks/family_study.py                  # the whole study, resumable (hours)
    python benchmarks/family_study.py --toy --work /tmp/study --results /tmp/study/out  # minutes

Every method of the family (benchmarks/study_plan.py scales each paper preset onto the CPU
recipe `crobo_cpu`) is pre-trained on the same CLEVR-style videos with the same budget, for
several seeds, and each run is measured by the same instruments:
- `crobo eval probe` (ridge and MLP probes on [CLS], 95% intervals over test videos) with its
  controls: a supervised ceiling of the recipe's architecture, a random ViT floor, raw pixels;
- the context gain of the run's decoder (`crobo eval recon`: own source [CLS] vs another clip's);
- curvature of [CLS] trajectories on held-out CLEVR videos and on a real clip (iscc-samples);
- quick behaviour cloning on reacher/easy and sdoor_open (left camera) beside the state ceiling
  and a random ViT.
Each stage writes its own folder under --work and is skipped when its result is there, so the
command can be stopped and started again. It ends by writing --results/family_study.json and
docs/STUDY.md (tables with mean and 95% interval over seeds, figures).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from study_plan import ALIASES, MASK_ABLATION, METHODS, RECIPE, StudyRun, study_runs  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
METRICS = ("positions_r2", "grid_colour_acc", "count_acc", "motion_r2")


@dataclass(frozen=True)
class Scale:
    """Sizes of everything the study makes: the real study and a toy one for CI."""

    pre_videos: int = 3000
    pre_frames: int = 12
    probe_videos: int = 4000
    probe_frames: int = 8
    curve_videos: int = 40
    curve_frames: int = 24
    size: int = 128
    seeds: int = 3
    mask_seeds: int = 2
    max_gap: int = 6
    overrides: tuple[str, ...] = ()
    probe_max_videos: int = 0
    ceiling_epochs: int | None = None
    probe_args: tuple[str, ...] = ()
    gain_videos: int = 128
    gain_pairs: int = 256
    bc_args: tuple[str, ...] = ("--budget", "quick", "--seeds", "0")
    bc_demos: int = 25
    bc_size: int = 128
    dmc_demo_args: tuple[str, ...] = ()
    iscc_frames: int = 50


TOY = Scale(
    pre_videos=6, pre_frames=6, probe_videos=8, probe_frames=4, curve_videos=2, curve_frames=6,
    size=32, seeds=1, mask_seeds=1, max_gap=2, probe_max_videos=0, ceiling_epochs=1,
    overrides=("model.img_size=32", "model.patch_size=8", "model.decoder_dim=32",
               "model.decoder_depth=1", "model.decoder_heads=2", "optim.global_batch=2",
               "optim.micro_batch=2", "optim.epochs=2", "optim.warmup_epochs=1",
               "data.num_workers=0", "run.precision=fp32", "run.log_every=1"),
    probe_args=("--ceiling-epochs", "1", "--stride", "1", "--gap", "2"),
    gain_videos=2, gain_pairs=4,
    bc_args=("--budget", "quick", "--epochs", "1", "--steps", "20", "--rollouts", "1",
             "--max-demos", "2", "--seeds", "0", "--workers", "0"),
    bc_demos=2, bc_size=32, dmc_demo_args=("--max-steps", "30"), iscc_frames=6,
)  # fmt: skip


@dataclass
class Progress:
    """A line per finished stage: what, how long, how many left, ETA from the mean stage time."""

    total: int
    done: int = 0
    seconds: list[float] = field(default_factory=list)
    start: float = field(default_factory=time.perf_counter)

    def stage(self, name: str, seconds: float | None) -> None:
        self.done += 1
        if seconds is not None:
            self.seconds.append(seconds)
        mean = sum(self.seconds) / len(self.seconds) if self.seconds else 0.0
        eta = mean * (self.total - self.done)
        took = "reused" if seconds is None else f"{seconds / 60:.1f} min"
        print(
            f"[study {self.done}/{self.total}] {name}: {took} | elapsed "
            f"{(time.perf_counter() - self.start) / 3600:.2f} h | ETA {eta / 3600:.2f} h",
            flush=True,
        )


def stage(progress: Progress, name: str, done_file: Path, work) -> dict:
    """Run `work()` unless `done_file` exists; either way return the JSON it holds."""
    if done_file.exists():
        progress.stage(name, None)
    else:
        start = time.perf_counter()
        work()
        if not done_file.exists():
            raise RuntimeError(f"stage {name} finished without writing {done_file}")
        progress.stage(name, time.perf_counter() - start)
    return json.loads(done_file.read_text())


# ---- the commands each stage runs (in this process, through crobo's own CLI) ----


def crobo(*argv: str) -> None:
    """Run one `crobo` command here; a non-zero exit stops the study with the command named."""
    from crobo.cli import main

    argv = [str(a) for a in argv]
    print("$ crobo " + " ".join(argv), flush=True)
    code = main(argv)
    if code:
        raise SystemExit(f"family study: `crobo {' '.join(argv)}` exited with {code}")


def write_json(path: Path, obj) -> None:
    """Written under a temporary name and renamed, so a stage is done only when complete."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    tmp.replace(path)


@dataclass(frozen=True)
class Paths:
    work: Path

    @property
    def pre(self) -> Path:  # pre-training videos (seed 0)
        return self.work / "data" / "pre"

    @property
    def probe(self) -> Path:  # the probe set (seed 11): train/test split by video
        return self.work / "data" / "probe"

    @property
    def curve(self) -> Path:  # held-out videos for curvature (seed 13)
        return self.work / "data" / "curve"

    @property
    def demos(self) -> Path:
        return self.work / "demos"

    def run(self, name: str) -> Path:
        return self.work / "runs" / name


BC_TASKS = (("dmc", "reacher/easy", ""), ("kitchen", "sdoor_open", "left_cap2"))


def make_data(scale: Scale, paths: Paths, progress: Progress) -> None:
    """The three CLEVR-style sets and the two BC tasks' demonstrations."""
    for path, videos, frames, seed in (
        (paths.pre, scale.pre_videos, scale.pre_frames, 0),
        (paths.probe, scale.probe_videos, scale.probe_frames, 11),
        (paths.curve, scale.curve_videos, scale.curve_frames, 13),
    ):
        stage(
            progress,
            f"render {path.name} ({videos} videos x {frames} frames)",
            path / "meta.json",
            lambda p=path, v=videos, f=frames, s=seed: crobo(
                "data", "clevr", "--out", p, "--videos", v, "--frames", f, "--size",
                scale.size, "--seed", s, "--workers", 2, "--no-progress",
            ),
        )  # fmt: skip
    reacher = paths.demos / "reacher_easy"
    stage(
        progress,
        "demos reacher/easy",
        reacher / "index.json",
        lambda: crobo(
            "demos", "dmc", "reacher/easy", "--episodes", scale.bc_demos, "--out", reacher,
            "--size", scale.bc_size, *scale.dmc_demo_args,
        ),
    )  # fmt: skip
    sdoor = paths.demos / "sdoor_open_left_cap2"
    stage(
        progress,
        "demos sdoor_open (left camera)",
        sdoor / "index.json",
        lambda: crobo(
            "demos", "kitchen", "sdoor_open", "--camera", "left_cap2", "--episodes",
            scale.bc_demos, "--out", sdoor, "--size", scale.bc_size,
        ),
    )  # fmt: skip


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


def run_bc(scale: Scale, paths: Paths, encoders: list[str], out: Path) -> None:
    """Quick BC on the study's two tasks (kitchen from the left camera only), one command."""
    crobo(
        "eval", "bc", "--suite", ",".join(s for s, _, _ in BC_TASKS),
        "--tasks", *(t for _, t, _ in BC_TASKS),
        "--variants", *(v for _, _, v in BC_TASKS if v),
        "--encoders", *encoders, "--demos", paths.demos, "--out", out, *scale.bc_args,
    )  # fmt: skip


def curvature_videos(paths: Paths) -> list[str]:
    return [str(paths.curve / "videos")]


def iscc_clip() -> str:
    import iscc_samples

    return str(Path(iscc_samples.__file__).parent / "files" / "video" / "demo.mp4")


def measure_controls(scale: Scale, paths: Paths, arch: str, progress: Progress) -> dict:
    """Ceiling, random floor and pixels through the probe; their curvature; BC of the state
    ceiling and the random ViT."""
    out = paths.work / "controls"

    def probe() -> None:
        crobo(
            "eval", "probe", "--controls", "--arch", arch, "--probe", "ridge,mlp", "--data",
            paths.probe, "--out", out / "probe", "--force", *scale.probe_args,
        )  # fmt: skip

    res = stage(progress, "controls: probe", out / "probe" / "results.json", probe)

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
        for key, videos, frames in (
            ("clevr", curvature_videos(paths), scale.curve_frames),
            ("iscc", [iscc_clip()], scale.iscc_frames),
        ):
            r = straightness.run(encs, videos, out / f"curve_{key}", frames, plots=2)
            labels = list(r["summary"])
            got[key] = {"ceiling": r["summary"][labels[0]], "random": r["summary"][labels[1]],
                        "pixels": r["summary"]["pixels"]}  # fmt: skip
        write_json(out / "curves.json", got)

    cur = stage(progress, "controls: curvature", out / "curves.json", curves)

    def bc() -> None:
        run_bc(scale, paths, ["state", f"random:{arch}"], out / "bc")
        write_json(
            out / "bc.json",
            {"state": bc_scores(out / "bc", "state"),
             "random": bc_scores(out / "bc", f"random:{arch}")},
        )  # fmt: skip

    bcs = stage(progress, "controls: BC (state, random ViT)", out / "bc.json", bc)
    ctl_labels = res["controls"]
    labels = {
        "ceiling": ctl_labels["ceiling"][arch],
        "random": ctl_labels["random"][arch],
        "pixels": ctl_labels["pixels"],
    }
    controls = {}
    for role, label in labels.items():
        m = probe_metrics(res["results"][label])
        m.update(curvature_metrics(cur["clevr"], role, "curvature"))
        m.update(curvature_metrics(cur["iscc"], role, "curvature_iscc"))
        if role in bcs:
            m["bc"] = bcs[role]
        controls[role] = m
    controls["state"] = {"bc": bcs["state"]}
    return controls


def measure_run(scale: Scale, paths: Paths, run: StudyRun, progress: Progress) -> dict:
    """Pre-train one run (resuming a killed one), then its probe, context gain, curvature, BC."""
    root = paths.run(run.name)
    pre = root / "pretrain"

    def pretrain() -> None:
        start = time.perf_counter()
        if (pre / "checkpoints" / "last.pt").exists():
            crobo("pretrain", "--resume", pre)
        else:
            crobo(
                "pretrain", "--config", run.preset, *run.overrides,
                f"data.path={paths.pre / 'videos'}", f"run.out_dir={pre}",
            )  # fmt: skip
        write_json(root / "pretrain.json", {"seconds": time.perf_counter() - start})

    took = stage(progress, f"{run.name}: pre-train", root / "pretrain.json", pretrain)
    res = stage(
        progress,
        f"{run.name}: probe",
        root / "probe" / "results.json",
        lambda: crobo(
            "eval", "probe", "--encoder", pre, "--probe", "ridge,mlp", "--data", paths.probe,
            "--out", root / "probe", "--force", *scale.probe_args,
        ),
    )  # fmt: skip
    test_videos = [
        str(paths.probe / e["video"])
        for e in json.loads((paths.probe / "meta.json").read_text())["videos"]
        if e["split"] == "test"
    ][: scale.gain_videos]
    gain = stage(
        progress,
        f"{run.name}: context gain",
        root / "recon" / "results.json",
        lambda: crobo(
            "eval", "recon", "--encoder", pre, "--videos", *test_videos, "--out", root / "recon",
            "--samples", 8, "--gain-pairs", scale.gain_pairs, "--force",
        ),
    )  # fmt: skip
    curves = {}
    for key, videos, frames in (
        ("clevr", curvature_videos(paths), scale.curve_frames),
        ("iscc", [iscc_clip()], scale.iscc_frames),
    ):
        curves[key] = stage(
            progress,
            f"{run.name}: curvature ({key})",
            root / f"curve_{key}" / "results.json",
            lambda v=videos, f=frames, k=key: crobo(
                "eval", "straightness", "--encoder", pre, "--videos", *v, "--frames", f,
                "--plots", 1, "--out", root / f"curve_{k}", "--force",
            ),
        )  # fmt: skip

    def bc() -> None:
        run_bc(scale, paths, [str(pre)], root / "bc")
        write_json(root / "bc.json", bc_scores(root / "bc", str(pre)))

    bcs = stage(progress, f"{run.name}: BC", root / "bc.json", bc)
    label = next(lb for lb, m in res["results"].items() if m["role"] == "encoder")
    m = probe_metrics(res["results"][label])
    g = gain["context_gain"]
    m["context_gain"], m["context_gain_ci95"] = g["gain"], g["gain_ci95"]
    for key, prefix in (("clevr", "curvature"), ("iscc", "curvature_iscc")):
        summary = curves[key]["summary"]
        m.update(curvature_metrics(summary, next(k for k in summary if k != "pixels"), prefix))
    m.update(seed=run.seed, bc=bcs, pretrain_seconds=took["seconds"])
    return m


# ---- the study's results: family_study.json, docs/STUDY.md and its figure ----

SHOWN = ("positions_r2", "grid_colour_acc", "count_acc", "motion_r2", "context_gain",
         "curvature_deg", "curvature_iscc_deg")  # fmt: skip
LABELS = {
    "crobo_cpu": "CroBo (Crop)", "time": "Time", "timecrop": "Time+Crop", "tobo": "ToBo",
    "mae": "MAE", "siammae": "SiamMAE", "cropmae": "CropMAE", "mask75": "CroBo mask 75%",
    "mask90": "CroBo mask 90%", "mask95": "CroBo mask 95%",
}  # fmt: skip
# (claim, metric, methods from best to worst, True when higher is better)
CROP_TIME = ("crobo_cpu", "time", "timecrop")
MASKS = ("mask95", "mask90", "mask75")
FAMILY = ("crobo_cpu", "tobo", "mae")
ORDERINGS = (
    ("Crop > Time > Time+Crop (positions R2)", "positions_r2", CROP_TIME, True),
    ("mask 95 > 90 > 75 (positions R2)", "positions_r2", MASKS, True),
    ("CroBo > ToBo > MAE on what-is-where (positions R2)", "positions_r2", FAMILY, True),
    ("CroBo > ToBo > MAE on what-is-where (colour grid)", "grid_colour_acc", FAMILY, True),
    ("CroBo straighter than MAE (curvature, CLEVR)", "curvature_deg", ("crobo_cpu", "mae"), False),
    ("CroBo straighter than MAE (curvature, real clip)", "curvature_iscc_deg", ("crobo_cpu", "mae"),
     False),
)  # fmt: skip


def over_seeds(runs: list[dict], key: str) -> dict:
    """Mean and 95% t-interval half-width over a method's seeds."""
    from crobo.evaluation.common import mean_ci

    values = [r[key] for r in runs if r.get(key) is not None]
    if not values:
        return {"mean": None, "ci95": None, "n": 0}
    return mean_ci(values).as_dict()


def verdict(stats: dict, methods: tuple[str, ...], higher: bool) -> str:
    """'holds' (means in order, adjacent intervals apart), 'in order, intervals overlap',
    'does not hold', or 'not measured'."""
    if any(stats.get(m) is None or stats[m]["mean"] is None for m in methods):
        return "not measured"
    sign = 1 if higher else -1
    means = [sign * stats[m]["mean"] for m in methods]
    if any(a <= b for a, b in zip(means, means[1:])):
        return "does not hold"
    halves = [stats[m]["ci95"] for m in methods]
    if any(h is None for h in halves):
        return "in order (one seed: no interval)"
    apart = all(a - ha > b + hb for a, b, ha, hb in zip(means, means[1:], halves, halves[1:]))
    return "holds" if apart else "in order, intervals overlap"


def _cell(s: dict | None, spec: str) -> str:
    if not s or s.get("mean") is None:
        return "-"
    text = format(s["mean"], spec)
    return text + (f" ± {format(s['ci95'], spec)}" if s.get("ci95") is not None else "")


def write_report(study: dict, docs: Path, seconds: float) -> Path:
    """docs/STUDY.md: the table (mean ± 95% interval over seeds), the controls, the orderings,
    and a figure of positions R2 per method between the floor and the ceiling."""
    docs.mkdir(parents=True, exist_ok=True)
    stats = {
        method: {k: over_seeds(runs, k) for k in SHOWN} for method, runs in study["runs"].items()
    }
    bc_stats = {
        method: {t: over_seeds([r["bc"] for r in runs], t) for _, t, _ in BC_TASKS}
        for method, runs in study["runs"].items()
    }
    spec = {"positions_r2": ".3f", "motion_r2": ".3f", "grid_colour_acc": ".1%",
            "count_acc": ".1%", "context_gain": ".4f", "curvature_deg": ".1f",
            "curvature_iscc_deg": ".1f"}  # fmt: skip
    tasks = [t for _, t, _ in BC_TASKS]
    head = ["method", "seeds", *SHOWN, *(f"BC {t}" for t in tasks)]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for method, runs in study["runs"].items():
        cells = [LABELS.get(method, method), str(len(runs))]
        cells += [_cell(stats[method][k], spec[k]) for k in SHOWN]
        cells += [_cell(bc_stats[method][t], ".1f") for t in tasks]
        lines.append("| " + " | ".join(cells) + " |")
    for role, m in study["controls"].items():
        cells = [f"*{role}*", "-"]
        for k in SHOWN:
            v = m.get(k)
            cells.append("-" if v is None else format(v, spec[k]))
        cells += ["-" if m.get("bc", {}).get(t) is None else f"{m['bc'][t]:.1f}" for t in tasks]
        lines.append("| " + " | ".join(cells) + " |")
    order_lines = ["| claim (the paper) | here |", "| --- | --- |"]
    for claim, key, methods, higher in ORDERINGS:
        got = {m: stats[m][key] for m in methods if m in stats}
        order_lines.append(f"| {claim} | {verdict(got, methods, higher)} |")
    figure = plot_positions(study, stats, docs / "study_positions.png")
    r = study["recipe"]
    text = f"""# The family study

Produced by `python benchmarks/family_study.py` (results in `{study["results_file"]}`; this page
is rewritten by each run). Every method is pre-trained from its paper preset scaled onto the CPU
recipe `{r["preset"]}` (benchmarks/study_plan.py) on the same {r["pre_videos"]} CLEVR-style
videos ({r["pre_frames"]} frames, {r["size"]} px, seed 0), with the same budget of passes, and
measured by the same instruments: the what-is-where probe on the {r["probe_videos"]}-scene set
(seed 11; ridge probe on the [CLS]; figures with 95% intervals over test videos in the JSON),
the decoder's context gain (own source [CLS] vs another clip's, held-out pairs), the curvature of
[CLS] trajectories on {r["curve_videos"]} held-out CLEVR videos and on the iscc-samples clip, and
quick BC on reacher/easy and sdoor_open (left camera). Cells: mean ± 95% t-interval over the
pre-training seeds (seeds 0..n-1). Controls (one measurement each): *ceiling* = the same ViT
trained with supervision on the probe set's training videos; *random* = a random ViT of the same
architecture; *pixels* = raw pooled pixels (curvature: raw frames); *state* = BC on the
simulator state.

Scale: {r["scale"]}. Wall time of this run of the study: {seconds / 3600:.2f} h on
{r["machine"]}.

{chr(10).join(lines)}

![positions R2 per method]({figure.name})

## The paper's orderings, here

A claim *holds* when the means are in the claimed order and neighbouring 95% intervals over
seeds do not overlap; *in order, intervals overlap* means the seeds cannot separate them.

{chr(10).join(order_lines)}
"""
    path = docs / "STUDY.md"
    path.write_text(text + study.get("discussion", ""))
    return path


def plot_positions(study: dict, stats: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(study["runs"])
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(methods), 3.2))
    for i, method in enumerate(methods):
        s = stats[method]["positions_r2"]
        if s["mean"] is None:
            continue
        ax.bar(i, s["mean"], yerr=s["ci95"] or 0, color="tab:blue", alpha=0.8, capsize=3)
        values = [r["positions_r2"] for r in study["runs"][method]]
        ax.scatter([i] * len(values), values, color="k", s=8, zorder=3)
    for role, style in (("ceiling", "g--"), ("random", "r:"), ("pixels", "k-.")):
        v = study["controls"].get(role, {}).get("positions_r2")
        if v is not None:
            ax.axhline(v, linestyle=style[1:], color=style[0], lw=1, label=role)
    ax.set_xticks(range(len(methods)), [LABELS.get(m, m) for m in methods], rotation=30,
                  ha="right", fontsize=7)  # fmt: skip
    ax.set_ylabel("positions R2 (test videos)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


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
    args = p.parse_args(argv)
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
    from crobo.config import load_config

    cfg = load_config(RECIPE, list(scale.overrides))
    arch = f"{cfg.model.size}/{cfg.model.patch_size}@{cfg.model.img_size}"
    progress = Progress(total=5 + 3 + 6 * len(runs))
    start = time.perf_counter()
    make_data(scale, paths, progress)
    controls = measure_controls(scale, paths, arch, progress)
    results: dict[str, list[dict]] = {}
    for run in runs:
        if args.stop_after and time.perf_counter() - start > args.stop_after * 3600:
            print(f"family study: stopping after {args.stop_after} h; run again to go on")
            return 0
        results.setdefault(run.method, []).append(measure_run(scale, paths, run, progress))
    for alias, target in ALIASES.items():
        if alias in methods and target in results:
            n = scale.mask_seeds if alias in MASK_ABLATION else scale.seeds
            results[alias] = results[target][:n]
    import platform

    args.results.mkdir(parents=True, exist_ok=True)
    results_file = args.results / "family_study.json"
    study = {
        "recipe": {
            "preset": RECIPE, "arch": arch, "overrides": list(scale.overrides),
            "scale": asdict(scale), "pre_videos": scale.pre_videos, "pre_frames": scale.pre_frames,
            "probe_videos": scale.probe_videos, "curve_videos": scale.curve_videos,
            "size": scale.size, "seeds": scale.seeds, "mask_seeds": scale.mask_seeds,
            "machine": f"{platform.machine()}, {__import__('os').cpu_count()} CPU cores",
            "methods": {r.name: {"preset": r.preset, "overrides": list(r.overrides)} for r in runs},
        },
        "controls": controls,
        "runs": {m: results[m] for m in methods if m in results},
        "results_file": str(results_file.relative_to(REPO)) if results_file.is_relative_to(REPO)
        else str(results_file),
        "seconds": time.perf_counter() - start,
    }  # fmt: skip
    write_json(results_file, study)
    report = write_report(study, args.docs, study["seconds"])
    print(f"wrote {results_file} and {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
