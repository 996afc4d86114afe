"""Small synthetic videos and frame folders for the data tests: frame i is a flat grey of level 4 *
i."""

from __future__ import annotations

from pathlib import Path

import numpy as np

CODECS = {
    ".mp4": "libx264",
    ".mkv": "libx264",
    ".mov": "libx264",
    ".avi": "mpeg4",
    ".webm": "libvpx",
}


def frame_level(frame: np.ndarray) -> int:
    """The frame index a synthetic frame encodes (its mean grey level / 4)."""
    return int(round(float(frame.mean()) / 4))


def write_video(
    path: Path, frames: int = 40, size: tuple[int, int] = (64, 48), fps: int = 25, keyint: int = 8
) -> Path:
    """Write a clip whose frame i is grey level 4 * i (so tests can read indices back)."""
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as out:
        stream = out.add_stream(CODECS[path.suffix.lower()], rate=fps)
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.codec_context.gop_size = keyint
        stream.bit_rate = 4_000_000  # near-lossless, so grey levels survive mpeg4 and vp8
        if CODECS[path.suffix.lower()] == "libx264":
            stream.options = {
                "preset": "ultrafast",
                "crf": "10",
                "x264-params": f"keyint={keyint}:min-keyint={keyint}:scenecut=0",
            }
        for i in range(frames):
            image = np.full((size[1], size[0], 3), 4 * i % 256, np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def write_frames(folder: Path, n: int, size: tuple[int, int] = (32, 24)) -> None:
    """A folder of numbered PNG frames; frame i is grey level 4 * i."""
    from PIL import Image

    folder.mkdir(parents=True)
    for i in range(n):
        Image.fromarray(np.full((size[1], size[0], 3), 4 * i, np.uint8)).save(
            folder / f"{i:05d}.png"
        )
