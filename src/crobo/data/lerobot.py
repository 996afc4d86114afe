"""LeRobot datasets as pre-training video (``data.source: lerobot``), without importing lerobot.

A clip is one (episode, camera) pair: the episode's frames in that camera's mp4. Two layouts:

- v3.x: many episodes share ``videos/{video_key}/chunk-XXX/file-XXX.mp4``; each episode's
  place in its file is in ``meta/episodes/chunk-XXX/file-XXX.parquet``
  (``videos/{video_key}/chunk_index``, ``file_index``, ``from_timestamp``, ``to_timestamp``);
- v2.x: one mp4 per episode, ``videos/chunk-XXX/{video_key}/episode_XXXXXX.mp4`` (the
  ``video_path`` template of ``meta/info.json``), lengths in ``meta/episodes.jsonl``.

The episode's frame k is frame ``round(from_timestamp * fps) + k`` of its file; a sample seeks
to the keyframe before it (LeRobot encodes each episode on its own, so an episode starts on a
keyframe and nothing outside its range is decoded), and a later frame is drawn inside the
same episode. An episode that cannot be read (file missing, range past the file's end, data
that does not decode) raises ``BadClipError`` naming dataset, episode and camera, so
``RobustSource`` skips and counts it. ``crobo.data.lerobot_writer.write_dataset`` writes
both layouts from arrays (for tests and conversions).

    source = LeRobotSource("/data/aloha_sim", cameras=["observation.images.top"])
    [(frame, later)] = source.read(0, np.random.default_rng(0), 1, (4, 30))
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crobo.data.files import need_dir
from crobo.data.image_sources import GAP_UNITS
from crobo.data.video import BadClipError, VideoReader, draw_targets
from crobo.errors import ConfigError, DataError

# The templates and defaults LeRobot writes (lerobot.datasets.utils, v3.0 and v2.1).
V3_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V3_EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V2_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V2_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
CHUNKS_SIZE = 1000
VERSIONS = ("v3.0", "v2.1")
# codec name in PyAV -> info.json's video.codec (what ffprobe calls the stream)
CODEC_NAMES = {"libsvtav1": "av1", "libx264": "h264"}


def _parquet():
    try:
        import pyarrow as pa  # optional dependency: crobo[lerobot]
        import pyarrow.parquet as pq
    except ModuleNotFoundError as err:
        raise DataError(
            "reading a LeRobot v3 dataset needs pyarrow: pip install 'crobo[lerobot]'"
        ) from err
    return pa, pq


@dataclass(frozen=True)
class EpisodeClip:
    """One camera of one episode: frames ``start .. start + frames - 1`` of ``path``."""

    episode: int
    camera: str
    path: str
    start: int
    frames: int


def read_info(root: Path) -> dict:
    """``meta/info.json``, checked for what the reader needs."""
    path = root / "meta" / "info.json"
    if not path.is_file():
        raise DataError(
            f"{root} is not a LeRobot dataset: {path} does not exist; data.path must be the "
            "dataset's root (the folder holding meta/, data/ and videos/)"
        )
    info = json.loads(path.read_text())
    for key in ("codebase_version", "fps", "features", "video_path"):
        if info.get(key) is None:
            raise DataError(f"{path} has no '{key}'; is this a LeRobot dataset (v2.x or v3.x)?")
    return info


def _v3_clips(root: Path, info: dict, cameras: list[str]) -> list[EpisodeClip]:
    _, pq = _parquet()
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise DataError(f"{root}: no episode metadata at meta/episodes/chunk-*/file-*.parquet")
    fps, template = float(info["fps"]), info["video_path"]
    clips = []
    for file in files:
        columns = ["episode_index"] + [
            f"videos/{cam}/{col}"
            for cam in cameras
            for col in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")
        ]
        missing = [c for c in columns if c not in pq.read_schema(file).names]
        if missing:
            raise DataError(f"{file} lacks the columns {', '.join(missing)}")
        rows = pq.read_table(file, columns=columns).to_pydict()
        for i, episode in enumerate(rows["episode_index"]):
            for cam in cameras:
                col = f"videos/{cam}/"
                start = round(rows[col + "from_timestamp"][i] * fps)
                end = round(rows[col + "to_timestamp"][i] * fps)
                name = template.format(
                    video_key=cam,
                    chunk_index=rows[col + "chunk_index"][i],
                    file_index=rows[col + "file_index"][i],
                )
                clips.append(EpisodeClip(int(episode), cam, str(root / name), start, end - start))
    return clips


def _v2_clips(root: Path, info: dict, cameras: list[str]) -> list[EpisodeClip]:
    path = root / "meta" / "episodes.jsonl"
    if not path.is_file():
        raise DataError(f"{root}: no episode list at {path}")
    chunks = int(info.get("chunks_size") or CHUNKS_SIZE)
    clips = []
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        row = json.loads(line)
        episode, length = int(row["episode_index"]), int(row["length"])
        for cam in cameras:
            name = info["video_path"].format(
                episode_chunk=episode // chunks, video_key=cam, episode_index=episode
            )
            clips.append(EpisodeClip(episode, cam, str(root / name), 0, length))
    return clips


def _split_episodes(root: Path, info: dict, split: str) -> set[int]:
    """Episode indices of a split: info.json's ``splits`` holds ``"name": "start:stop"``."""
    splits = info.get("splits") or {}
    if split not in splits:
        raise ConfigError(
            f"data.split '{split}' is not a split of {root} (its splits: "
            f"{', '.join(splits) or 'none'}); set data.split to one of them, or null for all"
        )
    start, stop = (int(x) for x in str(splits[split]).split(":"))
    return set(range(start, stop))


class LeRobotSource:
    """Every (episode, camera) of a LeRobot dataset (v2.x or v3.x) as a clip.

    Args:
        root: the dataset's root folder (holding ``meta/info.json``).
        cameras: the video keys to read (e.g. ``observation.images.top``); None reads all.
        split: keep the episodes of this split of ``info.json`` (``"train": "0:50"``); None
            keeps all.
        gap_unit: ``frames`` or ``seconds`` (converted with the dataset's fps).
        threads: codec threads per decode (0 = none).
    """

    def __init__(
        self,
        root: str | Path,
        cameras: Sequence[str] | None = None,
        split: str | None = None,
        gap_unit: str = "frames",
        threads: int = 0,
    ) -> None:
        if gap_unit not in GAP_UNITS:
            raise ConfigError(f"gap_unit '{gap_unit}' is not valid; valid: {', '.join(GAP_UNITS)}")
        root = need_dir(root, "LeRobot dataset")
        info = read_info(root)
        keys = [k for k, ft in info["features"].items() if ft.get("dtype") == "video"]
        if not keys:
            raise DataError(
                f"{root} stores no video features (dtype 'video'); image-only LeRobot datasets "
                "are not read by this source"
            )
        cameras = list(cameras) if cameras else keys
        unknown = [c for c in cameras if c not in keys]
        if unknown:
            raise ConfigError(
                f"camera {', '.join(unknown)} is not a video key of {root}; its keys: "
                f"{', '.join(keys)}"
            )
        version = str(info["codebase_version"])
        if version.startswith("v3."):
            clips = _v3_clips(root, info, cameras)
        elif version.startswith("v2."):
            clips = _v2_clips(root, info, cameras)
        else:
            raise DataError(
                f"{root} is LeRobot {version}; this reader knows v2.x and v3.x (convert it with "
                "lerobot's conversion scripts)"
            )
        if split is not None:
            keep = _split_episodes(root, info, split)
            clips = [c for c in clips if c.episode in keep]
        if not clips:
            raise DataError(f"{root} lists no episodes" + (f" in split '{split}'" if split else ""))
        self.root, self.where = str(root), str(root)
        self.version, self.fps, self.cameras = version, float(info["fps"]), cameras
        self.clips = clips
        self.gap_unit, self.threads = gap_unit, threads
        self._file_frames: dict[str, int] = {}  # frames per shared file, known once opened

    def __len__(self) -> int:
        return len(self.clips)

    def describe(self, index: int) -> str:
        c = self.clips[index]
        return (
            f"{self.root} episode {c.episode} camera {c.camera} "
            f"(frames {c.start}-{c.start + c.frames - 1} of {c.path})"
        )

    def read(
        self, index: int, rng: np.random.Generator, count: int, gap: tuple[int, int] | None
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        clip, name = self.clips[index], self.describe(index)
        if gap is not None and self.gap_unit == "seconds":
            gap = (round(gap[0] * self.fps), round(gap[1] * self.fps))
        pairs = draw_targets(clip.frames, rng, count, gap, name)
        try:
            with VideoReader(
                clip.path, threads=self.threads, frames=self._file_frames.get(clip.path, 0)
            ) as video:
                self._file_frames[clip.path] = total = video.num_frames
                if clip.start + clip.frames > total:
                    raise BadClipError(
                        name,
                        "out_of_range",
                        f"the episode's range ends past the file's {total} frames",
                    )
                # episode frame k is file frame start + k
                frames = video.frames_at(
                    [clip.start + i for p in pairs for i in p if i is not None]
                )
        except BadClipError as err:
            if err.path == name:
                raise
            raise BadClipError(name, err.reason, err.detail) from err
        at = clip.start
        return [(frames[at + a], frames[at + b] if b is not None else None) for a, b in pairs]

    def summary(self) -> dict[str, int]:
        return {"clips": len(self)}
