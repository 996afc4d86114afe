"""Stop a run on a signal without losing its steps: finish the step, checkpoint it, exit.

Schedulers ask before they kill: SLURM sends SIGTERM (or the signal `--signal` names, often
SIGUSR1) and SIGKILL after a grace period, torchrun passes SIGTERM on to its workers, Ctrl-C is
SIGINT. Without this a stopped run loses every step since its last `run.ckpt_every` checkpoint.
With it, from the first step on, the step in flight is finished, written to `last.pt` and the
process exits with 128 + the signal's number (143 for SIGTERM), so `crobo pretrain --resume`
continues exactly there. A second Ctrl-C stops at once, as before. Loader workers ignore these
signals: a scheduler signals the whole process group, and a worker that died of it would take
the step in flight with it; the workers still go when the run ends, however it ends.
"""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType

STOP_SIGNALS = tuple(  # Windows has no SIGUSR1
    getattr(signal, name) for name in ("SIGTERM", "SIGUSR1", "SIGINT") if hasattr(signal, name)
)


class StopRequest:
    """Once armed (in the main thread) and until the context exits, the stop signals set `signum`
    instead of killing.

    The loop arms it just before its first step: while the data are listed and the model built
    there is nothing to save, and the signals keep their usual effect. It reads `requested` once
    a step; in DDP the flag rides the loss's all-reduce, so every rank stops after the same step
    whichever rank was signalled."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else "a signal to another rank"

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if signum == signal.SIGINT and self.signum == signal.SIGINT:
            raise KeyboardInterrupt  # the second Ctrl-C: stop now, the step in flight is lost
        if self.signum is None:
            self.signum = signum
            sys.stderr.write(
                f"{signal.Signals(signum).name}: stopping after this step, which is "
                "checkpointed first (Ctrl-C again to stop at once)\n"
            )

    def __enter__(self) -> StopRequest:
        return self

    def arm(self) -> None:
        if threading.current_thread() is threading.main_thread() and not self._previous:
            for sig in STOP_SIGNALS:  # only the main thread may set handlers
                self._previous[sig] = signal.signal(sig, self._handle)

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]
        self._previous.clear()


def ignore_stop_signals(worker_id: int) -> None:
    """A DataLoader worker_init_fn: the run's main process decides when to stop."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
