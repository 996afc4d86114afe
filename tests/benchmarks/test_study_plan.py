"""The family study's plan: which runs, in what order, each method scaled onto the recipe under
the rules it was measured by, and the recipe keys its ledger is served by."""

import json
import sys

from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_plan import (  # noqa: E402
    ALIASES,
    AS_MEASURED,
    METHODS,
    Scale,
    StudyRun,
    controls_recipe,
    run_recipe,
    scaled_overrides,
    study_runs,
)
from study_stages import recipe_key  # noqa: E402

from crobo.config import load_config  # noqa: E402
from crobo.models.masking import num_visible  # noqa: E402


def _runs(seeds=3, mask_seeds=2):
    return study_runs([m for m in METHODS if m not in ALIASES], seeds, mask_seeds, 6)


def test_every_method_once_before_any_twice():
    names = [r.name for r in _runs()]
    methods = [m for m in METHODS if m not in ALIASES]
    assert names[: len(methods)] == [f"{m}_s0" for m in methods]
    assert len(names) == len(set(names)) == 7 * 3 + 2 * 2  # the mask ablation: 2 seeds
    assert "mask75_s2" not in names and "crobo_cpu_s2" in names
    assert names.index("mask95_s1") < names.index("crobo_cpu_s2")


def test_the_recipe_runs_the_preset_itself():
    run = _runs()[0]
    assert (run.method, run.preset) == ("crobo_cpu", "crobo_cpu")
    assert run.overrides == (*AS_MEASURED["crobo_cpu"], *Scale().overrides, "run.seed=0")


def test_a_baseline_takes_the_recipe_scale_and_keeps_its_own_choices():
    cpu = load_config("crobo_cpu")
    crop = load_config("cropmae_vits16", list(scaled_overrides("cropmae", 6)))
    assert (crop.model.size, crop.model.img_size, crop.model.patch_size) == (
        cpu.model.size, cpu.model.img_size, cpu.model.patch_size)  # fmt: skip
    assert crop.model.decoder_dim == cpu.model.decoder_dim // 2  # 256 of CroBo's 512 -> half
    assert crop.optim.peak_lr < cpu.optim.peak_lr  # CropMAE's lower lr, scaled
    n = cpu.model.vit.num_patches
    assert num_visible(n, crop.model.mask_ratio, crop.model.mask_count) == 1  # 98.5% -> 1 kept
    tobo = load_config("tobo_vits16", list(scaled_overrides("tobo", 6)))
    assert max(tobo.views.frame_gap) <= 6  # the paper's gaps mapped onto 12-frame clips


def test_every_run_is_built_under_the_rules_it_was_measured_by():
    """The study's runs predate crobo following the official code's visible count and crop:
    whatever the presets say now, the CroBo runs count masked_floor (7 of 64 visible at 90%),
    cut the local box from the frame, and every view is resized with box_filter."""
    for run in _runs(seeds=1, mask_seeds=1):
        cfg = load_config(run.preset, list(run.overrides))
        assert (cfg.views.resize_mode, cfg.data.crops) == ("box_filter", "pil"), run.name
        floor = run.method in ("crobo_cpu", "time", "timecrop", "mask75", "mask95")
        assert cfg.model.mask_count == ("masked_floor" if floor else "visible_int"), run.name
        crop_from = "global_view" if run.method == "cropmae" else "frame"
        assert cfg.views.local_from == crop_from, run.name
    crobo = load_config(*_plan("crobo_cpu"))
    assert crobo.model.num_visible == 7
    assert load_config(*_plan("mask95")).model.num_visible == 4  # "95%": 93.75% masked


def _plan(method):
    run = next(r for r in _runs(seeds=1, mask_seeds=1) if r.method == method)
    return run.preset, list(run.overrides)


def test_the_committed_ledger_is_served_by_the_plan():
    """Each ledger entry's key is the resolved recipe of its planned run (the controls': theirs),
    so a preset edit that changes what a study run is shows here, and the study would refuse the
    entry instead of serving figures of another recipe."""
    scale = Scale()
    keys = {r.name: recipe_key(**run_recipe(r, scale)) for r in _runs()}
    keys["controls"] = recipe_key(**controls_recipe(scale))
    folder = REPO / "benchmarks" / "results" / "family_study_runs"
    entries = {p.stem: json.loads(p.read_text()) for p in folder.glob("*.json")}
    assert set(entries) == set(keys)
    assert {name: e["key"] for name, e in entries.items()} == keys


def test_a_run_key_follows_its_preset_file_but_not_its_paths(tmp_path):
    preset = tmp_path / "mine.yaml"
    preset.write_text("extends: crobo_cpu\n")
    run = StudyRun("mine", 0, str(preset), ("run.seed=0",))
    key = recipe_key(**run_recipe(run, Scale()))
    moved = StudyRun("mine", 0, str(preset), ("run.seed=0", "data.path=/elsewhere",
                                                "run.out_dir=/tmp/other"))  # fmt: skip
    assert recipe_key(**run_recipe(moved, Scale())) == key
    preset.write_text("extends: crobo_cpu\nmodel: {decoder_depth: 2}\n")  # the YAML edited
    assert recipe_key(**run_recipe(run, Scale())) != key
