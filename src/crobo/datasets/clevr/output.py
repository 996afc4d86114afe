"""The output folder of `crobo data clevr`: generator args, names, split, meta.json, and what to
do with a folder that is already there (reuse, resume, replace, or refuse).

Layout: DIR/meta.json, DIR/videos/<name>.mp4, DIR/labels/<name>.json, DIR/preview.png
(`crobo.datasets.clevr.labels` reads them).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import av
from PIL import Image, ImageDraw

from crobo.datasets.clevr import scene
from crobo.datasets.clevr.labels import META_FORMAT, VERSION
from crobo.errors import ConfigError, DataError


@dataclass(frozen=True)
class ClevrArgs:
    """Everything that determines the generated set (the worker count does not); the defaults
    are `crobo data clevr`'s."""

    videos: int = 24
    frames: int = 48
    size: int = 128
    seed: int = 0
    fps: float = 12.0
    min_objects: int = 3
    max_objects: int = 6
    shadows: bool = True
    test_fraction: float = 0.25

    def check(self) -> None:
        """Raise ConfigError naming the first invalid argument."""
        if self.videos < 1 or self.frames < 2:
            raise ConfigError(
                f"--videos must be >= 1 and --frames >= 2 (got {self.videos}, {self.frames})"
            )
        if self.size < 16 or self.size % 2:
            raise ConfigError(
                f"--size must be an even number >= 16 for yuv420p video (got {self.size})"
            )
        if not 1 <= self.fps <= 120:
            raise ConfigError(f"--fps must be in [1, 120] (got {self.fps})")
        if not 1 <= self.min_objects <= self.max_objects <= 10:
            raise ConfigError(
                "need 1 <= --min-objects <= --max-objects <= 10 "
                f"(got {self.min_objects}, {self.max_objects})"
            )
        if not 0 <= self.test_fraction < 1:
            raise ConfigError(f"--test-fraction must be in [0, 1) (got {self.test_fraction})")


NAME_PATTERN = re.compile(r"clevr_\d{5,}")


def video_name(index: int) -> str:
    return f"clevr_{index:05d}"


def split_of(index: int, args: ClevrArgs) -> str:
    """Fixed split: every 1/test_fraction-th video is a test video, so video i keeps its split when
    more videos are generated with the same seed; with 2+ videos at least the last one is a test
    video."""
    f = args.test_fraction
    if math.floor((index + 1) * f) > math.floor(index * f):
        return "test"
    if f > 0 and args.videos >= 2 and index == args.videos - 1 and math.floor(args.videos * f) == 0:
        return "test"
    return "train"


def _camera_meta(size: int) -> dict:
    return {
        "name": scene.CAMERA_NAME,
        "position": list(scene.CAMERA_POSITION),
        "lookat": list(scene.CAMERA_LOOKAT),
        "fovy_deg": scene.CAMERA_FOVY,
        "intrinsics": scene.intrinsics(size, size).round(6).tolist(),
        "world_to_camera": scene.world_to_camera().round(6).tolist(),
        "convention": "OpenCV: camera x right, y down, z forward; pixel (x, y) from the image's "
        "top-left "
        "corner, pixel row i / column j centred at (j + 0.5, i + 0.5); "
        "[x, y, 1] ~ K @ (R @ p + t) with world_to_camera = [[R, t], [0, 1]]",
        "arena": [list(c) for c in scene.ARENA],
    }


def entry_for(index: int, num_objects: int, args: ClevrArgs) -> dict:
    """The meta.json entry of video `index` (paths relative to the output folder)."""
    name = video_name(index)
    return {
        "name": name,
        "video": f"videos/{name}.mp4",
        "labels": f"labels/{name}.json",
        "split": split_of(index, args),
        "frames": args.frames,
        "num_objects": num_objects,
    }


def write_json(path: Path, obj: dict) -> None:
    """Write compact JSON under a temporary name, then rename: a reader never sees half a file."""
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(json.dumps(obj, indent=None, separators=(",", ":")))
    os.replace(tmp, path)


def write_meta(out_dir: Path, args: ClevrArgs, entries: list[dict], complete: bool) -> None:
    """Write DIR/meta.json; `complete` is False while videos are still being made."""
    entries = sorted(entries, key=lambda e: e["name"])
    meta = {
        "format": META_FORMAT,
        "version": VERSION,
        "complete": complete,
        "generator": "crobo data clevr",
        "args": asdict(args),
        "width": args.size,
        "height": args.size,
        "fps": args.fps,
        "camera": _camera_meta(args.size),
        "vocabulary": {
            "shape": list(scene.SHAPES),
            "color": list(scene.COLORS),
            "material": list(scene.MATERIALS),
            "size": list(scene.SIZES),
        },
        "split": {s: [e["name"] for e in entries if e["split"] == s] for s in ("train", "test")},
        "videos": entries,
    }
    (out_dir / "meta.json.part").write_text(json.dumps(meta, indent=1))
    os.replace(out_dir / "meta.json.part", out_dir / "meta.json")


def _previous_meta(out_dir: Path) -> dict | None:
    """meta.json of an earlier clevr run in out_dir (finished or not), or None."""
    try:
        meta = json.loads((out_dir / "meta.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return meta if isinstance(meta, dict) and meta.get("format") == META_FORMAT else None


def find_done(out_dir: Path, args: ClevrArgs, force: bool) -> tuple[dict[int, dict], str]:
    """Check out_dir; return the meta entries of videos already made for `args` (by index) and the
    state: "new", "reuse", or a message saying what happens (forced, replacing or resuming)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise DataError(f"--out {out_dir} is a file; give a folder (new or empty) for the data set")
    if not out_dir.exists() or not any(out_dir.iterdir()):
        return {}, "new"
    previous = _previous_meta(out_dir)
    if previous is None:
        if not force:
            raise DataError(
                f"--out {out_dir} is not empty and holds no `crobo data clevr` output (no clevr "
                "meta.json). "
                "Choose a new or empty folder, or pass --force to write into it (meta.json, "
                "videos/clevr_*.mp4 and labels/clevr_*.json there would be overwritten)."
            )
        return {}, "not empty and not a clevr set; writing into it anyway (--force)"
    listed = {e.get("name"): e for e in previous.get("videos", []) if isinstance(e, dict)}
    if previous.get("args") != asdict(args):
        # An earlier set with other args: its own videos and labels go, nothing else is touched.
        for name in listed:
            if isinstance(name, str) and NAME_PATTERN.fullmatch(name):
                (out_dir / "videos" / f"{name}.mp4").unlink(missing_ok=True)
                (out_dir / "labels" / f"{name}.json").unlink(missing_ok=True)
        return {}, f"replacing an earlier set made with other args ({previous.get('args')})"
    done = {}
    for index in range(args.videos):
        name = video_name(index)
        if (
            name in listed
            and (out_dir / "labels" / f"{name}.json").is_file()
            and (out_dir / "videos" / f"{name}.mp4").is_file()
        ):
            done[index] = listed[name]
    if len(done) == args.videos and previous.get("complete"):
        return done, "reuse"
    return done, f"resuming ({len(done)} of {args.videos} videos already there)"


def write_preview(out_dir: Path, entries: list[dict], count: int = 8) -> Path:
    """DIR/preview.png: the first frame of the first `count` videos, a cross on each visible
    object's labelled centre (a quick look that the labels sit on the objects)."""
    tiles = []
    for entry in entries[:count]:
        with av.open(str(out_dir / entry["video"])) as container:
            frame = next(container.decode(video=0)).to_image().convert("RGB")  # PIL image
        labels = json.loads((out_dir / entry["labels"]).read_text())["frames"][0]["objects"]
        draw = ImageDraw.Draw(frame)
        arm = max(2, frame.width // 40)
        for obj in labels:
            if obj["visible"]:
                x, y = obj["pixel"]
                draw.line([(x - arm, y), (x + arm, y)], fill=(255, 255, 255))
                draw.line([(x, y - arm), (x, y + arm)], fill=(255, 255, 255))
        tiles.append(frame)
    columns = min(4, len(tiles))
    rows = math.ceil(len(tiles) / columns)
    width, height = tiles[0].size
    sheet = Image.new("RGB", (columns * width, rows * height), (255, 255, 255))
    for i, tile in enumerate(tiles):
        sheet.paste(tile, ((i % columns) * width, (i // columns) * height))
    path = out_dir / "preview.png"
    sheet.save(path)
    return path
