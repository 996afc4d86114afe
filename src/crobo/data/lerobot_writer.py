"""LeRobot datasets written from arrays, in the v3.0 and v2.1 layouts that `crobo.data.lerobot`
reads (and LeRobot writes): the videos (each episode starting on a keyframe), meta/info.json,
the episode table, the tasks file and a frame table without state or actions. For tests and for
converting crobo's own demonstrations.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from crobo.data.lerobot import (
    CHUNKS_SIZE,
    CODEC_NAMES,
    V2_DATA_PATH,
    V2_VIDEO_PATH,
    V3_DATA_PATH,
    V3_EPISODES_PATH,
    V3_VIDEO_PATH,
    VERSIONS,
    _parquet,
)
from crobo.data.video import _import_av
from crobo.errors import ConfigError, DataError


def _encode(path: Path, episodes: list[np.ndarray], fps: int, codec: str, keyint: int, crf: int):
    """One mp4 holding the episodes one after another, each starting on a keyframe."""
    av = _import_av()
    from av.video.frame import PictureType

    path.parent.mkdir(parents=True, exist_ok=True)
    height, width = episodes[0].shape[1:3]
    with av.open(str(path), "w") as out:
        stream = out.add_stream(codec, rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.codec_context.gop_size = keyint
        stream.options = {"crf": str(crf)} | ({"preset": "12"} if codec == "libsvtav1" else {})
        for frames in episodes:
            for k, image in enumerate(frames):
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
                if k == 0:
                    frame.pict_type = PictureType.I  # LeRobot encodes episodes one by one
                for packet in stream.encode(frame):
                    out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def _features(episode: Mapping[str, np.ndarray], fps: int, codec: str) -> dict:
    features = {}
    for key, frames in episode.items():
        height, width = frames.shape[1:3]
        features[key] = {
            "dtype": "video",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": height,
                "video.width": width,
                "video.codec": CODEC_NAMES.get(codec, codec),
                "video.pix_fmt": "yuv420p",
                "video.is_depth_map": False,
                "video.fps": fps,
                "video.channels": 3,
                "has_audio": False,
            },
        }
    for key, dtype in [
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ]:
        features[key] = {"dtype": dtype, "shape": [1], "names": None}
    return features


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
    """Write frames as a LeRobot dataset: videos, ``meta/info.json``, the episode metadata
    (v3.0: ``meta/episodes/...parquet``; v2.1: ``meta/episodes.jsonl``), tasks and the frame
    table (timestamp, frame_index, episode_index, index, task_index; no state or action).

    Args:
        root: the new dataset's folder.
        episodes: per episode, {video key: (T, H, W, 3) uint8 frames}, the same keys and T
            for every camera of an episode.
        fps: frames per second.
        version: ``v3.0`` (episodes share files) or ``v2.1`` (one file per episode).
        codec: ``libsvtav1`` (AV1, LeRobot's default) or ``libx264``.
        keyint: frames between keyframes (LeRobot's ``g``, 2 by default); each episode also
            starts on one.
        crf: constant rate factor (LeRobot's default 30; lower is closer to the frames).
        episodes_per_file: v3.0: episodes per video file (default: all in one).
        task: the one task every episode is given.
        robot_type: written to info.json.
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
    pa, pq = _parquet()
    ids = list(range(len(episodes)))
    info = {
        "codebase_version": version,
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": sum(lengths),
        "total_tasks": 1,
    }
    tasks = [task]
    if version == "v2.1":
        info |= {
            "total_videos": len(episodes) * len(keys),
            "total_chunks": 1 + ids[-1] // CHUNKS_SIZE,
            "chunks_size": CHUNKS_SIZE,
        }
        for e, episode in enumerate(episodes):
            for key in keys:
                name = V2_VIDEO_PATH.format(
                    episode_chunk=e // CHUNKS_SIZE, video_key=key, episode_index=e
                )
                _encode(root / name, [episode[key]], fps, codec, keyint, crf)
            data = root / V2_DATA_PATH.format(episode_chunk=e // CHUNKS_SIZE, episode_index=e)
            data.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.table(_frame_rows([lengths[e]], [e], fps)), data)
        meta = root / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        lines = [{"episode_index": e, "tasks": tasks, "length": n} for e, n in zip(ids, lengths)]
        (meta / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
        (meta / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": task}) + "\n")
        paths = {"data_path": V2_DATA_PATH, "video_path": V2_VIDEO_PATH}
    else:
        per_file = episodes_per_file or len(episodes)
        rows: dict[str, list] = {
            "episode_index": ids,
            "tasks": [tasks] * len(ids),
            "length": lengths,
            "data/chunk_index": [0] * len(ids),
            "data/file_index": [0] * len(ids),
            "dataset_from_index": list(np.cumsum([0] + lengths[:-1])),
            "dataset_to_index": list(np.cumsum(lengths)),
        }
        for key in keys:
            chunk, file, start = [], [], []
            for first in range(0, len(episodes), per_file):
                group = list(range(first, min(first + per_file, len(episodes))))
                n = first // per_file
                name = V3_VIDEO_PATH.format(
                    video_key=key, chunk_index=n // CHUNKS_SIZE, file_index=n % CHUNKS_SIZE
                )
                _encode(root / name, [episodes[e][key] for e in group], fps, codec, keyint, crf)
                chunk += [n // CHUNKS_SIZE] * len(group)
                file += [n % CHUNKS_SIZE] * len(group)
                start += list(np.cumsum([0] + [lengths[e] for e in group[:-1]]))
            rows[f"videos/{key}/chunk_index"] = chunk
            rows[f"videos/{key}/file_index"] = file
            rows[f"videos/{key}/from_timestamp"] = [s / fps for s in start]
            rows[f"videos/{key}/to_timestamp"] = [(s + n) / fps for s, n in zip(start, lengths)]
        rows["meta/episodes/chunk_index"] = [0] * len(ids)
        rows["meta/episodes/file_index"] = [0] * len(ids)
        table = root / V3_EPISODES_PATH.format(chunk_index=0, file_index=0)
        table.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table({k: [_plain(v) for v in vs] for k, vs in rows.items()}), table)
        data = root / V3_DATA_PATH.format(chunk_index=0, file_index=0)
        data.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(_frame_rows(lengths, ids, fps)), data)
        # LeRobot writes tasks as a pandas frame indexed by the task string
        pandas_meta = {
            "index_columns": ["task"],
            "column_indexes": [],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                 "numpy_type": "int64", "metadata": None},
                {"name": "task", "field_name": "task", "pandas_type": "unicode",
                 "numpy_type": "object", "metadata": None},
            ],
        }  # fmt: skip
        tasks_table = pa.table({"task_index": [0], "task": [task]}).replace_schema_metadata(
            {"pandas": json.dumps(pandas_meta)}
        )
        pq.write_table(tasks_table, root / "meta" / "tasks.parquet")
        info |= {
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
        }
        paths = {"data_path": V3_DATA_PATH, "video_path": V3_VIDEO_PATH}
    info |= {"fps": fps, "splits": {"train": f"0:{len(episodes)}"}, **paths}
    info["features"] = _features(episodes[0], fps, codec)
    (root / "meta").mkdir(parents=True, exist_ok=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return root


def _plain(value):
    """numpy scalars as Python numbers, for pyarrow's type inference."""
    return value.item() if isinstance(value, np.generic) else value
