"""A cached per-video index: frame count, rate, size, keyframe interval, ok or broken.

Built once in parallel (one process per core), saved as JSON (or CSV by file name) next
to the data or wherever asked (e.g. the run folder when the data is read-only), and
refreshed only for files whose size or modification time changed. Sources use it for
exact frame counts and keyframe intervals, and leave out the files it marks broken.

    crobo data index data/k400/train --workers 16
    crobo data index data/k400 --kind kinetics --annotations data/k400/train.csv --split train \
        --out runs/k400-index.json
"""

from __future__ import annotations

import contextlib
import csv
import json
import multiprocessing
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from crobo.data.video import BadClipError, VideoInfo, VideoReader
from crobo.errors import DataError

MANIFEST_NAME = "crobo-manifest.json"
FORMAT, VERSION = "crobo-manifest", 1
SAVE_EVERY_S = 60.0  # partial progress survives an interruption of a long indexing run


@dataclass
class Entry:
    """One file of the index; ``status`` is ``ok`` or ``broken`` (then ``reason`` says why)."""

    path: str  # absolute
    size: int
    mtime_ns: int
    status: str
    reason: str = ""
    error: str = ""
    frames: int = 0
    fps: float = 0.0
    duration: float = 0.0
    width: int = 0
    height: int = 0
    keyint: int = 0
    full: bool = False  # every frame was decoded (else: packets read, first and last frame decoded)

    def info(self) -> VideoInfo:
        return VideoInfo(
            frames=self.frames,
            fps=self.fps,
            duration=self.duration,
            width=self.width,
            height=self.height,
            keyint=self.keyint,
        )


def probe(path: str, full: bool = False) -> Entry:
    """Index one file: read all packets, decode the first and last frame (or all frames)."""
    try:
        stat = os.stat(path)
    except OSError as err:
        return Entry(path, 0, 0, "broken", "missing", str(err), full=full)
    entry = Entry(path, stat.st_size, stat.st_mtime_ns, "ok", full=full)
    try:
        with VideoReader(path) as video:
            info = video.info(exact=True)
            if info.frames == 0:
                raise BadClipError(path, "empty", "the video stream has no frames")
            if full:
                video.frames_at(list(range(info.frames)))
            else:
                video.frames_at([0, info.frames - 1])
    except BadClipError as err:
        entry.status, entry.reason, entry.error = "broken", err.reason, str(err)
        return entry
    for name, value in info.to_dict().items():
        setattr(entry, name, value)
    return entry


def _probe_job(job: tuple[str, bool]) -> Entry:
    return probe(*job)


def default_path(home: str | Path) -> Path:
    return Path(home) / MANIFEST_NAME


def load(path: str | Path) -> dict[str, Entry]:
    """The entries of a saved index by absolute path; {} when the file does not exist."""
    path = Path(path)
    if not path.exists():
        return {}
    names = {f.name for f in fields(Entry)}
    try:
        if path.suffix == ".csv":
            with open(path, newline="") as handle:
                rows = list(csv.DictReader(handle))
            types = {f.name: f.type for f in fields(Entry)}
            cast = {"int": int, "float": float, "bool": lambda v: v == "True", "str": str}
            rows = [{k: cast[types[k]](v) for k, v in row.items() if k in names} for row in rows]
        else:
            data = json.loads(path.read_text())
            if data.get("format") != FORMAT:
                raise DataError(
                    f"{path} is not a crobo manifest (format {data.get('format')!r}); "
                    "give another --out / data.manifest file"
                )
            rows = data["entries"]
        base = path.parent
        entries = [Entry(**{k: v for k, v in row.items() if k in names}) for row in rows]
    except (ValueError, KeyError, TypeError) as err:
        raise DataError(
            f"the manifest {path} is damaged ({err}); delete it to rebuild the index"
        ) from err
    for entry in entries:
        entry.path = os.path.abspath(base / entry.path)
    return {e.path: e for e in entries}


def save(path: str | Path, entries: dict[str, Entry]) -> None:
    """Write atomically (temp file + rename); paths under the manifest's folder are relative."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    base = os.path.abspath(path.parent)
    rows = []
    for entry in sorted(entries.values(), key=lambda e: e.path):
        row = asdict(entry)
        inside = os.path.commonpath([entry.path, base]) == base
        row["path"] = os.path.relpath(entry.path, base) if inside else entry.path
        rows.append(row)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", newline="") as handle:
        if path.suffix == ".csv":
            writer = csv.DictWriter(handle, fieldnames=[f.name for f in fields(Entry)])
            writer.writeheader()
            writer.writerows(rows)
        else:
            json.dump({"format": FORMAT, "version": VERSION, "entries": rows}, handle, indent=1)
    os.replace(tmp, path)


def _fresh(entry: Entry | None, path: str, full: bool) -> bool:
    if entry is None or (full and not entry.full):
        return False
    try:
        stat = os.stat(path)
    except OSError:
        return False
    return entry.size == stat.st_size and entry.mtime_ns == stat.st_mtime_ns


def build(
    paths: list[str],
    out: str | Path,
    workers: int | None = None,
    full: bool = False,
    progress: bool = True,
) -> dict[str, Entry]:
    """Index ``paths``, reusing entries of ``out`` whose file size and mtime are unchanged.

    Returns the entries of ``paths`` (entries of other files already in ``out`` are kept
    in the file). Runs ``workers`` processes (default: all cores) with a progress bar.
    Processes indexing into the same file (the ranks of a distributed run) take turns:
    the first builds, the others wait and reuse its entries.
    """
    paths = [os.path.abspath(p) for p in paths]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    with _locked(Path(out).with_name(f".{Path(out).name}.lock")):
        return _build_locked(paths, out, workers, full, progress)


@contextlib.contextmanager
def _locked(lock: Path):
    """An exclusive advisory lock on ``lock`` (no-op where fcntl does not exist)."""
    try:
        import fcntl
    except ImportError:  # Windows: no lock; concurrent builds only duplicate work
        yield
        return
    with open(lock, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _build_locked(
    paths: list[str], out: str | Path, workers: int | None, full: bool, progress: bool
) -> dict[str, Entry]:
    from tqdm import tqdm

    entries = load(out)
    todo = [p for p in paths if not _fresh(entries.get(p), p, full)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    if todo:
        bar = tqdm(
            total=len(todo),
            desc=f"indexing videos ({workers} proc)",
            unit="file",
            disable=not progress,
            dynamic_ncols=True,
        )
        last_save = time.monotonic()
        pool = (
            multiprocessing.get_context("spawn").Pool(workers)
            if workers > 1 and len(todo) > 4
            else None
        )
        jobs = [(p, full) for p in todo]
        results = (
            pool.imap_unordered(_probe_job, jobs, chunksize=4) if pool else map(_probe_job, jobs)
        )
        try:
            for entry in results:
                entries[entry.path] = entry
                bar.update()
                if time.monotonic() - last_save > SAVE_EVERY_S:
                    save(out, entries)
                    last_save = time.monotonic()
        finally:
            if pool:
                pool.terminate()
            bar.close()
            save(out, entries)
    return {p: entries[p] for p in paths}
