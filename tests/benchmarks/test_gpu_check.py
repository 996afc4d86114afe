"""benchmarks/gpu_check.sh on a CPU: the smoke mode runs every part's code path, the budget
stops a part at its share, and without --smoke a CPU-only machine gets one line, not a run."""

import json
import os
import subprocess
import sys

import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import gpu_check  # noqa: E402


def run_check(*args: str, tmp_path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {
        "PATH": os.environ["PATH"],
        "HOME": os.environ.get("HOME", "/root"),
        "PYTHON": sys.executable,
        # one thread: two spinning OpenMP threads on a busy 2-core machine take minutes
        "OMP_NUM_THREADS": "1",
    }
    return subprocess.run(
        ["bash", str(REPO / "benchmarks" / "gpu_check.sh"), *args, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=tmp_path,
    )


def test_gpu_shares_fit_six_minutes():
    assert sum(gpu_check.GPU_SHARES.values()) <= 360
    assert list(gpu_check.GPU_SHARES) == ["env", "correctness", "steps", "pipeline", "torchrun"]


def test_smoke_runs_every_part_within_its_share(tmp_path):
    proc = run_check("--smoke", tmp_path=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    last = proc.stdout.strip().splitlines()[-1]
    assert last == str((tmp_path / "gpu_check.md").resolve())
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert report["smoke"] is True
    for name, part in report["parts"].items():
        assert part["status"] == "ok", (name, part["status"])
        assert part["seconds"] <= part["share_s"] + gpu_check.KILL_GRACE_S, (name, part)
    parts = {k: v["result"] for k, v in report["parts"].items()}
    assert parts["env"]["matmul"]["best"] > 0
    runs = {r["precision"]: r for r in parts["correctness"]["runs"]}
    assert runs["fp32"]["ok"] and runs["fp32"]["loss_rel"] == 0  # the CPU against itself
    assert runs["bf16"]["ok"] and 0 < runs["bf16"]["grad_rel_l2"] < 0.1
    assert parts["correctness"]["crops"]["ok"]
    rows = parts["steps"]["rows"]
    assert len(rows) == 1 and rows[0]["precision"] in ("fp32", "bf16")  # fp16 is CUDA's
    assert all(r["pairs_s"] > 0 and r["model_tflops"] > 0 for r in rows)
    assert rows[0]["estimate_gib"] > 0 and parts["steps"]["largest_fit"]["pairs"] == 8
    run = parts["pipeline"]["result"]
    assert run["exit_code"] == 143 and run["checkpoint"]  # stopped by SIGTERM, checkpointed
    assert run["steps_timed"] >= 1 and run["pairs_s"] > 0 and run["loader_cpu_cores"] >= 0
    ddp = parts["torchrun"]["result"]
    assert ddp["backend"] == "gloo" and ddp["ok"] and parts["torchrun"]["against_part2"]["ok"]
    md = (tmp_path / "gpu_check.md").read_text()
    for heading in ("## 1. Environment", "## 2. Correctness", "## 3. Bare", "## 4. The real",
                    "## 5. torchrun"):  # fmt: skip
        assert heading in md


def test_a_part_past_its_share_is_stopped_and_the_rest_go_on(tmp_path):
    # the steps part needs several seconds for its imports and model builds alone
    proc = run_check("--smoke", "--parts", "steps", "torchrun", "--share", "steps=1",
                     tmp_path=tmp_path)  # fmt: skip
    assert proc.returncode == 1  # not every part ran to its end
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    steps, after = report["parts"]["steps"], report["parts"]["torchrun"]
    assert steps["status"].startswith("stopped at its share (1 s)")
    assert steps["seconds"] <= 1 + gpu_check.KILL_GRACE_S + 2
    assert after["status"] == "ok" and after["result"]["result"]["ok"]
    assert report["parts"]["pipeline"]["status"] == "not run (--parts)"
    assert "steps | stopped at its share" in (tmp_path / "gpu_check.md").read_text()


@pytest.mark.skipif(
    subprocess.run(
        [sys.executable, "-c", "import torch; assert not torch.cuda.is_available()"]
    ).returncode,
    reason="a CUDA device is visible",
)
def test_without_a_gpu_it_says_so_in_one_line(tmp_path):
    proc = run_check(tmp_path=tmp_path, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no CUDA device is visible" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "gpu_check.json").exists()


def test_a_wrong_share_names_the_parts(tmp_path):
    proc = run_check("--smoke", "--share", "stpes=3", tmp_path=tmp_path, timeout=60)
    assert proc.returncode == 2 and "PART one of env, correctness" in proc.stderr
