"""One training process per run folder."""

import os
import subprocess
import sys

import pytest
from conftest import run_cli_here

from crobo.training.folder_lock import RunFolderBusy, hold_run_folder


def test_a_held_folder_is_refused_and_freed_after(tmp_path):
    run = tmp_path / "run"
    with hold_run_folder(run) as lock:
        assert lock.read_text().strip() == str(os.getpid())
        with pytest.raises(RunFolderBusy, match=rf"{run} is in use .*pid {os.getpid()}"):
            with hold_run_folder(run):
                pass
    with hold_run_folder(run):  # released on exit
        pass


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    run = tmp_path / "run"
    code = (
        "import os, sys; from crobo.training.folder_lock import hold_run_folder\n"
        f"with hold_run_folder({str(run)!r}):\n    print('held', flush=True); os._exit(1)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "held" in proc.stdout and proc.returncode == 1
    with hold_run_folder(run):
        pass


def test_pretrain_into_a_busy_folder_is_refused(tmp_path):
    run = tmp_path / "run"
    with hold_run_folder(run):
        r = run_cli_here(
            "pretrain", "--config", "tiny_test", f"data.path={tmp_path / 'videos'}",
            f"run.out_dir={run}", check=False,
        )  # fmt: skip
    assert r.returncode == 1 and "is in use by another training process" in r.stderr, r.stderr
    assert sorted(p.name for p in run.iterdir()) == [".lock"]  # nothing written beside it
