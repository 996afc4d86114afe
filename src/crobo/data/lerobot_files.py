"""The pieces of a LeRobot dataset's files that crobo's writer (`crobo.data.lerobot_writer`)
writes as LeRobot 0.6.1 does (lerobot/datasets/utils.py, video_utils.py, io_utils.py): an mp4
of episodes one after another, a video's and the index columns' entries in info.json, and
meta/tasks.parquet.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from crobo.data.lerobot import CODEC_NAMES
from crobo.data.video import _import_av

# The columns LeRobot adds to every dataset (DEFAULT_FEATURES), in its order.
INDEX_COLUMNS = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}


class VideoFile:
    """One mp4 being written: episodes appended one after another, each from a keyframe."""

    def __init__(
        self, path: Path, fps: int, size: tuple[int, int], codec: str, keyint: int, crf: int
    ):
        av = _import_av()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.out = av.open(str(path), "w")
        self.stream = self.out.add_stream(codec, rate=fps)
        self.stream.height, self.stream.width = size
        self.stream.pix_fmt = "yuv420p"
        self.stream.codec_context.gop_size = keyint
        self.stream.options = {"crf": str(crf)} | ({"preset": "12"} if codec == "libsvtav1" else {})
        self.frames = 0  # written so far: the next episode starts at frame self.frames
        self.episodes = 0

    def add(self, frames: np.ndarray) -> None:
        import av
        from av.video.frame import PictureType

        for k, image in enumerate(frames):  # (H, W, 3) uint8
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            if k == 0:
                frame.pict_type = PictureType.I  # LeRobot encodes episodes one by one
            for packet in self.stream.encode(frame):
                self.out.mux(packet)
        self.frames += len(frames)
        self.episodes += 1

    def close(self, flush: bool = True) -> None:
        if flush:
            for packet in self.stream.encode():
                self.out.mux(packet)
        self.out.close()


def encode(path: Path, episodes: list[np.ndarray], fps: int, codec: str, keyint: int, crf: int):
    """One mp4 holding the episodes one after another, each starting on a keyframe."""
    video = VideoFile(path, fps, episodes[0].shape[1:3], codec, keyint, crf)
    for frames in episodes:
        video.add(frames)
    video.close()


def video_feature(
    size: tuple[int, int], fps: int, codec: str, keyint: int | None = None, crf: int | None = None
) -> dict:
    """A video's entry in info.json's features; with `keyint` and `crf`, the encoder settings
    LeRobot 0.6.1 records beside what it probes from the file (get_video_info)."""
    height, width = size
    info = {
        "video.height": height,
        "video.width": width,
        "video.codec": CODEC_NAMES.get(codec, codec),
        "video.pix_fmt": "yuv420p",
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": False,
    }
    if keyint is not None:
        info |= {"video.g": keyint, "video.crf": crf}
        info |= {"video.preset": 12} if codec == "libsvtav1" else {}
    info["is_depth_map"] = False
    return {
        "dtype": "video",
        "shape": [height, width, 3],
        "names": ["height", "width", "channels"],
        "info": info,
    }


def index_features() -> dict:
    return {k: {"dtype": t, "shape": [1], "names": None} for k, t in INDEX_COLUMNS.items()}


def tasks_table(pa, tasks: list[str]):
    """meta/tasks.parquet: LeRobot writes a pandas frame indexed by the task string."""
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
    table = pa.table({"task_index": list(range(len(tasks))), "task": tasks})
    return table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
