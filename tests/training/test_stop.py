"""A stop signal finishes the step in flight, checkpoints it and exits; the resumed run ends
with the uninterrupted run's weights to the bit."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from conftest import REPO, ArraySource, wait_for_steps

from crobo.config import load_config
from crobo.errors import RunStopped
from crobo.runs import load_pretrain_checkpoint
from crobo.training import loop
from crobo.training.stop import StopRequest


@pytest.fixture
def memory_source(monkeypatch):
    monkeypatch.setattr(loop, "build_source", lambda cfg: ArraySource(clips=8, frames=6))


def steps_logged(run_dir):
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [json.loads(line)["step"] for line in lines]


def signal_during_step(monkeypatch, step: int, signum: int, accum: int = 2) -> None:
    """Send `signum` to this process while the loop moves step `step`'s first micro-batch
    (1-based; tiny_test moves 2 micro-batches per step)."""
    move, calls = loop.to_device, []

    def moving(*args, **kwargs):
        calls.append(1)
        if len(calls) == (step - 1) * accum + 1:
            os.kill(os.getpid(), signum)
        return move(*args, **kwargs)

    monkeypatch.setattr(loop, "to_device", moving)


def test_a_signalled_run_saves_its_step_and_resumes_to_the_same_weights(
    tmp_path, memory_source, monkeypatch, capsys
):
    signum = signal.SIGTERM
    full = tmp_path / "full"
    loop.train(load_config("tiny_test", [f"run.out_dir={full}"]))  # 8 steps, ckpt_every 100
    before = signal.getsignal(signum)
    run = tmp_path / "run"
    with monkeypatch.context() as patch:
        signal_during_step(patch, 3, signum)
        with pytest.raises(RunStopped) as stopped:
            loop.train(load_config("tiny_test", [f"run.out_dir={run}"]))
    assert stopped.value.exit_code == 128 + signum
    assert signal.getsignal(signum) is before  # the handler is the run's only
    name = signal.Signals(signum).name
    assert f"stopped by {name} after step 3 of 8" in capsys.readouterr().err
    assert f"crobo pretrain --resume {run}" in str(stopped.value)
    mid = load_pretrain_checkpoint(run / "checkpoints" / "last.pt")
    assert mid["step"] == 3 and steps_logged(run) == [1, 2, 3]
    loop.train(load_config(None, [], base=mid["config"]), resume=mid)
    assert steps_logged(run) == list(range(1, 9))
    end = load_pretrain_checkpoint(run / "checkpoints" / "last.pt")["model"]
    ref = load_pretrain_checkpoint(full / "checkpoints" / "last.pt")["model"]
    for key, value in ref.items():
        torch.testing.assert_close(end[key], value, rtol=0, atol=0)


def test_a_signal_on_the_last_step_just_finishes(tmp_path, memory_source, monkeypatch):
    run = tmp_path / "run"
    signal_during_step(monkeypatch, 8, signal.SIGTERM)
    loop.train(load_config("tiny_test", [f"run.out_dir={run}"]))
    assert load_pretrain_checkpoint(run / "checkpoints" / "last.pt")["step"] == 8
    assert (run / "reconstruction.png").exists()


def test_slurms_sigusr1_asks_too_and_names_the_exit_code():
    with StopRequest() as stop:
        stop.arm()
        os.kill(os.getpid(), signal.SIGUSR1)
        assert stop.requested and stop.name == "SIGUSR1"
    assert RunStopped("x", stop.signum).exit_code == 138
    assert RunStopped("x", None).exit_code == 143  # another rank was signalled


def test_before_it_is_armed_a_signal_acts_as_usual():
    # Python's own handler as "usual": a shell's `cmd &` starts the tests with SIGINT ignored
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with StopRequest() as stop, pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)  # the data are still being listed: nothing to save
            time.sleep(1)
        assert not stop.requested
    finally:
        signal.signal(signal.SIGINT, before)


def test_a_second_ctrl_c_stops_at_once():
    with StopRequest() as stop:
        stop.arm()
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.requested and stop.name == "SIGINT"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs in this thread between bytecodes


def test_sigterm_to_the_process_group_with_a_loader_worker(tmp_path, video_folder):
    """As SLURM or a shell's kill of a job stops it: every process in the group is signalled,
    the spawned loader worker too, which must not die of it before the step is saved."""
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "crobo", "pretrain", "--config", "tiny_test",
         f"data.path={video_folder}", f"run.out_dir={run}", "data.num_workers=1",
         "optim.epochs=100000", "run.log_every=1", "run.threads=1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        env={**os.environ, "PYTHONPATH": str(REPO / "src")},
    )  # fmt: skip
    try:
        wait_for_steps(proc, run, 2, timeout=240)
        os.killpg(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, err[-2000:]
    step = load_pretrain_checkpoint(run / "checkpoints" / "last.pt")["step"]
    assert steps_logged(run)[-1] == step >= 2
    assert f"stopped by SIGTERM after step {step} of" in err
    assert "DataLoader worker" not in err  # the worker was not killed under the step
