"""Typed records of a generated CLEVR-style set and the readers for its files.

Layout written by `crobo data clevr` (`crobo.datasets.clevr.generate`):

    DIR/meta.json              generator args, camera, image size, fps, videos and their split
    DIR/videos/<name>.mp4      h264, yuv420p
    DIR/labels/<name>.json     per frame, per object: attributes, 3-D state, pixel
                               position, visibility
    DIR/preview.png            first frames of the first videos, a cross on each labelled centre

Pixel positions follow the convention in `crobo.datasets.clevr.scene`: (x, y) with x to the right,
y downwards and (0, 0) the top-left corner of the image, so pixel row i, column j holds the point
(j + 0.5, i + 0.5).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crobo.errors import DataError

META_FORMAT = "crobo-clevr"
LABELS_FORMAT = "crobo-clevr-labels"
VERSION = 1


@dataclass(frozen=True)
class ObjectLabel:
    """One object in one frame."""

    id: int  # index of the object in its video, 0..N-1
    shape: str  # sphere | cube | cylinder
    color: str  # one of CLEVR's 8 colours
    material: str  # rubber | metal
    size: str  # small | large
    radius: float  # world units (CLEVR's 0.35 / 0.7)
    position: tuple[float, float, float]  # centre, world frame (z up, floor at z = 0)
    quaternion: tuple[float, float, float, float]  # orientation (w, x, y, z)
    velocity: tuple[float, float, float]  # linear velocity of the centre, units/s
    pixel: tuple[float, float]  # projected centre (x, y), may lie outside the image
    depth: float  # distance along the viewing axis, world units
    in_frame: bool  # the centre projects inside the image, in front of the camera
    visible_pixels: int  # pixels the object covers in the rendered frame
    visible: bool  # visible_pixels > 0 (not fully occluded or outside)


@dataclass(frozen=True)
class FrameLabels:
    """All objects of one video frame."""

    index: int
    time: float  # seconds since the first frame
    objects: tuple[ObjectLabel, ...]


@dataclass(frozen=True)
class VideoLabels:
    """The labels of one video, frame by frame."""

    name: str
    fps: float
    width: int
    height: int
    frames: tuple[FrameLabels, ...]

    @property
    def num_objects(self) -> int:
        return len(self.frames[0].objects) if self.frames else 0

    def positions(self) -> np.ndarray:
        """(T, N, 3) world positions."""
        return np.array([[o.position for o in f.objects] for f in self.frames], dtype=np.float64)

    def pixels(self) -> np.ndarray:
        """(T, N, 2) projected centres (x, y) in pixels."""
        return np.array([[o.pixel for o in f.objects] for f in self.frames], dtype=np.float64)

    def visible(self) -> np.ndarray:
        """(T, N) bool."""
        return np.array([[o.visible for o in f.objects] for f in self.frames], dtype=bool)


@dataclass(frozen=True)
class VideoEntry:
    """One generated video as listed in meta.json."""

    name: str
    video: Path
    labels: Path
    split: str  # train | test
    frames: int
    num_objects: int


def _read_json(path: Path, what: str) -> dict:
    if not path.is_file():
        raise DataError(f"{path}: no such file; expected the {what} of a `crobo data clevr` output")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DataError(
            f"{path}: cannot read it as JSON ({err}); regenerate the set with "
            "`crobo data clevr --force`"
        ) from err
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a JSON object, found {type(data).__name__}")
    return data


def _malformed(path: Path, err: Exception, what: str = "") -> DataError:
    """A missing key or a value of the wrong type in one of the set's files."""
    return DataError(
        f"{path}: malformed {what or 'file'} ({type(err).__name__}: {err}); regenerate the set "
        "with `crobo data clevr --force`"
    )


def read_meta(out_dir: str | Path) -> dict:
    """The meta.json of a finished set, as a dict (keys: format, version, complete, args, camera,
    width, height, fps, videos, split)."""
    path = Path(out_dir) / "meta.json"
    meta = _read_json(path, "meta.json")
    if meta.get("format") != META_FORMAT:
        raise DataError(
            f"{path}: not a `crobo data clevr` meta file (format {meta.get('format')!r})"
        )
    if not meta.get("complete"):
        raise DataError(
            f"{path}: the set was not finished; run the same `crobo data clevr` command "
            "again to complete it"
        )
    return meta


@dataclass(frozen=True)
class SetMeta:
    """What a reader of a finished set needs from its meta.json."""

    width: int
    height: int
    fps: float
    vocabulary: dict[str, tuple[str, ...]]  # shape, color, material, size: their values in order
    videos: tuple[VideoEntry, ...]  # in generation order


def load_meta(out_dir: str | Path) -> SetMeta:
    """The meta.json of a finished set as typed records (paths made absolute)."""
    root = Path(out_dir)
    meta = read_meta(root)
    try:
        videos = tuple(
            VideoEntry(
                name=v["name"],
                video=root / v["video"],
                labels=root / v["labels"],
                split=v["split"],
                frames=int(v["frames"]),
                num_objects=int(v["num_objects"]),
            )
            for v in meta["videos"]
        )
        return SetMeta(
            width=int(meta["width"]),
            height=int(meta["height"]),
            fps=float(meta["fps"]),
            vocabulary={k: tuple(v) for k, v in meta["vocabulary"].items()},
            videos=videos,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise _malformed(root / "meta.json", err) from err


def list_videos(out_dir: str | Path, split: str | None = None) -> list[VideoEntry]:
    """The videos of a finished set, in generation order; `split` keeps only train or test."""
    if split not in (None, "train", "test"):
        raise DataError(f"unknown split {split!r}; valid: 'train', 'test' or None for all")
    return [e for e in load_meta(out_dir).videos if split is None or e.split == split]


def _object(raw: dict) -> ObjectLabel:
    return ObjectLabel(
        id=int(raw["id"]),
        shape=raw["shape"],
        color=raw["color"],
        material=raw["material"],
        size=raw["size"],
        radius=float(raw["radius"]),
        position=tuple(map(float, raw["position"])),
        quaternion=tuple(map(float, raw["quaternion"])),
        velocity=tuple(map(float, raw["velocity"])),
        pixel=tuple(map(float, raw["pixel"])),
        depth=float(raw["depth"]),
        in_frame=bool(raw["in_frame"]),
        visible_pixels=int(raw["visible_pixels"]),
        visible=bool(raw["visible"]),
    )


def load_labels(path: str | Path) -> VideoLabels:
    """Read one labels/<name>.json file into typed records."""
    path = Path(path)
    data = _read_json(path, "labels file")
    if data.get("format") != LABELS_FORMAT or data.get("version") != VERSION:
        raise DataError(
            f"{path}: not a version-{VERSION} `crobo data clevr` labels file "
            f"(format {data.get('format')!r}, version {data.get('version')!r})"
        )
    try:
        frames = tuple(
            FrameLabels(
                index=int(f["index"]),
                time=float(f["time"]),
                objects=tuple(_object(o) for o in f["objects"]),
            )
            for f in data["frames"]
        )
        return VideoLabels(
            name=data["name"],
            fps=float(data["fps"]),
            width=int(data["width"]),
            height=int(data["height"]),
            frames=frames,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise _malformed(path, err, "labels") from err
