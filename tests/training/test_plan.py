"""Each preset's plan, pinned: what a user checks with `crobo pretrain --config NAME --plan`.

The numbers follow the sources each preset names:
- huiwon-jang/RSP README ("[N_NODE] x [BATCH_SIZE_PER_GPU] x [ACCUM_ITER] = 1536") and
  naver-ai/tobo docs/Train.md lines 6-8 (accum_iter 8, batch_size 24, x 8 GPUs) with
  repeated_sampling 2: 1536 clips = 3072 view pairs per step; tobo main_pretrain_tobo.py line
  182 `eff_batch_size = batch_size * accum_iter * world_size`, line 185 `lr = blr *
  eff_batch_size / 256`, line 212 `epochs // repeated_sampling` (200 passes).
- alexandre-eymael/CropMAE scripts/train_cropmae_k400.sh: line 63 batch_size 128 (4 nodes x 4
  GPUs), line 65 blr 1e-4, line 89 repeated_sampling_factor 1, line 93 warmup_epochs_prop 0.05.
- Visible patches: facebookresearch/mae models_mae.py line 130 `len_keep = int(L * (1 -
  mask_ratio))` (tobo models_tobo.py 309, RSP models_rsp.py 262), which the official CroBo code
  writes too (KoreanChirs/CroBo pretraining/models_crobo.py, random_masking): 19 of 196 at 90%,
  where the CroBo paper's text, |M| = floor(rN), would keep 20.
"""

import json

import pytest
from conftest import run_cli, run_cli_here

from crobo.config import load_config
from crobo.training.plan import make_plan, plan_summary

CLIPS = 240_000  # about Kinetics-400's training videos


def plan(name: str, *overrides: str, world_size: int = 1) -> dict:
    cfg = load_config(name, list(overrides))
    return plan_summary(cfg, make_plan(cfg, CLIPS, world_size))


# name: (clips/step, pairs/step, peak lr, visible patches, total steps, warm-up steps, passes)
PLANS = {
    "crobo_vits16": (1536, 3072, 9e-4, 19, 156 * 200, 156 * 20, 200),
    "crobo_vitb16": (1536, 3072, 9e-4, 19, 156 * 50, 156 * 10, 50),
    "crobo_vitl16": (1536, 3072, 9e-4, 19, 156 * 50, 156 * 10, 50),
    "tobo_vits16": (1536, 3072, 9e-4, 19, 156 * 200, 156 * 20, 200),
    "mae_vits16": (1536, 3072, 9e-4, 49, 156 * 200, 156 * 20, 200),
    "siammae_vits16": (1536, 3072, 9e-4, 9, 156 * 200, 156 * 20, 200),
    "cropmae_vits16": (2048, 2048, 8e-4, 2, 117 * 400, 117 * 20, 400),
    "crop_vits16": (1536, 3072, 9e-4, 19, 156 * 50, 156 * 10, 50),
    "time_vits16": (1536, 3072, 9e-4, 19, 156 * 50, 156 * 10, 50),
    "timecrop_vits16": (1536, 3072, 9e-4, 19, 156 * 50, 156 * 10, 50),
    "crobo_vits16_mask75": (1536, 3072, 9e-4, 49, 156 * 50, 156 * 10, 50),
    "crobo_vits16_mask90": (1536, 3072, 9e-4, 19, 156 * 50, 156 * 10, 50),
    "crobo_vits16_mask95": (1536, 3072, 9e-4, 9, 156 * 50, 156 * 10, 50),
    "crobo_vits16_mask975": (1536, 3072, 9e-4, 4, 156 * 50, 156 * 10, 50),
}


@pytest.mark.parametrize("name", sorted(PLANS))
def test_each_preset_plan(name):
    p = plan(name)
    got = (
        p["clips_per_step"],
        p["pairs_per_step"],
        pytest.approx(p["peak_lr"]),
        p["visible_patches"],
        p["steps_total"],
        p["steps_warmup"],
        p["passes"],
    )
    assert got == PLANS[name]
    assert p["img_size"] == 224 and p["num_patches"] == 196


# name: (block, dim, depth, heads, MLP width, dropout, second pass)
DECODERS = {
    "crobo_vits16": ("self_attention", 512, 8, 16, 2048, 0.0, None),
    "tobo_vits16": ("cross_self", 512, 8, 16, 2048, 0.0, "patches"),  # models_tobo.py CSABlock
    "siammae_vits16": ("cross_self", 512, 8, 16, 2048, 0.0, None),  # RSP models_rsp.py CSABlock
    # CropMAE models/SiamMAE.py siam_mae_vit_small + components/DecoderBlock.py defaults
    "cropmae_vits16": ("post_norm", 256, 4, 8, 2048, 0.1, None),
    "mae_vits16": ("self_attention", 512, 8, 16, 2048, 0.0, None),
}


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_each_preset_decoder(name):
    d = plan(name)["decoder"]
    got = (
        d["block"],
        d["dim"],
        d["depth"],
        d["heads"],
        d["mlp_hidden"],
        d["dropout"],
        d["second_pass"],
    )
    assert got == DECODERS[name]
    # CropMAE's decoder_embed output goes into the cross-attention without a position table
    assert d["source_positions"] is {"cropmae_vits16": False}.get(
        name, True if d["block"] != "self_attention" else None
    )


def test_world_size_changes_accumulation_not_the_schedule():
    one, eight = plan("crobo_vits16"), plan("crobo_vits16", world_size=8)
    assert (one["accum_steps"], eight["accum_steps"]) == (16, 2)  # 96 clips per GPU forward
    assert one["pairs_per_micro_batch"] == 192
    for key in ("clips_per_step", "pairs_per_step", "peak_lr", "steps_total", "steps_warmup"):
        assert one[key] == eight[key]


def test_cli_plan_prints_one_json_object_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    r = run_cli(
        "pretrain", "--config", "crobo_vits16", "--plan", "--clips", "240000",
        f"run.out_dir={out}",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    p = json.loads(r.stdout)
    assert (p["clips_per_step"], p["pairs_per_step"], p["visible_patches"]) == (1536, 3072, 19)
    assert p["peak_lr"] == pytest.approx(9e-4) and p["method"] == "crobo"
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_plan_counts_the_clips_of_the_data(video_folder, tmp_path):
    r = run_cli(
        "pretrain", "--config", "tiny_test", "--plan", f"data.path={video_folder}",
        f"run.out_dir={tmp_path / 'run'}",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    p = json.loads(r.stdout)
    assert p["clips"] == 8 and p["steps_per_pass"] == 2 and p["pairs_per_step"] == 8
    assert not (tmp_path / "run").exists()


def test_cli_plan_errors_are_clear(tmp_path):
    for args, message in [
        (("--config", "crobo_vits16", "--clips", "10"), "--clips only goes with --plan"),
        (("--config", "crobo_vits16", "--plan", "--clips", "100"), "has 100 clips but one step"),
        (("--config", "tiny_test", "--plan"), "data.path is required"),
    ]:
        r = run_cli_here("pretrain", *args, cwd=tmp_path, check=False)
        assert r.returncode == 1 and message in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []
