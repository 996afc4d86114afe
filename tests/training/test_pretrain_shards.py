"""`crobo data prepare --format shards` then `crobo pretrain` on the shards (both in this
process): a tiny_test run trains, and resuming it from a middle checkpoint gives the same losses
to the bit."""

import json

import pytest
from conftest import run_cli_here

from crobo.config import load_config
from crobo.runs import load_pretrain_checkpoint
from crobo.training import loop

pytest.importorskip("simplejpeg")


def test_tiny_pretrain_on_shards_runs_and_resumes_exactly(tmp_path, video_folder):
    shards, full = tmp_path / "shards", tmp_path / "full"
    done = run_cli_here("data", "prepare", video_folder, shards, "--format", "shards",
                   "--short-side", "48", "--clips-per-shard", "3", "--workers", "1")  # fmt: skip
    assert "8 clips, 96 frames, 0 left out" in done.stdout
    run_cli_here("pretrain", "--config", "tiny_test", "data.source=shards", f"data.path={shards}",
            f"run.out_dir={full}", "run.keep_every=4")  # fmt: skip
    rows = [json.loads(x) for x in (full / "metrics.jsonl").read_text().splitlines()]
    ref = {r["step"]: r["loss"] for r in rows}
    assert sorted(ref) == list(range(1, 9)) and rows[-1]["skipped_clips"] == 0

    mid = load_pretrain_checkpoint(full / "checkpoints" / "step_0000004.pt")
    resumed = tmp_path / "resumed"
    loop.train(load_config(None, [f"run.out_dir={resumed}"], base=mid["config"]), resume=mid)
    rows = [json.loads(x) for x in (resumed / "metrics.jsonl").read_text().splitlines()]
    assert {r["step"]: r["loss"] for r in rows} == {s: ref[s] for s in (5, 6, 7, 8)}


def test_crops_on_the_device_train_as_pillows_crops(tmp_path, video_folder):
    """data.crops device cuts the views Pillow cuts (the same draws, the same pixels), so the
    losses match those of data.crops pil to float order; data.crops torch trains too."""
    from crobo.data.shard_writer import ShardSettings, prepare_shards
    from crobo.data.sources import DataConfig, build_source

    shards = tmp_path / "shards"
    source = build_source(DataConfig(source="video_folder", path=str(video_folder))).source
    prepare_shards(source, video_folder, shards, ShardSettings(48), workers=1, progress=False)
    curves = {}
    for crops in ("pil", "device", "torch"):
        out = tmp_path / crops
        cfg = load_config("tiny_test", ["data.source=shards", f"data.path={shards}",
                                        f"data.crops={crops}", f"run.out_dir={out}",
                                        "optim.epochs=4"])  # fmt: skip
        loop.train(cfg)
        rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
        curves[crops] = [r["loss"] for r in rows]
    assert len(curves["pil"]) == 4
    assert curves["device"] == pytest.approx(curves["pil"], rel=1e-6)
    assert curves["torch"] == pytest.approx(curves["pil"], rel=0.05)
