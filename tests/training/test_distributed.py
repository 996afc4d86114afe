"""torchrun with gloo on CPU: the same parameters at any world size, and resumes across sizes."""

import os
import subprocess
import sys

import torch
from conftest import REPO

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
