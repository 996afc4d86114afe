"""Running one stage of the agreement harness: a command whose output is logged to a file, read
as it comes for a progress line with an ETA, and a stage's wall time kept beside its output.

A stage is done when the file its tool writes last exists (a demo folder's index with enough
episodes, an export's meta/info.json (the export is renamed into place), lerobot-train's
checkpoints/last link, lerobot-eval's eval_info.json), so a killed run resumes at the first
stage without one and redoes that stage from the start.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from crobo.errors import CroboError

# tqdm's "12/50 [" (crobo demos, lerobot-eval's bars): done / total
TQDM = re.compile(r"(\d+)/(\d+) \[")


class StageFailed(CroboError):
    """A stage's command exited non-zero; its log holds the whole output."""


def clock(seconds: float) -> str:
    seconds = int(seconds)
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


class Progress:
    """A line `[stage] 12/50 (24%) 1m03s, ETA 3m20s` at most every `every` seconds."""

    def __init__(self, stage: str, every: float = 15.0) -> None:
        self.stage, self.every = stage, every
        self.start = time.perf_counter()
        self.shown = -every

    def update(self, done: float, total: float, force: bool = False) -> None:
        now = time.perf_counter() - self.start
        if total <= 0 or (not force and now - self.shown < self.every):
            return
        self.shown = now
        eta = f", ETA {clock(now / done * (total - done))}" if done > 0 else ""
        print(
            f"[{self.stage}] {done:g}/{total:g} ({100 * done / total:.0f}%) {clock(now)}{eta}",
            flush=True,
        )


def timing_file(output: Path) -> Path:
    return output.with_name(output.name + ".time.json")


def read_seconds(output: Path) -> float | None:
    """The wall time recorded when the stage made `output`; None if it was made otherwise."""
    path = timing_file(output)
    return json.loads(path.read_text())["seconds"] if path.is_file() else None


def write_seconds(output: Path, seconds: float, command: list[str]) -> None:
    timing_file(output).write_text(json.dumps({"seconds": seconds, "command": command}) + "\n")


def run_logged(
    stage: str,
    cmd: list[str],
    log: Path,
    env: dict,
    progress: Callable[[str], tuple[float, float] | None],
) -> None:
    """Run `cmd`, its stdout and stderr into `log`; each line (tqdm's carriage returns split
    lines too) goes through `progress`, whose (done, total) feeds the progress line."""
    log.parent.mkdir(parents=True, exist_ok=True)
    shown = Progress(stage)
    print(f"[{stage}] {' '.join(cmd[:2])} ... (log: {log})", flush=True)
    with log.open("wb") as sink:
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        pending = b""
        while chunk := os.read(proc.stdout.fileno(), 65536):
            sink.write(chunk)
            sink.flush()
            *lines, pending = re.split(rb"[\r\n]", pending + chunk)
            for line in lines:
                got = progress(line.decode(errors="replace"))
                if got is not None:
                    shown.update(*got)
        rc = proc.wait()
    if rc != 0:
        tail = log.read_text(errors="replace").strip().splitlines()[-15:]
        sys.stderr.write("\n".join(tail) + "\n")
        raise StageFailed(f"{stage} failed (exit {rc}): {' '.join(cmd)}; its output is in {log}")


def tqdm_progress(line: str) -> tuple[float, float] | None:
    found = TQDM.findall(line)
    return (float(found[-1][0]), float(found[-1][1])) if found else None
