"""The benchmarks run (small sizes) on a CPU, so they are not broken when a GPU machine is lent."""

import subprocess
import sys

import pytest
from conftest import REPO


def test_gpu_pretrain_benchmark_runs_small_on_cpu(video_folder):
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "gpu_pretrain.py"),
            "--device",
            "cpu",
            "--presets",
            "tiny_test",
            "--batches",
            "2",
            "--steps",
            "1",
            "--no-compile",
            "--videos",
            str(video_folder),
            "--workers",
            "1",
            "--loader-batches",
            "2",
            "--matmul-size",  # 24 bf16 products at 1024^3 took ~50 s of this test on an AVX2 CPU
            "256",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        # one thread: two spinning OpenMP threads on a busy 2-core machine take minutes
        env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr
    assert "bf16 matmul 256^3" in proc.stdout
    assert "data.crops device, tiny_test:" in proc.stdout  # the device-crop timing line
    rows = [line.split("|")[1:-1] for line in proc.stdout.splitlines() if "| tiny_test |" in line]
    step, loader = (
        (r for r in rows if r[2].strip() == "no"),
        (r for r in rows if r[2].strip() == "1"),
    )
    preset, batch, comp, pairs_s, gflop, share, peak, compile_s = next(step)
    assert float(pairs_s) > 0 and all(float(g) > 0 for g in gflop.split("/"))
    preset, videos, workers, rate, per_worker, consumes, needed = next(loader)
    assert float(per_worker) == float(rate) > 0 and int(needed) >= 1


def test_pretrain_step_benchmark_prints_shares():
    """pretrain_step.py (issue 15's benchmark) on the tiny preset: a row per precision with both
    FLOP counts and both shares, and the matmul rate measured after each measurement."""
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "pretrain_step.py"), "--preset", "tiny_test",
         "--batch", "2", "--steps", "1", "--precisions", "fp32", "--threads", "1"],
        capture_output=True, text=True, timeout=300,
        env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rates = {ln.split()[2].rstrip(":"): ln for ln in proc.stdout.splitlines() if "GFLOP/s" in ln}
    # only the precision measured (bf16's matmul takes minutes on a CPU without native bf16)
    assert set(rates) == {"fp32"} and "median" in rates["fp32"]
    (row,) = [ln.split() for ln in proc.stdout.splitlines() if ln.startswith("fp32 ")]
    pairs_s, counted, analytic = float(row[1]), float(row[2]), float(row[4])
    shares = [float(row[5].rstrip("%")), float(row[7].rstrip("%"))]
    assert pairs_s > 0 and counted > 0 and analytic > 0 and all(0 < x < 100 for x in shares)


@pytest.mark.slow  # ~80 s on 2 cores; the kitchen BC path runs in tests/evaluation/bc
def test_bc_kitchen_benchmark_runs_small(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "bc_kitchen.py"),
            "--size",
            "32",
            "--demos",
            "2",
            "--rollouts",
            "1",
            "--workers",
            "0",
            "--render-frames",
            "10",
            "--work",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl"},
    )
    assert proc.returncode == 0, proc.stderr
    assert "frames/s" in proc.stdout and "2 kept" in proc.stdout
    for row in ("scripted expert", "BC from ground-truth state", "BC from random:tiny"):
        assert row in proc.stdout


def test_gpu_memory_estimate_counts_saved_tensors():
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "gpu_memory_estimate.py"),
            "--config",
            "tiny_test",
            "--sizes",
            "tiny",
            "--batches",
            "1",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr
    row = next(line for line in proc.stdout.splitlines() if line.startswith("ViT-T/16"))
    params, fixed, const, per_sample, fits, use = row.split()[1:]
    assert float(per_sample) > 0 and int(fits) >= int(use) > 0


def test_probe_features_benchmark_runs_small(tmp_path):
    sys.path.insert(0, str(REPO / "tests" / "evaluation"))
    from clevr_writer import write_clevr_set

    data = write_clevr_set(tmp_path / "clevr", videos=6, frames=8, size=32, test=2)
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "probe_features.py"), "--data", str(data),
         "--videos", "4", "--rounds", "1", "--encoders", "1", "--spec", "random:tiny/8@32",
         "--threads", "1"],
        capture_output=True, text=True, timeout=300,
        env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for row in ("per video (batch 4)", "gathered (batch 64)", "gathered / per video"):
        assert row in proc.stdout
