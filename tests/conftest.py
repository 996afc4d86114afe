import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
REPO = Path(__file__).resolve().parents[1]


def run_cli(
    *args: str, cwd: Path | None = None, timeout: float = 600, check: bool = True
) -> subprocess.CompletedProcess:
    """Run `python -m crobo ARGS` with this checkout's src first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MUJOCO_GL", "egl")
    proc = subprocess.run(
        [sys.executable, "-m", "crobo", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"crobo {' '.join(map(str, args))} exited {proc.returncode}\n"
            f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
        )
    return proc


def run_cli_here(*args: str, cwd: Path | None = None, check: bool = True):
    """`crobo ARGS` in this process, stdout and stderr captured, as a CompletedProcess: for
    commands refused before they do any work (each subprocess pays ~3-5 s of interpreter and
    torch start-up on 2 cores). `run_cli` stays the choice where the process itself matters
    (kills, environment, torchrun)."""
    import contextlib
    import io

    import torch

    from crobo.cli import main

    out, err = io.StringIO(), io.StringIO()
    threads, here = torch.get_num_threads(), Path.cwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as stop:  # argparse's usage errors
                code = stop.code if isinstance(stop.code, int) else 1
    finally:
        os.chdir(here)
        torch.set_num_threads(threads)
    argv = ["crobo", *map(str, args)]
    proc = subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())
    if check and code != 0:
        raise AssertionError(f"crobo {' '.join(map(str, args))} exited {code}\n{err.getvalue()}")
    return proc


def load_script(name: str):
    """Import scripts/<name>.py as a module (the scripts folder is not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def wait_for_steps(proc: subprocess.Popen, run_dir: Path, steps: int, timeout: float) -> None:
    """Wait until a background `crobo pretrain` has logged `steps` steps to its metrics.jsonl;
    fail with its stderr if it exits first, or when `timeout` seconds pass."""
    metrics, deadline = run_dir / "metrics.jsonl", time.monotonic() + timeout
    while not (metrics.exists() and metrics.read_text().count("\n") >= steps):
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, f"fewer than {steps} training steps in {timeout} s"
        time.sleep(0.2)


@pytest.fixture
def cli():
    return run_cli


class ArraySource:
    """An in-memory ClipSource for tests: clips of random-but-smooth frames (T, H, W, 3) uint8."""

    def __init__(
        self, clips: int = 8, frames: int = 12, height: int = 48, width: int = 64, seed: int = 0
    ):
        import numpy as np

        rng = np.random.default_rng(seed)
        base = rng.integers(0, 256, (clips, 1, height // 8, width // 8, 3)).astype(np.float32)
        drift = np.linspace(0, 40, frames, dtype=np.float32)[None, :, None, None, None]
        small = np.clip(base + drift, 0, 255).astype(np.uint8)  # (C, T, h, w, 3)
        self.clips = small.repeat(8, axis=2).repeat(8, axis=3)  # (C, T, H, W, 3)

    def __len__(self) -> int:
        return len(self.clips)

    def describe(self, index: int) -> str:
        return f"array clip {index}"

    def read(self, index, rng, count, gap):
        T = self.clips.shape[1]
        out = []
        for _ in range(count):
            if gap is None:
                out.append((self.clips[index, int(rng.integers(0, T))], None))
            else:
                g = int(rng.integers(gap[0], min(gap[1], T - 1) + 1))
                t = int(rng.integers(0, T - g))
                out.append((self.clips[index, t], self.clips[index, t + g]))
        return out


@pytest.fixture
def array_source():
    return ArraySource


@pytest.fixture(scope="module")
def video_folder(tmp_path_factory):
    """Eight short mp4 clips (64x48, 12 frames) in a folder, shared by a test module."""
    from data.synthetic_videos import write_video

    root = tmp_path_factory.mktemp("videos")
    for i in range(8):
        write_video(root / f"clip{i}.mp4", frames=12, size=(64, 48))
    return root


# The BC tests' scripted reacher demos, recorded once per session when a test asks for them.
_RECORDED: dict[str, Path] = {}


@pytest.fixture
def reacher_demos(tmp_path_factory) -> Path:
    """3 short scripted reacher/easy demos at 32 px (30 steps each), recorded once per session."""
    if "reacher" not in _RECORDED:
        from crobo.evaluation.bc.dmc_demos import record

        out = tmp_path_factory.mktemp("demos") / "reacher_easy"
        record("reacher/easy", 3, out, size=32, max_steps=30)
        _RECORDED["reacher"] = out
    return _RECORDED["reacher"]
