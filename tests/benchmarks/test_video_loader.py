"""The video loader benchmark runs (tiny sizes), so it is not broken when someone needs its
figures."""

import subprocess
import sys

from conftest import REPO


def test_video_loader_benchmark_runs_small():
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "video_loader.py"),
            "--seconds",
            "0.1",
            "--rounds",
            "1",
            "--clips",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr
    for line in (
        "(a) prepared",
        "(b) download-like",
        "crobo  crop count=1",
        "crobo  later_frame count=2",
    ):
        assert line in proc.stdout
