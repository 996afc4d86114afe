import json

import pytest
import torch
from conftest import ArraySource

from crobo.config import load_config
from crobo.errors import CroboError
from crobo.runs import load_pretrain_checkpoint
from crobo.training import loop


@pytest.fixture
def memory_source(monkeypatch):
    monkeypatch.setattr(loop, "build_source", lambda cfg: ArraySource(clips=8, frames=6))


def losses(run_dir):
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return {r["step"]: r["loss"] for r in rows}


def test_run_folder_and_exact_resume(tmp_path, memory_source):
    full = tmp_path / "full"
    cfg = load_config("tiny_test", [f"run.out_dir={full}", "run.keep_every=4"])
    loop.train(cfg)
    ref = losses(full)
    assert sorted(ref) == list(range(1, 9))
    assert (full / "config.yaml").exists() and (full / "reconstruction.png").exists()
    assert any((full / "tb").iterdir())
    last = load_pretrain_checkpoint(full / "checkpoints" / "last.pt")
    assert last["step"] == 8 and last["config"]["run"]["out_dir"] == str(full)
    assert all(k.startswith(("encoder.", "decoder.")) for k in last["model"])
    assert "scaler" not in last  # fp32: no loss scaler, nothing to keep

    # continue from the step-4 checkpoint in another folder: the same losses, to the bit
    mid = load_pretrain_checkpoint(full / "checkpoints" / "step_0000004.pt")
    resumed = tmp_path / "resumed"
    loop.train(load_config(None, [f"run.out_dir={resumed}"], base=mid["config"]), resume=mid)
    again = losses(resumed)
    assert sorted(again) == [5, 6, 7, 8]
    assert all(again[s] == ref[s] for s in again), (again, ref)
    end = load_pretrain_checkpoint(resumed / "checkpoints" / "last.pt")
    for k, v in last["model"].items():
        torch.testing.assert_close(end["model"][k], v, rtol=0, atol=0)


def test_fp16_resume_continues_with_the_saved_loss_scale(
    tmp_path, memory_source, monkeypatch, capsys
):
    """fp16 forced onto the CPU (resolve_precision allows it on CUDA only) with a scaler whose
    scale moves every step, doubling after a finite step and halving after an fp16 overflow (at
    2^22 this run takes step 1 and overflows in step 2): a run resumed from step 1 ends with the
    full run's scale and weights; a fresh scale would be off by a factor of 2 and step 2 with it."""
    monkeypatch.setattr(loop, "resolve_precision", lambda requested, device: ("fp16", "forced"))
    monkeypatch.setattr(
        loop,
        "loss_scaler",
        lambda device, precision: torch.amp.GradScaler(
            "cpu", init_scale=2.0**22, growth_interval=1
        ),
    )
    full = tmp_path / "full"
    overrides = ["optim.global_batch=2", "optim.epochs=1", "optim.warmup_epochs=0.5"]
    overrides += ["run.keep_every=1"]  # 2 steps of one micro-batch, checkpoints after each
    loop.train(load_config("tiny_test", [f"run.out_dir={full}", *overrides]))
    last = load_pretrain_checkpoint(full / "checkpoints" / "last.pt")
    mid = load_pretrain_checkpoint(full / "checkpoints" / "step_0000001.pt")  # weights_only
    assert last["step"] == 2 and mid["scaler"]["scale"] != 2.0**22

    resumed = tmp_path / "resumed"
    capsys.readouterr()
    loop.train(load_config(None, [f"run.out_dir={resumed}"], base=mid["config"]), resume=mid)
    scale = mid["scaler"]["scale"]
    assert f"resuming at step 1 (loss scale {scale:.10g} restored)" in capsys.readouterr().err
    end = load_pretrain_checkpoint(resumed / "checkpoints" / "last.pt")
    assert end["scaler"] == last["scaler"]
    assert losses(resumed) == {2: losses(full)[2]}
    for k, v in last["model"].items():
        torch.testing.assert_close(end["model"][k], v, rtol=0, atol=0)


def test_losses_fall_on_a_learnable_signal(tmp_path, memory_source):
    out = tmp_path / "r"
    loop.train(
        load_config("tiny_test", [f"run.out_dir={out}", "optim.epochs=40", "run.log_every=100"])
    )
    curve = losses(out)
    first = sum(curve[s] for s in range(1, 6)) / 5
    final = sum(curve[s] for s in range(36, 41)) / 5
    assert final < first


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(
    tmp_path, memory_source, monkeypatch
):
    out = tmp_path / "r"
    calls = {"n": 0}
    real = loop.PretrainModel.forward

    def flaky(self, *a):
        calls["n"] += 1
        loss, pred, mask = real(self, *a)
        return (
            (loss * float("nan") if calls["n"] > 10 else loss),
            pred,
            mask,
        )  # 2 micro-steps a step

    monkeypatch.setattr(loop.PretrainModel, "forward", flaky)
    with pytest.raises(loop.TrainingDiverged, match="at step 5") as err:
        loop.train(load_config("tiny_test", [f"run.out_dir={out}"]))
    assert "last good checkpoint" in str(err.value)
    ckpt = load_pretrain_checkpoint(out / "checkpoints" / "last.pt")
    assert ckpt["step"] == 4
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values())


def test_too_little_data_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(loop, "build_source", lambda cfg: ArraySource(clips=2))
    with pytest.raises(CroboError, match="has 2 clips"):
        loop.train(load_config("tiny_test", [f"run.out_dir={tmp_path}"]))


def test_kept_checkpoints_land_on_keep_every_off_the_ckpt_grid(tmp_path, memory_source):
    # tiny_test writes last.pt every 2 steps; keep_every=3 kept nothing off that grid before
    run = tmp_path / "run"
    loop.train(load_config("tiny_test", [f"run.out_dir={run}", "run.keep_every=3"]))
    kept = sorted(p.name for p in (run / "checkpoints").glob("step_*.pt"))
    assert kept == ["step_0000003.pt", "step_0000006.pt"]
    assert load_pretrain_checkpoint(run / "checkpoints" / "step_0000003.pt")["step"] == 3


def test_resume_after_a_kill_leaves_each_step_once_in_the_metrics(tmp_path, memory_source):
    run = tmp_path / "run"
    loop.train(load_config("tiny_test", [f"run.out_dir={run}", "run.keep_every=4"]))
    ref = losses(run)
    # a kill after step 8 was logged but while last.pt still held step 4
    ckpts = run / "checkpoints"
    (ckpts / "last.pt").write_bytes((ckpts / "step_0000004.pt").read_bytes())
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"step": 9, "loss": 1.0')  # and a torn last line
    mid = load_pretrain_checkpoint(ckpts / "last.pt")
    loop.train(load_config(None, [], base=mid["config"]), resume=mid)
    steps = [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 9))
    assert losses(run) == ref


class BrokenFirstClip(ArraySource):
    def read(self, index, rng, count, gap):
        if index == 0:
            from crobo.data.video import BadClipError

            raise BadClipError("array clip 0", "decode_error", "broken on purpose")
        return super().read(index, rng, count, gap)


def test_a_run_states_the_broken_clips_it_skipped(tmp_path, monkeypatch, capsys):
    from crobo.data.robust import RobustSource

    monkeypatch.setattr(
        loop, "build_source", lambda cfg: RobustSource(BrokenFirstClip(clips=8), 0.5)
    )
    run = tmp_path / "run"
    with pytest.warns(UserWarning, match="broken on purpose"):
        loop.train(load_config("tiny_test", [f"run.out_dir={run}"]))
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["skipped_clips"] == 1  # one process: the clip is found once, then avoided
    assert "1 draws hit a broken clip and were replaced" in capsys.readouterr().err
    assert load_pretrain_checkpoint(run / "checkpoints" / "last.pt")["skipped_clips"] == 1
