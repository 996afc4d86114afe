"""One training process per run folder: an exclusive lock on `<run>/.lock` while it trains.

Two runs started into the same folder would interleave their metrics and overwrite each other's
checkpoints; the second one is refused instead, with the first one's process id. The lock is an
advisory `flock`, which the system drops when the holding process ends however it ends, so a
killed run never leaves a stale lock behind (no lock on systems without `fcntl`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from crobo.errors import CroboError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

LOCK_NAME = ".lock"


class RunFolderBusy(CroboError):
    """Another process is training into this run folder."""


@contextlib.contextmanager
def hold_run_folder(out: str | Path) -> Iterator[Path]:
    """Creates `out` if needed and holds its lock for the body; raises RunFolderBusy when another
    process holds it."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    if fcntl is None:  # pragma: no cover
        yield path
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise RunFolderBusy(
                f"run folder {out} is in use by another training process (pid {holder}); wait "
                "for it to finish or choose another run.out_dir"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # closing the descriptor releases the lock
