"""`data.source: lerobot` on a dataset that lerobot itself wrote (v3.0, AV1, several episodes in
one mp4), in the separate environment .venv-lerobot (scripts/setup_lerobot_env.sh). crobo reads
it without importing lerobot; the default run tests the same reader on datasets crobo writes in
that layout (tests/data/test_lerobot.py)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LEROBOT_PY = REPO / ".venv-lerobot" / "bin" / "python"
HELPER = Path(__file__).with_name("lerobot_synthetic.py")


@pytest.mark.slow  # ~20 s: lerobot writes the dataset (AV1 via SVT-AV1), crobo trains on it
@pytest.mark.skipif(
    not LEROBOT_PY.exists(), reason="no .venv-lerobot (scripts/setup_lerobot_env.sh)"
)
def test_pretrain_on_a_dataset_lerobot_wrote(tmp_path):
    root = tmp_path / "ds"
    made = subprocess.run(
        [str(LEROBOT_PY), str(HELPER), "write-video", "--root", str(root), "--episodes", "4",
         "--frames", "20"],
        capture_output=True, text=True, timeout=300, cwd=REPO,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr[-3000:]
    info = json.loads(made.stdout.strip().splitlines()[-1])
    assert info["version"] == "v3.0" and info["codecs"] == ["av1"] and info["episodes"] == 4
    assert len(list(root.glob("videos/*/chunk-*/file-*.mp4"))) == 1  # the episodes share a file
    run = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "crobo", "pretrain", "--config", "tiny_test",
         "data.source=lerobot", f"data.path={root}", f"run.out_dir={run}", "optim.epochs=4"],
        capture_output=True, text=True, timeout=300, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    said = proc.stdout + proc.stderr  # the run's lines are logged to stderr
    assert "crobo: 4 clips" in said and "0 draws hit a broken clip" in said
    losses = [json.loads(line)["loss"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(losses) == 2 and all(x == x for x in losses)  # two finite steps
    assert (run / "checkpoints" / "last.pt").is_file()
