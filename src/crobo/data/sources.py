"""Clip sources: where pre-training frames come from (the ``ClipSource`` contract).

A source is a list of clips (videos, frame folders or still images). ``read(index, rng,
count, gap)`` returns ``count`` samples from one open clip, each an (H, W, 3) uint8 RGB
frame and, when ``gap`` is given, a later frame ``gap[0]..gap[1]`` frames on (else None).
A clip that cannot be read raises :class:`BadClipError` naming the file;
:class:`RobustSource` (what :func:`build_source` returns) skips it, draws another clip
from the same rng, warns once and counts it, and stops with a ``DataError`` only when the
broken share passes ``max_bad_fraction``.

    source = build_source(DataConfig(source="video_folder", path="data/clevr"))
    [(frame, later)] = source.read(3, np.random.default_rng([0, 0, 3]), 1, (4, 48))
"""

from __future__ import annotations

import csv
import multiprocessing
import os
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from crobo.data import manifest as index
from crobo.data.clip_source import BadDataWarning, ClipSource, PathClips
from crobo.data.files import list_files, need_dir
from crobo.data.image_sources import GAP_UNITS, FrameFolderSource, ImageFolderSource
from crobo.data.robust import RobustSource
from crobo.data.video import VIDEO_EXTENSIONS, VideoInfo, sample_clip
from crobo.errors import ConfigError, DataError

SOURCE_KINDS = ("video_folder", "kinetics", "list", "frames", "images", "shards", "lerobot")
WORKER_STARTS = ("spawn", "fork")
CROPS = ("pil", "torch", "device")


def worker_context(cfg: DataConfig) -> multiprocessing.context.BaseContext | None:
    """The multiprocessing context for the loader's workers (None when it has none)."""
    return multiprocessing.get_context(cfg.worker_start) if cfg.num_workers else None


def _warn_missing(missing: list[str], where: str) -> None:
    if missing:
        shown = ", ".join(missing[:3]) + (", ..." if len(missing) > 3 else "")
        warnings.warn(
            f"{len(missing)} files listed in {where} are missing and were left out: {shown}",
            BadDataWarning,
            stacklevel=3,
        )


class VideoFilesSource(PathClips):
    """Clips that are video files, given as a list of paths.

    Args:
        paths: the video files.
        where: what the list came from, for messages.
        infos: per-path metadata from a manifest (exact frame counts, keyframe intervals);
            paths without an entry are probed when first read.
        known_bad: counts by reason of clips already left out (missing, broken in the manifest).
        gap_unit: ``frames`` (gaps count frames of the file) or ``seconds`` (converted with
            each file's frame rate, for collections with mixed rates).
        threads: codec threads per decode (0 = none; see benchmarks/video_loader.py).
        home: the folder an ``auto`` manifest is cached in (the data folder).
    """

    def __init__(
        self,
        paths: list[Path],
        where: str,
        infos: dict[str, VideoInfo] | None = None,
        known_bad: dict[str, int] | None = None,
        gap_unit: str = "frames",
        threads: int = 0,
        home: str | Path | None = None,
    ) -> None:
        if gap_unit not in GAP_UNITS:
            raise ConfigError(f"gap_unit '{gap_unit}' is not valid; valid: {', '.join(GAP_UNITS)}")
        if not paths:
            raise DataError(
                f"no readable video files ({', '.join(VIDEO_EXTENSIONS)}) in {where}; "
                "check data.path and data.source"
            )
        self.paths = [os.path.abspath(p) for p in paths]
        self.where = where
        self.home = Path(home) if home is not None else Path(self.paths[0]).parent
        self.infos = dict(infos or {})
        self.known_bad = dict(known_bad or {})
        self.gap_unit = gap_unit
        self.threads = threads

    def read(
        self, index: int, rng: np.random.Generator, count: int, gap: tuple[int, int] | None
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        path = self.paths[index]
        return sample_clip(
            path,
            rng,
            count,
            gap,
            info=self.infos.get(path),
            threads=self.threads,
            gap_unit=self.gap_unit,
        )

    def summary(self) -> dict[str, int]:
        return {"clips": len(self), **self.known_bad}


class VideoFolderSource(VideoFilesSource):
    """Every video file (mp4, avi, mkv, webm, mov) under ``root``, recursively, sorted."""

    def __init__(self, root: str | Path, **kwargs) -> None:
        root = need_dir(root, "video")
        kwargs.setdefault("home", root)
        super().__init__(list_files(root, VIDEO_EXTENSIONS), where=str(root), **kwargs)


class ListFileSource(VideoFilesSource):
    """Video files named one per line in a text file, relative to the file's folder.

    Blank lines and lines starting with ``#`` are skipped; missing files are left out with
    one warning and counted as ``missing``.
    """

    def __init__(
        self, list_file: str | Path, known_bad: dict[str, int] | None = None, **kwargs
    ) -> None:
        list_file = Path(list_file).expanduser()
        if not list_file.is_file():
            raise DataError(
                f"list file {list_file} does not exist; data.path must name a text file "
                "with one video path per line"
            )
        paths, missing = [], []
        for line in list_file.read_text().splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            path = Path(line).expanduser()
            path = path if path.is_absolute() else list_file.parent / path
            (paths if path.is_file() else missing).append(path)
        _warn_missing([str(p) for p in missing], str(list_file))
        bad = Counter(known_bad or {})
        bad["missing"] += len(missing)
        kwargs.setdefault("home", list_file.parent)
        super().__init__(paths, where=str(list_file), known_bad=dict(+bad), **kwargs)


def kinetics_paths(
    root: Path, annotations: Path, split: str | None
) -> tuple[list[Path], list[str]]:
    """Paths of the clips an annotation CSV lists that exist, and the listed ones missing.

    Layout: ``<root>/<split>/<label>/<youtube_id>_<start:06d>_<end:06d>.mp4``; a label folder
    with underscores instead of spaces, and no label folder (``<root>/<split>/<name>``, as
    the CVDF tarballs unpack) are accepted too.
    """
    with open(annotations, newline="") as handle:
        rows = list(csv.DictReader(handle))
    need = {"label", "youtube_id", "time_start", "time_end", "split"}
    if not rows or not need <= set(rows[0]):
        raise DataError(
            f"{annotations} is not a Kinetics annotation CSV: it needs the columns "
            f"{', '.join(sorted(need))}"
        )
    found, missing = [], []
    for row in rows:
        if split is not None and row["split"] != split:
            continue
        start, end = int(float(row["time_start"])), int(float(row["time_end"]))
        name = f"{row['youtube_id']}_{start:06d}_{end:06d}.mp4"
        folder = root / row["split"]
        candidates = [
            folder / row["label"] / name,
            folder / row["label"].replace(" ", "_") / name,
            folder / name,
        ]
        hit = next((c for c in candidates if c.is_file()), None)
        if hit is None:
            missing.append(str(candidates[0]))
        else:
            found.append(hit)
    if split is not None and not found and not missing:
        splits = sorted({row["split"] for row in rows})
        raise ConfigError(
            f"split '{split}' has no rows in {annotations}; its splits: {', '.join(splits)}"
        )
    return found, missing


class KineticsSource(VideoFilesSource):
    """Kinetics-400 style: an annotation CSV (label,youtube_id,time_start,time_end,split).

    Args:
        root: the folder holding ``<split>/<label>/<id>_<start>_<end>.mp4``.
        annotations: the CSV; default ``<root>/annotations/<split>.csv`` or ``<root>/<split>.csv``.
        split: keep rows of this split (e.g. ``train``); None keeps all rows.
    """

    def __init__(
        self,
        root: str | Path,
        annotations: str | Path | None = None,
        split: str | None = None,
        known_bad: dict[str, int] | None = None,
        **kwargs,
    ) -> None:
        root = need_dir(root, "Kinetics")
        if annotations is None:
            guesses = [
                root / "annotations" / f"{split or 'train'}.csv",
                root / f"{split or 'train'}.csv",
            ]
            annotations = next((g for g in guesses if g.is_file()), None)
            if annotations is None:
                raise ConfigError(
                    f"no annotation CSV found at {' or '.join(map(str, guesses))}; "
                    "set data.annotations to the Kinetics CSV file"
                )
        annotations = Path(annotations).expanduser()
        if not annotations.is_file():
            raise DataError(f"annotation file {annotations} does not exist; check data.annotations")
        paths, missing = kinetics_paths(root, annotations, split)
        _warn_missing(missing, str(annotations))
        bad = Counter(known_bad or {})
        bad["missing"] += len(missing)
        kwargs.setdefault("home", root)
        super().__init__(
            paths, where=f"{root} (listed in {annotations})", known_bad=dict(+bad), **kwargs
        )


def apply_manifest(source: VideoFilesSource, manifest: str | Path, workers: int | None = None):
    """A video source restricted to the files the index calls ok, with exact frame counts.

    ``manifest`` is ``auto`` (cached next to the data, in ``source.home``) or a file.
    Broken files warn once each and are counted by reason in ``source.summary()``.
    """
    out = (
        index.default_path(source.home) if str(manifest) == "auto" else Path(manifest).expanduser()
    )
    if str(manifest) == "auto" and not os.access(source.home, os.W_OK):
        raise DataError(
            f"the data folder {source.home} is read-only, so the index cannot be cached "
            "there; set data.manifest to a file elsewhere (e.g. inside the run folder)"
        )
    entries = index.build(source.paths, out, workers=workers)
    ok = [p for p in source.paths if entries[p].status == "ok"]
    known_bad = dict(source.known_bad)
    for path in source.paths:
        entry = entries[path]
        if entry.status != "ok":
            known_bad[entry.reason] = known_bad.get(entry.reason, 0) + 1
            warnings.warn(
                f"skipping a broken clip (index {out}): {entry.error}", BadDataWarning, stacklevel=2
            )
    return VideoFilesSource(
        ok,
        where=source.where,
        infos={p: entries[p].info() for p in ok},
        known_bad=known_bad,
        gap_unit=source.gap_unit,
        threads=source.threads,
        home=source.home,
    )


@dataclass(frozen=True)
class DataConfig:
    """Where frames come from and how they are loaded (`build_source(cfg)` reads the first six).

    Args:
        source: video_folder | kinetics | list | frames | images | shards (JPEG frames in tar
            shards written by `crobo data prepare --format shards`; crobo.data.shards) |
            lerobot (a LeRobot v2.x / v3.x dataset, a clip per episode and camera;
            crobo.data.lerobot).
        path: the data root (for list: the list file; for lerobot: the dataset's root). Required.
        annotations: Kinetics annotation CSV (kinetics source; default: looked up under path).
        split: Kinetics split name (train / val); for lerobot, a split of its info.json
            (``train``: episodes ``0:N``).
        cameras: lerobot: the video keys to read, comma-separated (e.g.
            ``observation.images.top``); None reads every camera.
        manifest: the video index: None probes each file when first read; "auto" caches the
            index next to the data; a path caches it there (e.g. in the run folder when the
            data folder is read-only). Files the index marks broken are left out and counted.
        gap_unit: frames | seconds, the unit of views.frame_gap (seconds suit collections with
            mixed frame rates).
        max_bad_fraction: stop with an error once this share of clips is unreadable.
        num_workers: DataLoader worker processes per training process.
        worker_start: how those workers start: spawn (default) or fork. A forked worker
            inherits every lock the parent holds at that moment, so a run started in a process
            that has already run threaded native code (MuJoCo's EGL renderer, OpenMP) can
            deadlock at its first batch; a spawned worker starts from a fresh interpreter, about
            1.6 s more per run (benchmarks/loader_start.py), at the same rate afterwards.
            (forkserver is not offered: a forkserver's workers outlive a killed run.) As with
            any spawned worker, a script that calls crobo's training needs an
            `if __name__ == "__main__":` guard.
        repeats: repeated sampling: view pairs drawn per clip visit (RSP / ToBo: 2).
        crops: where and with what the views are cut; the boxes and flips are the same draws
            in all three. pil: Pillow in the loader (crobo.data.views, the reference). torch:
            torch's uint8 antialiased resize in the loader, within 2 grey levels of pil and
            ~3.5x faster (crobo.data.torch_views). device: the loader only decodes frames and
            draws boxes, the training device cuts the micro-batch's views in one batched
            resampling equal to pil's (crobo.data.device_views; data.source shards, crop
            targets).
    """

    source: Literal["video_folder", "kinetics", "list", "frames", "images", "shards", "lerobot"] = (
        "video_folder"
    )
    path: str = ""
    annotations: str | None = None
    split: str | None = None
    cameras: str | None = None
    manifest: str | None = None
    gap_unit: Literal["frames", "seconds"] = "frames"
    max_bad_fraction: float = 0.1
    num_workers: int = 8
    worker_start: Literal["spawn", "fork"] = "spawn"
    repeats: int = 2
    crops: Literal["pil", "torch", "device"] = "pil"

    def __post_init__(self) -> None:
        if self.source not in SOURCE_KINDS:
            raise ConfigError(
                f"data.source '{self.source}' is not known; valid: {', '.join(SOURCE_KINDS)}"
            )
        if self.gap_unit not in GAP_UNITS:
            raise ConfigError(
                f"data.gap_unit '{self.gap_unit}' is not one of {', '.join(GAP_UNITS)}"
            )
        if self.repeats < 1:
            raise ConfigError(f"data.repeats must be >= 1, got {self.repeats}")
        if self.crops not in CROPS:
            raise ConfigError(f"data.crops '{self.crops}' is not one of {', '.join(CROPS)}")
        if self.num_workers < 0:
            raise ConfigError(f"data.num_workers must be >= 0, got {self.num_workers}")
        if self.worker_start not in WORKER_STARTS:
            raise ConfigError(
                f"data.worker_start '{self.worker_start}' is not one of {', '.join(WORKER_STARTS)}"
            )
        if not 0.0 <= self.max_bad_fraction <= 1.0:
            raise ConfigError(
                f"data.max_bad_fraction must lie in [0, 1], got {self.max_bad_fraction}"
            )


def build_source(cfg: DataConfig, index_workers: int | None = None) -> RobustSource:
    """The clip source `cfg` names, wrapped in :class:`RobustSource`.

    `index_workers`: processes for building a manifest (default: all cores).
    """
    if not cfg.path:
        raise ConfigError(
            "data.path is required: the data folder (for data.source=list, the list file), "
            "e.g. data.path=/data/k400"
        )
    kind, path, gap_unit, manifest = cfg.source, cfg.path, cfg.gap_unit, cfg.manifest
    if kind in ("frames", "images", "shards", "lerobot"):
        if manifest is not None:
            raise ConfigError(
                f"data.manifest indexes video files; the '{kind}' source does not use it"
            )
        if kind == "shards":
            from crobo.data.shards import ShardSource

            inner: ClipSource = ShardSource(path, gap_unit=gap_unit)
        elif kind == "lerobot":
            from crobo.data.lerobot import LeRobotSource

            cameras = [c.strip() for c in (cfg.cameras or "").split(",") if c.strip()]
            inner = LeRobotSource(path, cameras=cameras or None, split=cfg.split, gap_unit=gap_unit)
        elif kind == "frames":
            inner = FrameFolderSource(path, gap_unit=gap_unit)
        else:
            inner = ImageFolderSource(path)
        return RobustSource(inner, cfg.max_bad_fraction)
    if kind == "video_folder":
        inner = VideoFolderSource(path, gap_unit=gap_unit)
    elif kind == "kinetics":
        inner = KineticsSource(
            path, annotations=cfg.annotations, split=cfg.split, gap_unit=gap_unit
        )
    else:
        inner = ListFileSource(path, gap_unit=gap_unit)
    if manifest is not None:
        inner = apply_manifest(inner, manifest, workers=index_workers)
    return RobustSource(inner, cfg.max_bad_fraction)
