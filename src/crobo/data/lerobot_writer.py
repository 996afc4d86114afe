"""LeRobot datasets written by crobo, in the v3.0 and v2.1 layouts that `crobo.data.lerobot`
reads and LeRobot writes (lerobot/datasets/utils.py and dataset_metadata.py, v0.6.1): the
videos (each episode starting on a keyframe), meta/info.json, the episode table, the tasks,
the frame table and, in v3.0, the feature statistics (meta/stats.json and the episodes'
``stats/...`` columns). For tests and for converting crobo's own demonstrations.

    with V3Writer(root, fps=25, cameras={"observation.image": (64, 64)},
                  vectors={"action": VectorFeature(2)}, task="reacher/easy") as out:
        # frames (T, 64, 64, 3) uint8, actions (T, 2)
        out.add_episode({"observation.image": frames}, {"action": actions})
    # meta/info.json is written last, on leaving the block without an error

`write_dataset` writes episodes held in memory in either layout (v2.1 without vectors).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crobo.data.lerobot import (
    CHUNKS_SIZE,
    V2_DATA_PATH,
    V2_VIDEO_PATH,
    V3_DATA_PATH,
    V3_EPISODES_PATH,
    V3_VIDEO_PATH,
    VERSIONS,
    _parquet,
)
from crobo.data.lerobot_files import (
    INDEX_COLUMNS,
    VideoFile,
    encode,
    index_features,
    tasks_table,
    video_feature,
)
from crobo.data.lerobot_stats import aggregate, as_lists, episode_stats
from crobo.errors import ConfigError, DataError


@dataclass(frozen=True)
class VectorFeature:
    """A per-frame float32 column such as ``observation.state`` or ``action``: (size,) a frame,
    with an optional name per dimension (info.json's ``names``). Size 1 is a scalar column, as
    LeRobot stores a (1,) feature (``next.reward``)."""

    size: int
    names: tuple[str, ...] | None = None


class V3Writer:
    """A LeRobot v3.0 dataset written episode by episode (only one episode in memory).

    Args:
        root: the new dataset's folder (created).
        fps: frames per second (LeRobot's fps is an integer).
        cameras: {video key: (height, width)}.
        vectors: {column: VectorFeature}, e.g. observation.state, action, next.reward.
        task: the one task every episode is given.
        robot_type: written to info.json.
        codec: ``libsvtav1`` (AV1, LeRobot's default) or ``libx264``.
        keyint: frames between keyframes (LeRobot's ``g``, 2 by default); each episode also
            starts on one.
        crf: constant rate factor (LeRobot's default 30; lower is closer to the frames).
        episodes_per_file: episodes per video file (default: all in one).

    Leaving a ``with`` block on an error closes the files and writes no meta/info.json, so the
    folder is not a dataset; `close` writes the tables, the statistics and info.json last.
    """

    def __init__(
        self,
        root: str | Path,
        fps: int,
        cameras: Mapping[str, tuple[int, int]],
        vectors: Mapping[str, VectorFeature] | None = None,
        task: str = "",
        robot_type: str | None = None,
        codec: str = "libsvtav1",
        keyint: int = 2,
        crf: int = 30,
        episodes_per_file: int | None = None,
    ) -> None:
        if not cameras:
            raise ConfigError("a LeRobot dataset written by crobo needs at least one camera")
        if int(fps) != fps or fps <= 0:
            raise ConfigError(f"fps must be a positive integer (LeRobot's), got {fps}")
        self.root, self.fps, self.task = Path(root), int(fps), task
        self.cameras, self.vectors = dict(cameras), dict(vectors or {})
        self.robot_type, self.codec, self.keyint, self.crf = robot_type, codec, keyint, crf
        self.per_file = episodes_per_file
        self.root.mkdir(parents=True, exist_ok=True)
        self._videos: dict[str, VideoFile] = {}
        self._files = {key: -1 for key in self.cameras}  # the file number being written
        self._columns: dict[str, list[np.ndarray]] = {
            k: [] for k in [*self.vectors, *INDEX_COLUMNS]
        }
        self._episodes: list[dict] = []
        self._stats: list[dict] = []
        self._frames = 0

    def __enter__(self) -> V3Writer:
        return self

    def __exit__(self, kind, error, trace) -> None:
        if kind is None:
            self.close()
        else:
            for video in self._videos.values():
                video.close(flush=False)

    def _video(self, key: str) -> VideoFile:
        video = self._videos.get(key)
        if video is not None and (self.per_file is None or video.episodes < self.per_file):
            return video
        if video is not None:
            video.close()
        self._files[key] += 1
        n = self._files[key]
        name = V3_VIDEO_PATH.format(
            video_key=key, chunk_index=n // CHUNKS_SIZE, file_index=n % CHUNKS_SIZE
        )
        self._videos[key] = VideoFile(
            self.root / name, self.fps, self.cameras[key], self.codec, self.keyint, self.crf
        )
        return self._videos[key]

    def add_episode(
        self, frames: Mapping[str, np.ndarray], vectors: Mapping[str, np.ndarray] | None = None
    ) -> None:
        """frames {camera: (T, H, W, 3) uint8} and vectors {column: (T, size)} of one episode."""
        vectors = dict(vectors or {})
        e = len(self._episodes)
        if set(frames) != set(self.cameras) or set(vectors) != set(self.vectors):
            raise DataError(
                f"episode {e}: needs the cameras {sorted(self.cameras)} and the columns "
                f"{sorted(self.vectors)}, got {sorted(frames)} and {sorted(vectors)}"
            )
        length = len(next(iter(frames.values())))
        for key, f in frames.items():
            if f.shape != (length, *self.cameras[key], 3) or f.dtype != np.uint8:
                raise DataError(
                    f"episode {e}: {key} must be ({length}, {self.cameras[key][0]}, "
                    f"{self.cameras[key][1]}, 3) uint8, got {f.shape} {f.dtype}"
                )
        values = {}
        for key, v in vectors.items():
            values[key] = np.asarray(v, np.float32).reshape(len(v), -1)  # (T, D)
            if values[key].shape != (length, self.vectors[key].size):
                raise DataError(
                    f"episode {e}: {key} must be ({length}, {self.vectors[key].size}), got "
                    f"{np.shape(v)}"
                )
        steps = np.arange(length)
        values |= {
            "timestamp": (steps / self.fps).astype(np.float32)[:, None],
            "frame_index": steps[:, None],
            "episode_index": np.full((length, 1), e),
            "index": self._frames + steps[:, None],
            "task_index": np.zeros((length, 1), np.int64),
        }
        row: dict = {"episode_index": e, "tasks": [self.task], "length": length}
        row |= {"data/chunk_index": 0, "data/file_index": 0}
        row |= {"dataset_from_index": self._frames, "dataset_to_index": self._frames + length}
        for key, f in frames.items():
            video = self._video(key)
            n, start = self._files[key], video.frames
            video.add(f)
            row |= {
                f"videos/{key}/chunk_index": n // CHUNKS_SIZE,
                f"videos/{key}/file_index": n % CHUNKS_SIZE,
                f"videos/{key}/from_timestamp": start / self.fps,
                f"videos/{key}/to_timestamp": (start + length) / self.fps,
            }
        row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        stats = episode_stats(values, frames)
        for key, s in as_lists(stats).items():
            row |= {f"stats/{key}/{name}": value for name, value in s.items()}
        for key, v in values.items():
            self._columns[key].append(v)
        self._episodes.append(row)
        self._stats.append(stats)
        self._frames += length

    def _frame_table(self, pa):
        columns = {}
        for key, parts in self._columns.items():
            values = np.concatenate(parts)  # (N, D)
            if key in INDEX_COLUMNS:
                columns[key] = pa.array(values[:, 0].astype(INDEX_COLUMNS[key]))
            elif values.shape[1] == 1:
                columns[key] = pa.array(values[:, 0], pa.float32())
            else:  # LeRobot's (D,) feature: datasets' Sequence(length=D), a fixed-size list
                flat = pa.array(values.ravel(), pa.float32())
                columns[key] = pa.FixedSizeListArray.from_arrays(flat, values.shape[1])
        return pa.table(columns)

    def close(self) -> Path:
        """Finish the videos and write the tables, the statistics and meta/info.json."""
        if not self._episodes:
            raise DataError(f"{self.root}: no episode was added; a dataset needs at least one")
        for video in self._videos.values():
            video.close()
        self._videos = {}
        pa, pq = _parquet()
        table = self.root / V3_EPISODES_PATH.format(chunk_index=0, file_index=0)
        table.parent.mkdir(parents=True, exist_ok=True)
        keys = list(self._episodes[0])
        pq.write_table(pa.table({k: [_plain(r[k]) for r in self._episodes] for k in keys}), table)
        data = self.root / V3_DATA_PATH.format(chunk_index=0, file_index=0)
        data.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(self._frame_table(pa), data)
        pq.write_table(tasks_table(pa, [self.task]), self.root / "meta" / "tasks.parquet")
        stats = as_lists(aggregate(self._stats))
        (self.root / "meta" / "stats.json").write_text(json.dumps(stats, indent=4))
        features = {
            key: video_feature(size, self.fps, self.codec, self.keyint, self.crf)
            for key, size in self.cameras.items()
        }
        for key, ft in self.vectors.items():
            names = list(ft.names) if ft.names else None
            features[key] = {"dtype": "float32", "shape": [ft.size], "names": names}
        info = {
            "codebase_version": "v3.0",
            "robot_type": self.robot_type,
            "total_episodes": len(self._episodes),
            "total_frames": self._frames,
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": self.fps,
            "splits": {"train": f"0:{len(self._episodes)}"},
            "data_path": V3_DATA_PATH,
            "video_path": V3_VIDEO_PATH,
            "features": features | index_features(),
        }
        # last: until this file exists the folder is not a dataset to either reader
        (self.root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        return self.root


def _frame_rows(lengths: list[int], episodes: list[int], fps: int) -> dict[str, list]:
    rows: dict[str, list] = {k: [] for k in ("timestamp", "frame_index", "episode_index", "index")}
    index = 0
    for episode, length in zip(episodes, lengths):
        for k in range(length):
            rows["timestamp"].append(k / fps)
            rows["frame_index"].append(k)
            rows["episode_index"].append(episode)
            rows["index"].append(index)
            index += 1
    rows["task_index"] = [0] * index
    return rows


def write_dataset(
    root: str | Path,
    episodes: Sequence[Mapping[str, np.ndarray]],
    fps: int = 30,
    version: str = "v3.0",
    codec: str = "libsvtav1",
    keyint: int = 2,
    crf: int = 30,
    episodes_per_file: int | None = None,
    task: str = "",
    robot_type: str | None = None,
) -> Path:
    """Write frames held in memory as a LeRobot dataset: videos, ``meta/info.json``, the episode
    metadata (v3.0: ``meta/episodes/...parquet``; v2.1: ``meta/episodes.jsonl``), tasks and the
    frame table (timestamp, frame_index, episode_index, index, task_index; no state or action).

    Args:
        root: the new dataset's folder.
        episodes: per episode, {video key: (T, H, W, 3) uint8 frames}, the same keys and T
            for every camera of an episode.
        fps: frames per second.
        version: ``v3.0`` (episodes share files; `V3Writer`) or ``v2.1`` (one file per episode).
        codec, keyint, crf, episodes_per_file, task, robot_type: as `V3Writer`'s.
    """
    if version not in VERSIONS:
        raise ConfigError(f"version '{version}' is not one of {', '.join(VERSIONS)}")
    if not episodes:
        raise DataError("write_dataset needs at least one episode")
    keys = list(episodes[0])
    lengths = []
    for e, episode in enumerate(episodes):
        if list(episode) != keys or len({len(f) for f in episode.values()}) != 1:
            raise DataError(f"episode {e}: needs the keys {keys}, each with the same frame count")
        lengths.append(len(episode[keys[0]]))
    root = Path(root)
    if version == "v3.0":
        cameras = {key: episodes[0][key].shape[1:3] for key in keys}
        with V3Writer(
            root, fps, cameras, None, task, robot_type, codec, keyint, crf, episodes_per_file
        ) as out:
            for episode in episodes:
                out.add_episode(episode)
        return root
    pa, pq = _parquet()
    ids = list(range(len(episodes)))
    for e, episode in enumerate(episodes):
        for key in keys:
            name = V2_VIDEO_PATH.format(
                episode_chunk=e // CHUNKS_SIZE, video_key=key, episode_index=e
            )
            encode(root / name, [episode[key]], fps, codec, keyint, crf)
        data = root / V2_DATA_PATH.format(episode_chunk=e // CHUNKS_SIZE, episode_index=e)
        data.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(_frame_rows([lengths[e]], [e], fps)), data)
    meta = root / "meta"
    meta.mkdir(parents=True, exist_ok=True)
    lines = [{"episode_index": e, "tasks": [task], "length": n} for e, n in zip(ids, lengths)]
    (meta / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    (meta / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": task}) + "\n")
    features = {key: video_feature(episodes[0][key].shape[1:3], fps, codec) for key in keys}
    info = {
        "codebase_version": version,
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": sum(lengths),
        "total_tasks": 1,
        "total_videos": len(episodes) * len(keys),
        "total_chunks": 1 + ids[-1] // CHUNKS_SIZE,
        "chunks_size": CHUNKS_SIZE,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": V2_DATA_PATH,
        "video_path": V2_VIDEO_PATH,
        "features": features | index_features(),
    }
    (meta / "info.json").write_text(json.dumps(info, indent=4))
    return root


def _plain(value):
    """numpy scalars as Python numbers, for pyarrow's type inference."""
    return value.item() if isinstance(value, np.generic) else value
