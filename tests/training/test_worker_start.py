"""The loader's workers must not inherit the parent's locks.

The family study hung at step 0: its second pre-training ran in a process that had already run
MuJoCo's EGL renderer, and the forked loader worker waited forever on a lock some thread of the
parent had held at the fork. Reproduced here deterministically: a thread of the parent holds the
lock the clip source reads under, then the run starts one loader worker. And a spawned worker
must still go when its run is killed (a forkserver's would not).
"""

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import wait_for_steps

from crobo.config import load_config
from crobo.data.sources import DataConfig, worker_context
from crobo.errors import ConfigError

SOURCE = '''
import multiprocessing
import threading

import numpy as np

LOCK = threading.Lock()  # stands in for a native library's lock


class LockedSource:
    """Clips a loader worker reads under LOCK, as native code sharing state with the parent
    would (the main process, which holds it in another thread, reads its previews without)."""

    def __len__(self):
        return 8

    def describe(self, index):
        return f"locked clip {index}"

    def read(self, index, rng, count, gap):
        frame = np.full((48, 64, 3), 10 * index, dtype=np.uint8)
        if multiprocessing.parent_process() is not None:
            with LOCK:
                frame = frame.copy()
        return [(frame, None)] * count
'''

RUN = """
import sys
import threading

if __name__ == "__main__":  # module-level code would also run in each spawned worker
    import locked_source
    from crobo.config import load_config
    from crobo.training import loop

    held = threading.Event()

    def hold():
        with locked_source.LOCK:
            held.set()
            threading.Event().wait()

    threading.Thread(target=hold, daemon=True).start()
    held.wait()
    loop.build_source = lambda cfg: locked_source.LockedSource()
    cfg = load_config("tiny_test", [
        f"run.out_dir={sys.argv[1]}", "data.num_workers=1", f"data.worker_start={sys.argv[2]}",
        f"optim.epochs={sys.argv[3]}", "run.log_every=1",
    ])
    loop.train(cfg)
    print("trained")
"""


def start_run(tmp_path, start: str, epochs: int) -> subprocess.Popen:
    (tmp_path / "locked_source.py").write_text(textwrap.dedent(SOURCE))
    (tmp_path / "run.py").write_text(textwrap.dedent(RUN))
    return subprocess.Popen(
        [sys.executable, str(tmp_path / "run.py"), str(tmp_path / start), start, str(epochs)],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: a hung worker is killed with it
    )


def run(tmp_path, start: str, timeout: float) -> subprocess.CompletedProcess | None:
    proc = start_run(tmp_path, start, epochs=2)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_a_run_trains_while_a_parent_thread_holds_a_lock(tmp_path):
    proc = run(tmp_path, "spawn", timeout=300)
    assert proc is not None, "the spawned worker hung"
    assert proc.returncode == 0 and "trained" in proc.stdout, proc.stderr[-2000:]
    assert (tmp_path / "spawn" / "checkpoints" / "last.pt").exists()


def test_the_same_run_with_forked_workers_deadlocks(tmp_path):
    """The control: the instrument above can fail. A forked worker inherits the held lock."""
    assert run(tmp_path, "fork", timeout=20) is None


def test_worker_start_is_checked_and_defaults_to_spawn():
    assert load_config("tiny_test").data.worker_start == "spawn"
    assert worker_context(DataConfig(path="x", num_workers=0)) is None
    assert worker_context(DataConfig(path="x", num_workers=2)).get_start_method() == "spawn"
    with pytest.raises(ConfigError, match="data.worker_start 'forkserver'"):
        load_config("tiny_test", ["data.worker_start=forkserver"])


def children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc (Linux)")
def test_a_killed_run_leaves_no_loader_worker_behind(tmp_path):
    proc = start_run(tmp_path, "spawn", epochs=100_000)
    try:
        wait_for_steps(proc, tmp_path / "spawn", 2, timeout=300)
        workers = [c for c in children(proc.pid) if "spawn_main" in cmdline(c)]
        assert workers, "the run has no loader worker"
        proc.kill()  # SIGKILL: the run cannot clean up
        proc.communicate()
        deadline = time.monotonic() + 60  # torch's workers check on their parent every 5 s
        while any(Path(f"/proc/{w}").exists() and not zombie(w) for w in workers):
            assert time.monotonic() < deadline, f"loader workers {workers} outlived the run"
            time.sleep(0.5)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()


def zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")
    except FileNotFoundError:
        return True
