"""The benchmarks run (small sizes) on a CPU, so they are not broken when a GPU machine is lent."""

import subprocess
import sys

from conftest import REPO


def test_gpu_pretrain_benchmark_runs_small_on_cpu():
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "gpu_pretrain.py"), "--device", "cpu", "--sizes", "tiny",
         "--batches", "2", "--steps", "1"],
        capture_output=True, text=True, timeout=300, env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr
    assert "bf16 matmul" in proc.stdout and "ViT-T/16" in proc.stdout
