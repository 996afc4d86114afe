"""torchrun with gloo on CPU: the same parameters at any world size, and resumes across sizes."""

import os
import subprocess
import sys

import torch
from conftest import REPO, wait_for_steps

from crobo.runs import load_pretrain_checkpoint


def run(args, nproc):
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), OMP_NUM_THREADS="1")
    launcher = (
        [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}"]
        if nproc > 1
        else [sys.executable]
    )
    proc = subprocess.run(
        [*launcher, "-m", "crobo", "pretrain", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def model_of(run_dir, name="last.pt"):
    return load_pretrain_checkpoint(run_dir / "checkpoints" / name)


def assert_same_params(a, b):
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-5, msg=k)


def test_two_processes_match_one_and_resume_across_world_sizes(tmp_path, video_folder):
    common = [
        "--config",
        "tiny_test",
        f"data.path={video_folder}",
        "run.keep_every=4",
        "run.threads=1",
    ]
    one, two = tmp_path / "one", tmp_path / "two"
    run([*common, f"run.out_dir={one}"], 1)  # 1 process x micro 2 clips x 2 accumulation steps
    p = run([*common, f"run.out_dir={two}"], 2)  # 2 processes x micro 4 x 1
    assert "2 proc x 2 clips x 1 accum" in p.stderr
    ref, ddp = model_of(one), model_of(two)
    assert ref["step"] == ddp["step"] == 8
    assert_same_params(ref["model"], ddp["model"])
    assert not any(k.startswith("module.") for k in ddp["model"])

    resumed = tmp_path / "resumed"  # 2 -> 1 process from the step-4 checkpoint
    run(["--resume", str(two / "checkpoints" / "step_0000004.pt"), f"run.out_dir={resumed}"], 1)
    assert_same_params(ref["model"], model_of(resumed)["model"])


def test_a_signal_to_one_rank_stops_both_after_the_same_step(tmp_path, video_folder):
    """SIGTERM to rank 1 only: rank 0 learns of it through the step's all-reduce, both stop
    after the same step, and rank 0 writes that step (it would hang in the next all-reduce if
    rank 1 left alone)."""
    import json
    import signal
    from pathlib import Path

    run_dir = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
         "-m", "crobo", "pretrain", "--config", "tiny_test", f"data.path={video_folder}",
         f"run.out_dir={run_dir}", "run.threads=1", "run.log_every=1", "optim.epochs=100000"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip

    def rank_of(pid):
        try:
            env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        except OSError:
            return None
        return next((int(v[5:]) for v in env if v.startswith(b"RANK=")), None)

    try:
        wait_for_steps(proc, run_dir, 2, timeout=300)
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        (rank1,) = [int(c) for c in children if rank_of(c) == 1]
        os.kill(rank1, signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    step = model_of(run_dir)["step"]
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    logged = [json.loads(line)["step"] for line in lines]
    assert logged[-1] == step >= 2, err[-3000:]
    assert f"stopped by a signal to another rank after step {step} of" in err
