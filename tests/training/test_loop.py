import json

import pytest
import torch
from conftest import ArraySource

from crobo.errors import CroboError
from crobo.training import loop
from crobo.training.checkpoint import load_pretrain_checkpoint
from crobo.training.config import load_config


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
