"""The family study's plan: each method's paper preset scaled onto the CPU recipe, and the sizes.

`crobo_cpu` is the recipe (a preset); `Scale` (at the end) sizes the data, seeds and
evaluations. Every other method starts from its own paper preset (the fidelity presets: each
baseline as its code builds it) and takes the CPU recipe's scale:

- encoder: the recipe's size, resolution and patch (all methods share the encoder);
- decoder: each preset's width, depth and MLP width times the recipe's factor against
  crobo_vits16 (512 wide, 8 deep), at the recipe's head width, so CropMAE keeps its smaller
  decoder (256 x 4 -> half of CroBo's) and its post-norm block, dropout and source positions;
- batch and lr: each preset's clips per step and peak lr times the recipe's factor against
  crobo_vits16 (1536 clips, 9e-4), so CropMAE keeps 2048 frames without repeats and its lower lr;
- budget: the same epochs (samples seen per clip) and warm-up share for every method, i.e. the
  same number of view pairs; ToBo's second decoder pass and SiamMAE's cross-attention cost more
  per pair, so their runs take longer;
- frame gaps (Kinetics frames, 25-30 fps) map onto the CLEVR clips by the share of the longest
  paper gap (96 frames) -> `max_gap` frames;
- mask: each preset's ratio and counting rule; where the rule would leave no visible patch on the
  recipe's smaller grid (CropMAE: int(64 x 0.015) = 0), the ratio is lowered just enough to keep
  one (98% on 64 patches), the nearest the grid allows to CropMAE's 2 of 196;
- the rules the study was measured under (`AS_MEASURED`), pinned for every run, so that a later
  preset edit does not change what a run of the study is.

A run's recipe (`run_recipe`) is its resolved config (preset + overrides, built) without the
paths that do not change the learning, the study's Scale and the seed: the study keys its ledger
and its stages' outputs by it, so editing a preset's YAML changes the key of every run built
from it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from crobo.config import PretrainConfig, load_config, to_dict
from crobo.models.masking import num_visible

RECIPE = "crobo_cpu"
REFERENCE = "crobo_vits16"
PAPER_MAX_GAP = 96  # ToBo's max_distance (docs/Train.md); SiamMAE/RSP use 4-48

# study key -> paper preset. mask90 scales crobo_vits16_mask90, which is the recipe itself (90%,
# CroBo's count): its runs would repeat the recipe's bit for bit, so the study reuses those.
ALIASES = {"mask90": "crobo_cpu"}
METHODS: dict[str, str] = {
    "crobo_cpu": REFERENCE,
    "time": "time_vits16",
    "timecrop": "timecrop_vits16",
    "tobo": "tobo_vits16",
    "mae": "mae_vits16",
    "siammae": "siammae_vits16",
    "cropmae": "cropmae_vits16",
    "mask75": "crobo_vits16_mask75",
    "mask90": "crobo_vits16_mask90",
    "mask95": "crobo_vits16_mask95",
}
MASK_ABLATION = ("mask75", "mask90", "mask95")
# The study's 25 runs were measured before crobo followed the official code's visible count and
# crop; these overrides keep them describing what ran. Then CroBo's presets (and those extending
# them) removed floor(rN) patches (masked_floor: 7 of 64 visible at 90%, where visible_int keeps
# 6) and cut the local box from the full-resolution frame (local_from frame), MAE's relatives kept
# int(N(1-r)) (visible_int), CropMAE cut from the resized global view, and every view was resized
# with PIL's box= argument (views.resize_mode box_filter, before crop_first existed) in the loader
# (data.crops pil). local_from only acts on crop targets; it is pinned for every run all the
# same, so no run reads a preset's. A setting added to crobo later changes every run's recipe
# key: pin here what the runs did, then `family_study.py --rekey`.
_FLOOR = ("model.mask_count=masked_floor", "views.local_from=frame")
_INT = ("model.mask_count=visible_int", "views.local_from=frame")
_BOX = ("views.resize_mode=box_filter", "data.crops=pil")
AS_MEASURED: dict[str, tuple[str, ...]] = {
    **{m: (*_FLOOR, *_BOX) for m in ("crobo_cpu", "time", "timecrop", *MASK_ABLATION)},
    **{m: (*_INT, *_BOX) for m in ("tobo", "mae", "siammae")},
    "cropmae": ("model.mask_count=visible_int", "views.local_from=global_view", *_BOX),
}
# Settings that say where files are, not what is learned: left out of a run's recipe, so the
# same run from another work folder (or machine) keeps its key.
WHERE = (("data", "path"), ("data", "annotations"), ("data", "manifest"), ("run", "out_dir"))
# Quick BC of every run: (suite, task, variant); the kitchen task from the left camera only.
BC_TASKS = (("dmc", "reacher/easy", ""), ("kitchen", "sdoor_open", "left_cap2"))


@dataclass(frozen=True)
class StudyRun:
    method: str
    seed: int
    preset: str
    overrides: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.method}_s{self.seed}"


def _scaled_decoder(paper: PretrainConfig, ref: PretrainConfig, cpu: PretrainConfig) -> list[str]:
    head_width = cpu.model.decoder_dim // cpu.model.decoder_heads
    width = cpu.model.decoder_dim / ref.model.decoder_dim
    depth = cpu.model.decoder_depth / ref.model.decoder_depth
    dim = max(head_width, round(paper.model.decoder_dim * width / head_width) * head_width)
    out = [
        f"model.decoder_dim={dim}",
        f"model.decoder_depth={max(1, round(paper.model.decoder_depth * depth))}",
        f"model.decoder_heads={dim // head_width}",
    ]
    if paper.model.decoder_hidden:
        hidden = round(paper.model.decoder_hidden * dim / paper.model.decoder_dim)
        out.append(f"model.decoder_hidden={hidden}")
    return out


def _scaled_gap(paper: PretrainConfig, max_gap: int) -> list[str]:
    if not paper.views.needs_later_frame:
        return []
    lo, hi = paper.views.frame_gap
    scale = max_gap / PAPER_MAX_GAP
    hi_cpu = max(1, round(hi * scale))
    return [f"views.frame_gap=[{max(1, min(hi_cpu, round(lo * scale)))},{hi_cpu}]"]


def _scaled_mask(paper: PretrainConfig, cpu: PretrainConfig) -> list[str]:
    n = cpu.model.vit.num_patches
    if num_visible(n, paper.model.mask_ratio, paper.model.mask_count) >= 1:
        return []
    ratio = 1 - 1.5 / n  # the rule keeps exactly one patch
    assert num_visible(n, ratio, paper.model.mask_count) == 1
    return [f"model.mask_ratio={ratio:.6g}"]


def scaled_overrides(method: str, max_gap: int, extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    """key=value overrides that put `method`'s paper preset on the CPU recipe's scale, under the
    rules it was measured by (`AS_MEASURED`); `extra` (the Scale's) comes last."""
    pinned = AS_MEASURED[method]
    cpu = load_config(RECIPE, [*pinned, *extra])
    if method == "crobo_cpu":
        return (*pinned, *extra)
    paper, ref = load_config(METHODS[method], list(pinned)), load_config(REFERENCE)
    clips = paper.optim.global_batch * cpu.optim.global_batch / ref.optim.global_batch
    clips = max(1, round(clips))
    lr = paper.optim.peak_lr * cpu.optim.peak_lr / ref.optim.peak_lr
    m = cpu.model
    out = [
        f"model.size={m.size}",
        f"model.img_size={m.img_size}",
        f"model.patch_size={m.patch_size}",
        f"model.norm_pix_loss={str(m.norm_pix_loss).lower()}",
        *_scaled_decoder(paper, ref, cpu),
        f"data.source={cpu.data.source}",
        f"data.path={cpu.data.path}",
        f"data.num_workers={cpu.data.num_workers}",
        f"optim.global_batch={clips}",
        f"optim.micro_batch={clips}",
        f"optim.lr={lr:.6g}",
        f"optim.epochs={cpu.optim.epochs}",
        f"optim.warmup_epochs={cpu.optim.warmup_epochs}",
        f"run.precision={cpu.run.precision}",
        f"run.threads={cpu.run.threads}",
        f"run.log_every={cpu.run.log_every}",
        f"run.ckpt_every={cpu.run.ckpt_every}",
        f"run.preview_every={cpu.run.preview_every}",
        *_scaled_gap(paper, max_gap),
        *_scaled_mask(paper, cpu),
        *pinned,
    ]
    return (*out, *extra)


def study_runs(
    methods: list[str], seeds: int, mask_seeds: int, max_gap: int, extra: tuple[str, ...] = ()
) -> list[StudyRun]:
    """Every (method, seed) run, seed by seed: seed 0 of every method in the order given, then
    seed 1 of each, and so on, so a study spread over sessions has every method measured once
    before any is measured twice."""
    plans = {  # method -> (preset, overrides): the same for every seed, so made once
        m: (RECIPE if m == "crobo_cpu" else METHODS[m], scaled_overrides(m, max_gap, extra))
        for m in methods
    }
    runs = []
    for seed in range(max(seeds, mask_seeds)):
        for method, (preset, overrides) in plans.items():
            if seed < (mask_seeds if method in MASK_ABLATION else seeds):
                runs.append(StudyRun(method, seed, preset, (*overrides, f"run.seed={seed}")))
    return runs


# Settings added to the configs after the study's ledger was written, with the value that is the
# recipe as it was: at that value they stay out of the key, so the committed ledger and the
# recipes kept beside finished stages still match (another value is another recipe).
ADDED_LATER = (("model", "depth", 0),)


def resolved_config(preset: str, overrides: tuple[str, ...] | list[str]) -> dict:
    """The built config of `preset` + `overrides` as a plain dict, without the WHERE settings."""
    cfg = to_dict(load_config(preset, list(overrides)))
    for section, key in WHERE:
        cfg[section].pop(key)
    for section, key, default in ADDED_LATER:
        if cfg[section].get(key) == default:
            del cfg[section][key]
    return cfg


def run_recipe(run: StudyRun, scale: Scale) -> dict:
    """What a run's figures depend on, as JSON-able parts: its resolved config, the study's Scale
    (data sizes and the measurements' settings) and its seed. The ledger's key for the run and
    the recipe kept beside each of its stages' outputs are this (the measurement stages add what
    their command is given)."""
    return {
        "config": resolved_config(run.preset, run.overrides),
        "scale": asdict(scale),
        "seed": run.seed,
    }


def run_summary(run: StudyRun, scale: Scale) -> dict:
    """What a run is, from its config: the target's visible patches and its count rule, the frame
    gap (later-frame targets; with the paper preset's), the budget (view pairs per step, steps)
    and the model FLOPs (crobo.models.flops: analytic, forward + backward, a multiply-add 2) a
    view pair and in all."""
    from crobo.models.flops import pretrain_step_flops
    from crobo.training.plan import make_plan

    cfg = load_config(run.preset, list(run.overrides))
    m, plan = cfg.model, make_plan(cfg, scale.pre_videos, 1)
    pairs = plan.batch.pairs_per_step * plan.total_steps
    per_pair = pretrain_step_flops(m)
    later = cfg.views.needs_later_frame
    return {
        "mask_ratio": m.mask_ratio,
        "mask_count": m.mask_count,
        "visible": m.num_visible,
        "patches": m.vit.num_patches,
        "frame_gap": list(cfg.views.frame_gap) if later else None,
        "paper_frame_gap": list(load_config(run.preset).views.frame_gap) if later else None,
        "pairs_per_step": plan.batch.pairs_per_step,
        "steps": plan.total_steps,
        "pairs": pairs,
        "flops_per_pair": per_pair,
        "flops": per_pair * pairs,
    }


def recipe_arch(scale: Scale) -> str:
    """The recipe's encoder as the controls name it: SIZE/PATCH@SIDE."""
    m = load_config(RECIPE, list(scale.overrides)).model
    return f"{m.size}/{m.patch_size}@{m.img_size}"


def controls_recipe(scale: Scale) -> dict:
    """What the controls' figures depend on: the Scale less the runs' own settings (budget,
    seeds), the ViT they build (recipe_arch, resolved to its config) and the ceiling's training
    recipe."""
    from crobo.evaluation.ceiling import CeilingRecipe
    from crobo.evaluation.ceiling_cache import arch_record
    from crobo.evaluation.controls import parse_arch

    runs_own = ("overrides", "seeds", "mask_seeds")
    no_runs = {k: v for k, v in asdict(scale).items() if k not in runs_own}
    epochs = scale.ceiling_epochs
    ceiling = CeilingRecipe(epochs=epochs) if epochs else CeilingRecipe()
    vit = arch_record(parse_arch(recipe_arch(scale)))  # blocks only when set (ADDED_LATER)
    return {"scale": no_runs, "vit": vit, "ceiling": asdict(ceiling), "controls": True}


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
    # The per-run budget: the crobo_cpu preset's own (1,100 steps, 23.65 epochs = 11.8 passes,
    # warm-up 10%), the same number of view pairs for every method, so the study's crobo_cpu
    # runs are the preset whose figures docs/LEARNING.md reports (its wall time there too). The
    # budget before (300 steps) left every method near the random ViT (400-step runs read
    # 0.24-0.31).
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
