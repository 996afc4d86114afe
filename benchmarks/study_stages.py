"""The family study's plumbing: resumable stages, each a `crobo` command run in its own process.

    progress = Progress(totals={"run": 3})
    progress.begin("run")
    res = stage(progress, "probe", out / "results.json", lambda: crobo("eval", "probe", ...))

A stage is skipped when the file its command writes is there (so the study can be stopped and
started again) and prints a line with its time, the stages left and an ETA.
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Progress:
    """A line per finished stage: what, how long, how many left, and an ETA.

    Stages come in kinds (`totals`: how many of each; `begin(kind)` says which kind the next
    stages are) whose lengths differ by 10x (rendering 3,000 videos, a pre-training, a 20 s
    probe), so the ETA sums, per kind, the stages left times that kind's mean seconds a stage.
    A kind's `prior` (seconds a stage, and how many stages it stands for: the ledger's runs from
    earlier runs of the command) counts as that many stages measured, so a run's first stage, its
    15-minute pre-training, does not make each of its 5 short stages look 15 minutes long; a kind
    with neither takes the mean of every stage measured."""

    totals: dict[str, int]
    prior: dict[str, tuple[float, int]] = field(default_factory=dict)
    kind: str = ""
    done: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, list[float]] = field(default_factory=dict)
    start: float = field(default_factory=time.perf_counter)

    def begin(self, kind: str) -> None:
        if kind not in self.totals:
            raise ValueError(f"stage kind {kind!r} is not one of {sorted(self.totals)}")
        self.kind = kind

    def per_stage(self, kind: str) -> float:
        """Expected seconds of one more stage of `kind`."""
        own = self.seconds.get(kind, [])
        seconds, stages = self.prior.get(kind, (0.0, 0))
        if own or stages:
            return (sum(own) + seconds * stages) / (len(own) + stages)
        every = [x for xs in self.seconds.values() for x in xs]
        return sum(every) / len(every) if every else 0.0

    def eta(self) -> float:
        return sum(
            max(0, n - self.done.get(k, 0)) * self.per_stage(k) for k, n in self.totals.items()
        )

    def stage(self, name: str, seconds: float | None, count: int = 1) -> None:
        kind = self.kind or next(iter(self.totals))
        self.done[kind] = self.done.get(kind, 0) + count
        if seconds is not None:
            self.seconds.setdefault(kind, []).append(seconds)
        took = "reused" if seconds is None else f"{seconds / 60:.1f} min"
        done, total = sum(self.done.values()), sum(self.totals.values())
        print(
            f"[study {done}/{total}] {name}: {took} | elapsed "
            f"{(time.perf_counter() - self.start) / 3600:.2f} h | ETA {self.eta() / 3600:.2f} h",
            flush=True,
        )

    def ledger(self, name: str, stages: int) -> None:
        """`stages` stages of `name` taken from the ledger (measured in an earlier study run)."""
        self.stage(f"{name} (from the ledger, {stages} stages)", None, count=stages)


def stage(progress: Progress, name: str, done_file: Path, work) -> dict:
    """Run `work()` unless `done_file` exists; either way return the JSON it holds."""
    if done_file.exists():
        progress.stage(name, None)
    else:
        start = time.perf_counter()
        work()
        if not done_file.exists():
            raise RuntimeError(f"stage {name} finished without writing {done_file}")
        progress.stage(name, time.perf_counter() - start)
    return json.loads(done_file.read_text())


VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".webm", ".mov")


def shown(argv: list[str], keep: int = 3) -> str:
    """The command line as printed: a run of more than `keep` video paths is cut to its first
    `keep` and a count (the context-gain stage names 128 test videos)."""
    out: list[str] = []
    videos: list[str] = []
    for arg in [*argv, ""]:
        if arg.endswith(VIDEO_SUFFIXES):
            videos.append(arg)
            continue
        out += videos[:keep] + ([f"... ({len(videos) - keep} more)"] if len(videos) > keep else [])
        videos = []
        out += [arg] if arg else []
    return " ".join(out)


def children_cpu_seconds() -> float:
    """User + system CPU seconds of every finished child process (and theirs) so far."""
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def crobo(*argv: str) -> None:
    """Run one `crobo` command in a fresh interpreter; a non-zero exit stops the study with the
    command named. Not in this process: the study's first hang (a pre-training's forked loader
    worker on a lock copied mid-use after a BC stage's EGL renderer; the loader now spawns its
    workers) showed how much state a stage leaves behind, and a fresh interpreter per stage
    leaves none."""
    argv = [str(a) for a in argv]
    print("$ crobo " + shown(argv), flush=True)
    code = subprocess.run([sys.executable, "-m", "crobo", *argv]).returncode
    if code:
        raise SystemExit(f"family study: `crobo {shown(argv)}` exited with {code}")


@dataclass(frozen=True)
class Paths:
    work: Path

    @property
    def pre(self) -> Path:  # pre-training videos (seed 0)
        return self.work / "data" / "pre"

    @property
    def probe(self) -> Path:  # the probe set (seed 11): train/test split by video
        return self.work / "data" / "probe"

    @property
    def curve(self) -> Path:  # held-out videos for curvature (seed 13)
        return self.work / "data" / "curve"

    @property
    def demos(self) -> Path:
        return self.work / "demos"

    def run(self, name: str) -> Path:
        return self.work / "runs" / name


class Ledger:
    """Finished measurements kept as one small JSON file each (`<name>.json`: recipe key and
    figures), so the study can go on from another machine: keep the folder (it lives beside the
    results, in the repo), and an entry found there under the same recipe key is not measured
    again. The work folder (videos, checkpoints) is then only needed for what is still to do.

    An entry measured under another key (the recipe or the scale changed) is refused, not
    overwritten: delete it to measure it again."""

    def __init__(self, folder: Path):
        self.folder = folder

    def get(self, name: str, key: str) -> dict | None:
        path = self.folder / f"{name}.json"
        if not path.exists():
            return None
        try:
            entry = json.loads(path.read_text())
            got = entry["key"], entry["metrics"]
        except (ValueError, KeyError, TypeError) as e:
            raise SystemExit(
                f"family study: ledger entry {path} is unreadable ({e}); fix or delete it"
            ) from e
        if got[0] != key:
            raise SystemExit(
                f"family study: ledger entry {path} was measured under recipe key {got[0]}, "
                f"this study's is {key} (the scale or the run's preset changed); delete the "
                "entry to measure it again"
            )
        return got[1]

    def put(self, name: str, key: str, metrics: dict, seconds: float) -> None:
        from crobo.evaluation.common import write_json

        entry = {"key": key, "seconds": seconds, "machine": machine(), "metrics": metrics}
        write_json(self.folder / f"{name}.json", entry)

    def _entries(self) -> dict[str, dict]:
        files = sorted(self.folder.glob("*.json")) if self.folder.is_dir() else []
        return {f.stem: json.loads(f.read_text()) for f in files}

    def names(self) -> set[str]:
        """The entries the ledger holds."""
        return set(self._entries())

    def machines(self) -> dict[str, dict]:
        """{entry name: the machine that measured it} (entries may come from several)."""
        return {name: e.get("machine", {}) for name, e in self._entries().items()}

    def seconds(self) -> float:
        """Wall time of every measurement the ledger holds, whichever machine took it."""
        return sum(e.get("seconds", 0.0) for e in self._entries().values())

    def median_seconds(self, names: set[str]) -> float | None:
        """The median wall time of the entries named `names` that the ledger holds (None if
        none): the study's prior for how long one more of them takes."""
        got = [e.get("seconds", 0.0) for n, e in self._entries().items() if n in names]
        return statistics.median(got) if got else None


def machine() -> dict:
    """What a measurement ran on: CPU model and cores, and the precision `auto` resolves to
    there (bf16 on CPUs with AMX or AVX512-BF16, fp32 on others), which a run's figures depend
    on."""
    import os
    import platform

    import torch

    from crobo.precision import resolve_precision

    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [ln.split(":", 1)[1].strip() for ln in cpuinfo.read_text().splitlines()
                 if ln.startswith("model name")]  # fmt: skip
        model = names[0] if names else model
    precision, _ = resolve_precision("auto", torch.device("cpu"))
    return {"cpu": model, "cores": os.cpu_count(), "auto_precision": precision}


def recipe_key(**parts) -> str:
    """A short hash of what a measurement depends on (JSON-able parts)."""
    import hashlib

    blob = json.dumps(parts, sort_keys=True, default=list).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
