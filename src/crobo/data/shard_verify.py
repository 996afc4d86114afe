"""`crobo data verify DIR`: read every frame of a shard folder and list the clips that are broken.

Opening the folder checks the index and the frame table (crobo.data.shard_index: a malformed
one is a DataError before anything is read). Then, for every clip of the index and every one
of its frames: the frame's row of the table lies inside its shard (`bad_index`, `truncated`);
the 512 bytes before it are a tar header (checksum) for member FRAME.jpg of the clip's folder
with the row's length (`corrupt`: the table and the tar disagree); the bytes read (`missing`,
`unreadable`) and are a whole JPEG, SOI first and EOI last (`corrupt`); with `decode`, the
JPEG decodes (`decode_error`) to the size the index records (`wrong_size`). A clip stops at
its first broken frame. Files are opened read-only and nothing is written into the folder.

    crobo data verify /data/k400-shards --bad-list runs/k400-bad.tsv
    crobo data verify /data/k400-shards --decode --workers 16
"""

from __future__ import annotations

import multiprocessing
import os
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path

from crobo.data.shards import ShardSource
from crobo.data.video import BadClipError

SOI, EOI = b"\xff\xd8", b"\xff\xd9"  # a JPEG's first and last markers
CHUNK = 32  # clips per job: neighbours in a shard, read in order


@dataclass(frozen=True)
class ClipCheck:
    """One clip's result: frames and JPEG bytes read intact, and the first problem if any."""

    index: int
    frames: int
    bytes: int
    reason: str | None = None
    detail: str | None = None


def check_clip(source: ShardSource, index: int, decode: bool) -> ClipCheck:
    """Read (and with `decode`, decode) every frame of clip `index`, checking it against the
    index and its tar header; stops at the first broken frame."""
    clip, where = source.clips[index], source.describe(index)
    folder, done, size = None, 0, 0
    block = tarfile.BLOCKSIZE
    try:
        for f in range(clip["frames"]):
            data = source.frame_bytes(index, f, before=block)
            jpeg = data[block:]
            try:
                member = tarfile.TarInfo.frombuf(data[:block], "utf-8", "surrogateescape")
            except tarfile.HeaderError as err:
                raise BadClipError(
                    where, "corrupt", f"frame {f}: no tar header before it ({err})"
                ) from err
            parent, _, name = member.name.rpartition("/")
            if member.size != len(jpeg) or name != f"{f:06d}.jpg" or folder not in (None, parent):
                raise BadClipError(
                    where,
                    "corrupt",
                    f"frame {f}: the tar member there is {member.name} of {member.size} bytes, "
                    f"the index says {folder or parent}/{f:06d}.jpg of {len(jpeg)} bytes",
                )
            folder = parent
            if jpeg[:2] != SOI or jpeg[-2:] != EOI:
                raise BadClipError(
                    where,
                    "corrupt",
                    f"frame {f}: the bytes are not a whole JPEG (they start {jpeg[:2].hex()} "
                    f"and end {jpeg[-2:].hex()}, not ffd8 ... ffd9)",
                )
            if decode:
                shape = source.decode(index, f, jpeg).shape  # (H, W, 3)
                if shape[:2] != (clip["height"], clip["width"]):
                    raise BadClipError(
                        where,
                        "wrong_size",
                        f"frame {f} decodes to {shape[1]}x{shape[0]}, the index records "
                        f"{clip['width']}x{clip['height']}",
                    )
            done, size = done + 1, size + len(jpeg)
    except BadClipError as err:
        return ClipCheck(index, done, size, err.reason, err.detail)
    return ClipCheck(index, done, size)


_SOURCE: ShardSource | None = None  # each worker process opens the folder once


def _open_in_worker(root: str) -> None:
    global _SOURCE
    _SOURCE = ShardSource(root)


def _check_chunk(job: tuple[list[int], bool]) -> list[ClipCheck]:
    clips, decode = job
    return [check_clip(_SOURCE, i, decode) for i in clips]


def verify_folder(
    root: str | Path, decode: bool = False, workers: int | None = None, progress: bool = True
) -> dict:
    """Check every clip of the shard folder `root`. Returns: clips, frames and bytes read
    intact, bad (a ClipCheck per broken clip, in index order), left_out (clips the index lists
    as left out at preparation, by reason), seconds, and the opened source."""
    global _SOURCE
    from tqdm import tqdm

    start = time.monotonic()
    source = ShardSource(root)  # the index and the table are checked here
    jobs = [
        (list(range(i, min(i + CHUNK, len(source)))), decode) for i in range(0, len(source), CHUNK)
    ]
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    bar = tqdm(
        total=len(source),
        desc=f"{'decoding' if decode else 'reading'} frames ({workers} proc)",
        unit="clip",
        disable=not progress,
        dynamic_ncols=True,
    )
    checks: list[ClipCheck] = []
    pool = None
    if workers > 1:
        pool = multiprocessing.get_context("spawn").Pool(
            workers, _open_in_worker, (str(source.root),)
        )
    else:
        _SOURCE = source
    try:
        for part in pool.imap(_check_chunk, jobs) if pool else map(_check_chunk, jobs):
            for check in part:
                if check.reason:
                    bar.write(f"bad: {source.describe(check.index)}: {check.detail}")
            checks += part
            bar.update(len(part))
    finally:
        if pool:
            pool.terminate()
        _SOURCE = None
        bar.close()
    return {
        "clips": len(source),
        "frames": sum(c.frames for c in checks),
        "bytes": sum(c.bytes for c in checks),
        "bad": [c for c in checks if c.reason],
        "left_out": dict(source.known_bad),
        "seconds": time.monotonic() - start,
        "source": source,
    }


def write_bad_list(path: Path, source: ShardSource, bad: list[ClipCheck]) -> None:
    """One line per broken clip, tab-separated: its name in the index (relative to the prepared
    source), its shard, the reason, what was wrong; a '#' header line first."""
    lines = ["# name\tshard\treason\tdetail"]
    for check in bad:
        clip = source.clips[check.index]
        detail = " ".join(str(check.detail).split())  # one line per clip
        lines.append(f"{clip['name']}\t{source.shards[clip['shard']]}\t{check.reason}\t{detail}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    os.replace(tmp, path)
