"""Run-folder logging on rank 0: progress lines, metrics.jsonl and TensorBoard events."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path


def format_duration(seconds: float) -> str:
    seconds = int(max(0, seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def truncate_metrics(path: Path, step: int) -> None:
    """Drop the lines of metrics.jsonl past `step` (rewritten atomically; a torn last line from a
    kill is dropped too)."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict) and record.get("step", step + 1) <= step:
            kept.append(line)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("".join(f"{line}\n" for line in kept))
    os.replace(tmp, path)


class RunLog:
    """Writes one progress line per interval (loss, lr, pairs/s, ETA) and every metric to disk."""

    def __init__(
        self,
        out_dir: Path,
        total_steps: int,
        enabled: bool,
        tensorboard: bool = True,
        start_step: int = 0,
    ):
        """`start_step`: the step training (re)starts from; metrics.jsonl keeps only the lines up
        to it, so steps replayed after a resume appear once."""
        self.enabled = enabled
        self.total = total_steps
        self._writer = None
        self._jsonl = None
        if not enabled:
            return
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / "metrics.jsonl"
        truncate_metrics(path, start_step)
        self._jsonl = open(path, "a", buffering=1)
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(out_dir / "tb"))
        self._t0 = time.perf_counter()
        self._last_t = self._t0
        self._last_step: int | None = None

    def info(self, text: str) -> None:
        if self.enabled:
            print(text, file=sys.stderr, flush=True)

    def step(
        self, step: int, metrics: dict[str, float], pairs_per_step: int, print_line: bool
    ) -> None:
        """`step` = optimiser steps completed. Metrics go to disk every call; the line when
        asked."""
        if not self.enabled:
            return
        now = time.perf_counter()
        record = {"step": step, **metrics, "time": round(now - self._t0, 3)}
        self._jsonl.write(json.dumps(record) + "\n")
        if self._writer is not None:
            for k, v in metrics.items():
                self._writer.add_scalar(f"train/{k}", v, step)
        if self._last_step is None:  # rates count from the first finished step (start-up excluded)
            self._last_step, self._last_t = step, now
            if print_line:
                print(
                    f"step {step}/{self.total} | loss {metrics['loss']:.4f} | lr "
                    f"{metrics['lr']:.3e}",
                    file=sys.stderr,
                    flush=True,
                )
            return
        if not print_line:
            return
        done = step - self._last_step
        dt = now - self._last_t
        rate = done * pairs_per_step / dt if dt > 0 else float("nan")
        eta = (self.total - step) * dt / done if done > 0 else 0.0
        extras = "".join(f" | {k} {v:.4g}" for k, v in metrics.items() if k not in ("loss", "lr"))
        print(
            f"step {step}/{self.total} ({100 * step / self.total:.0f}%) | loss "
            f"{metrics['loss']:.4f} | "
            f"lr {metrics['lr']:.3e} | {rate:.1f} pairs/s | ETA {format_duration(eta)}{extras}",
            file=sys.stderr,
            flush=True,
        )
        self._last_step, self._last_t = step, now

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self._jsonl is not None:
            self._jsonl.close()
