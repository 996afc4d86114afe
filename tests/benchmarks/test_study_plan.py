"""The family study's plan: which runs, in what order, and each method scaled onto the recipe."""

import sys

from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_plan import ALIASES, METHODS, Scale, scaled_overrides, study_runs  # noqa: E402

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
    assert run.overrides == (*Scale().overrides, "run.seed=0")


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
