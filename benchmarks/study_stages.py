"""The family study's plumbing: resumable stages, each a `crobo` command run in its own process.

    progress = Progress(totals={"run": 3})
    progress.begin("run")
    res = stage(progress, "probe", out / "results.json", lambda: crobo("eval", "probe", ...),
                recipe={"config": ..., "scale": ..., "measure": [...]}, made=out)

A stage is skipped when the file its command writes is there and was made by the same recipe
(so the study can be stopped and started again), and prints a line with its time, the stages
left and an ETA. Its recipe is kept beside its output (`<output>.recipe.json`); output made by
another recipe is moved aside, not deleted, and the stage runs again, saying what changed.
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


def stage(
    progress: Progress, name: str, done_file: Path, work, recipe: dict, made: Path | None = None
) -> dict:
    """Run `work()` unless `done_file` exists and was made by `recipe`; either way return the
    JSON `done_file` holds.

    `made` is what the stage writes (its output folder; default `done_file`), `recipe` the
    JSON-able parts its output depends on. The recipe is written beside `made` before the work
    starts, so a stage stopped part-way is known to be of its recipe (a pre-training resumes
    from its checkpoint only then). Output made by another recipe, or with none recorded, is
    moved aside (`<made>.stale-<its key>`, with `done_file` where that lies outside `made`) and
    the stage runs again; a line says what changed."""
    made = made or done_file
    record = recipe_file(made)
    key = recipe_key(**recipe)
    old = json.loads(record.read_text()) if record.exists() else None
    if old is not None and old.get("key") == key:
        if done_file.exists():
            progress.stage(name, None)
            return json.loads(done_file.read_text())
    else:  # a new stage, or output of another recipe: keep that output, out of the way
        stale = [p for p in (made, done_file) if p.exists()]
        if stale:
            tag = old["key"] if old else "unrecorded"
            moved = [move_aside(p, tag) for p in stale if p.exists()]  # done_file may move in made
            if old is not None:  # the stale output keeps its recipe beside it
                record.rename(recipe_file(moved[0]))
            print(f"{name}: {why_stale(old, recipe)}; moved aside to "
                  f"{', '.join(map(str, moved))}; running it again", flush=True)  # fmt: skip
        from crobo.evaluation.common import write_json

        write_json(record, {"key": key, "recipe": recipe})
    start = time.perf_counter()
    work()
    if not done_file.exists():
        raise RuntimeError(f"stage {name} finished without writing {done_file}")
    progress.stage(name, time.perf_counter() - start)
    return json.loads(done_file.read_text())


def recipe_file(made: Path) -> Path:
    """Where the recipe of a stage's output `made` (a folder or a file) is kept: beside it."""
    return made.with_name(made.name + ".recipe.json")


def move_aside(path: Path, tag: str) -> Path:
    """Rename `path` to `<path>.stale-<tag>` (then -2, -3, ... if taken); return the new path."""
    dest, n = path.with_name(f"{path.name}.stale-{tag}"), 1
    while dest.exists():
        n += 1
        dest = path.with_name(f"{path.name}.stale-{tag}-{n}")
    return path.rename(dest)


def why_stale(old: dict | None, recipe: dict, shown: int = 4) -> str:
    """What differs between the recipe an output was made by and `recipe`, as dotted keys."""
    if old is None:
        return "no recipe is recorded beside its output (made before recipes were kept)"
    was, now = _leaves(old.get("recipe", {})), _leaves(recipe)
    changed = [k for k in sorted(set(was) | set(now)) if was.get(k, "-") != now.get(k, "-")]
    parts = [f"{k} {was.get(k, '-')} -> {now.get(k, '-')}" for k in changed[:shown]]
    more = f" and {len(changed) - shown} more" if len(changed) > shown else ""
    return f"made by another recipe ({'; '.join(parts)}{more})"


def recipe_change(entry: dict, recipe: dict | None) -> str:
    """What differs between the recipe a ledger entry keeps and `recipe`: changed settings, and
    settings the entry's recipe lacks (new since it was measured)."""
    if not entry.get("recipe") or recipe is None:
        return "the entry keeps no recipe to compare"
    was, now = _leaves(entry["recipe"]), _leaves(recipe)
    changed = [f"{k} {was[k]} -> {now.get(k, '-')}" for k in was if now.get(k) != was[k]]
    new = [f"{k} = {now[k]}" for k in now if k not in was]
    parts = ([f"changed: {'; '.join(changed[:4])}"] if changed else []) + (
        [f"new settings: {'; '.join(new[:4])}"] if new else []
    )
    return ", ".join(parts) or "the same recipe under another hash"


def _leaves(parts: dict, prefix: str = "") -> dict[str, str]:
    """{"config.model.mask_count": "masked_floor", ...}: a nested recipe's values by dotted key,
    as JSON text (so a tuple and the list it was stored as compare equal)."""
    out: dict[str, str] = {}
    for k, v in parts.items():
        if isinstance(v, dict):
            out.update(_leaves(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = json.dumps(v, default=list)
    return out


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
    """Finished measurements kept as one small JSON file each (`<name>.json`: recipe key,
    figures, and the recipe itself), so the study can go on from another machine: keep the
    folder (it lives beside the results, in the repo), and an entry found there under the same
    recipe key is not measured again. The work folder (videos, checkpoints) is then only needed
    for what is still to do.

    An entry measured under another key is refused, not overwritten, with what differs: delete
    it to measure it again. Where the only difference is settings that did not exist when it
    was measured (a config field added since), `rekey` takes them as what it measured, once a
    person has checked that they are (pinning the as-measured value in study_plan.AS_MEASURED
    where a new default differs from what ran)."""

    def __init__(self, folder: Path):
        self.folder = folder

    def _read(self, name: str) -> dict | None:
        path = self.folder / f"{name}.json"
        if not path.exists():
            return None
        try:
            entry = json.loads(path.read_text())
        except ValueError as e:
            raise SystemExit(
                f"family study: ledger entry {path} is unreadable ({e}); fix or delete it"
            ) from e
        if not isinstance(entry, dict) or not {"key", "metrics"} <= set(entry):
            raise SystemExit(
                f"family study: ledger entry {path} is unreadable (no key and metrics); fix or "
                "delete it"
            )
        return entry

    def get(self, name: str, key: str, recipe: dict | None = None) -> dict | None:
        """The figures of entry `name` if it was measured under `key` (None if there is none);
        `recipe` (what `key` hashes) names what differs when it was not."""
        entry = self._read(name)
        if entry is None:
            return None
        if entry["key"] != key:
            raise SystemExit(
                f"family study: ledger entry {self.folder / name}.json was measured under recipe "
                f"key {entry['key']}, this study's is {key} ({recipe_change(entry, recipe)}); "
                "delete the entry to measure it again, or, where only settings new since it was "
                "measured differ and they describe what it measured, re-key it: "
                "benchmarks/family_study.py --rekey"
            )
        return entry["metrics"]

    def put(
        self, name: str, key: str, metrics: dict, seconds: float, recipe: dict | None = None
    ) -> None:
        from crobo.evaluation.common import write_json

        entry = {"key": key, "seconds": seconds, "machine": machine(), "metrics": metrics}
        write_json(self.folder / f"{name}.json", {**entry, "recipe": recipe})

    def rekey(self, name: str, recipe: dict) -> list[str] | None:
        """Re-key entry `name` to `recipe` where the recipe it keeps differs only by settings it
        lacks (new since); return those settings, or None when it already has this key. A
        changed or removed setting, or an entry without a recipe, is refused: such an entry
        needs measuring again."""
        from crobo.evaluation.common import write_json

        entry, key = self._read(name), recipe_key(**recipe)
        if entry is None or entry["key"] == key:
            return None
        was, now = _leaves(entry.get("recipe") or {}), _leaves(recipe)
        changed = [k for k in was if now.get(k) != was[k]]
        if not was or changed:
            raise SystemExit(
                f"family study: ledger entry {self.folder / name}.json cannot be re-keyed "
                f"({recipe_change(entry, recipe)}): delete it to measure it again"
            )
        new = [f"{k} = {now[k]}" for k in now if k not in was]
        legacy = entry.get("legacy_key", entry["key"])
        rest = {k: v for k, v in entry.items() if k not in ("key", "legacy_key", "recipe")}
        write_json(
            self.folder / f"{name}.json",
            {"key": key, "legacy_key": legacy, **rest, "recipe": recipe},
        )
        return new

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
