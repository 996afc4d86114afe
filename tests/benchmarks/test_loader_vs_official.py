"""benchmarks/loader_vs_official.py (issue 31) runs at its --quick size and prints every row: the
official loader's recipe (when decord imports), crobo's mp4 path, the shards with each crop
placement, the disk and preparation costs, and the cores per encoder size."""

import subprocess
import sys

from conftest import REPO


def test_loader_vs_official_quick_prints_its_rows():
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "loader_vs_official.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr
    rows = {}
    for line in proc.stdout.splitlines():
        cells = [c.strip() for c in line.split("|")[1:-1]]
        if len(cells) == 5 and cells[2].replace(".", "").isdigit():
            rows[cells[0], cells[1]] = float(cells[2])
    try:
        import decord  # noqa: F401

        official = [("official (decord, PIL, float)", "long GOP")]
        assert "prepared / official on the same clips" in proc.stdout
    except ImportError:
        official = []
        assert "official rows skipped: decord does not import" in proc.stdout
    want = official + [
        ("crobo mp4", "long GOP"),
        ("crobo mp4", "keyint 16"),
        ("shards", "long GOP -> shards"),
        ("shards, torch crops", "long GOP -> shards"),
        ("shards, device crops (loader part)", "long GOP -> shards"),
    ]
    for key in want:
        assert rows.get(key, 0) > 0, (key, proc.stdout)
    assert "MB (" in proc.stdout and "core-hours" in proc.stdout
    for size in ("ViT-S/16 | 62.3", "ViT-B/16 | 147.8", "ViT-L/16 | 438.0"):
        assert size in proc.stdout
    assert "not a GPU measurement" in proc.stdout
