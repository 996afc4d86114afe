"""The command line end to end: pretrain on real mp4 files, resume, export, load the encoder."""

import json

import numpy as np
import pytest
import torch
from conftest import run_cli


def test_help_and_unknown_command():
    out = run_cli("--help")
    assert "pretrain" in out.stdout and "eval" in out.stdout
    bad = run_cli("pretrian", check=False)
    assert bad.returncode == 2 and "Valid: pretrain" in bad.stderr


def test_config_errors_name_the_key(tmp_path, video_folder):
    bad = run_cli(
        "pretrain",
        "--config",
        "tiny_test",
        f"data.path={video_folder}",
        "optim.micro_bach=2",
        check=False,
    )
    assert bad.returncode == 1 and "unknown config key 'optim.micro_bach'" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_pretrain_resume_export_and_load(tmp_path, video_folder):
    run = tmp_path / "run"
    out = run_cli(
        "pretrain", "--config", "tiny_test", f"data.path={video_folder}", f"run.out_dir={run}"
    )
    assert "step 8/8" in out.stderr and "pairs/s" in out.stderr and "ETA" in out.stderr
    for name in ["config.yaml", "metrics.jsonl", "checkpoints/last.pt", "reconstruction.png"]:
        assert (run / name).exists(), name

    again = run_cli(
        "pretrain",
        "--config",
        "tiny_test",
        f"data.path={video_folder}",
        f"run.out_dir={run}",
        check=False,
    )
    assert again.returncode == 1 and "--resume" in again.stderr
    assert "already finished" in run_cli("pretrain", "--resume", str(run)).stdout

    exported = tmp_path / "enc.safetensors"
    info = json.loads(run_cli("export", str(run), "--out", str(exported)).stdout)
    assert info["size"] == "tiny" and info["keys"] > 100
    refuse = run_cli("export", str(run), "--out", str(exported), check=False)
    assert refuse.returncode == 1 and "--force" in refuse.stderr

    import crobo

    images = np.random.default_rng(0).integers(0, 256, (2, 240, 320, 3), dtype=np.uint8)
    feats = [
        crobo.load_encoder(spec)(images)
        for spec in (run, run / "checkpoints" / "last.pt", exported)
    ]
    assert feats[0].shape == (2, 192)
    for f in feats[1:]:
        torch.testing.assert_close(f, feats[0])


def test_a_data_error_from_a_loader_worker_is_one_line_without_its_traceback():
    """A DataLoader worker's error is re-raised in the run with the worker's traceback as its
    message (torch's ExceptionWrapper); the CLI prints the original message, on one line."""
    from torch._utils import ExceptionWrapper

    from crobo.cli import error_line
    from crobo.errors import DataError

    try:
        raise DataError("too much broken data: clips=8, bad=3;\nthe last: /data/x.mp4: truncated")
    except DataError:
        wrapped = ExceptionWrapper(where="in DataLoader worker process 0")
    with pytest.raises(DataError) as info:
        wrapped.reraise()
    assert "Original Traceback" in str(info.value) and 'File "' in str(info.value)
    line = error_line(info.value)
    assert line == "too much broken data: clips=8, bad=3; the last: /data/x.mp4: truncated"
    assert error_line(DataError("a\n  b")) == "a b"
