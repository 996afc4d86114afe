"""Clip sources made of still images: folders of numbered frames (DAVIS, MOSEv2) and images."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from crobo.data.clip_source import PathClips
from crobo.data.files import IMAGE_EXTENSIONS, list_files, load_rgb, need_dir
from crobo.data.video import draw_targets
from crobo.errors import ConfigError, DataError

GAP_UNITS = ("frames", "seconds")


class FrameFolderSource:
    """Clips stored as folders of numbered frames (DAVIS, MOSEv2 and the like).

    ``root`` may be a DAVIS root (``JPEGImages/480p/<video>/00000.jpg``), a MOSE root
    (``JPEGImages/<video>/00000.jpg``) or any folder whose sub-folders hold frames; each
    folder that directly holds images is one clip, frames in file-name order.
    """

    def __init__(
        self, root: str | Path, fps: float | None = None, gap_unit: str = "frames"
    ) -> None:
        root = need_dir(root, "frame")
        if gap_unit not in GAP_UNITS:
            raise ConfigError(f"gap_unit '{gap_unit}' is not valid; valid: {', '.join(GAP_UNITS)}")
        if gap_unit == "seconds" and not fps:
            raise ConfigError(
                "frame folders have no frame rate, so a gap in seconds cannot be converted: "
                "use gap_unit 'frames' (or FrameFolderSource(root, fps=...) from Python)"
            )
        base = next(
            (b for b in (root / "JPEGImages" / "480p", root / "JPEGImages") if b.is_dir()), root
        )
        frames: dict[str, list[str]] = {}
        for path in list_files(base, IMAGE_EXTENSIONS):
            frames.setdefault(str(path.parent), []).append(str(path))
        if not frames:
            raise DataError(
                f"no frame folders (sub-folders of {', '.join(IMAGE_EXTENSIONS)} files) under "
                f"{base}"
            )
        self.folders = sorted(frames)
        self._frames = [sorted(frames[f]) for f in self.folders]
        self.fps, self.gap_unit = fps, gap_unit

    def __len__(self) -> int:
        return len(self.folders)

    @property
    def frame_files(self) -> list[list[str]]:
        """Per clip (folder), its frame files in order."""
        return self._frames

    def describe(self, index: int) -> str:
        return self.folders[index]

    def read(
        self, index: int, rng: np.random.Generator, count: int, gap: tuple[int, int] | None
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        files = self._frames[index]
        if gap is not None and self.gap_unit == "seconds":
            gap = (round(gap[0] * self.fps), round(gap[1] * self.fps))
        pairs = draw_targets(len(files), rng, count, gap, self.folders[index])
        loaded = {i: load_rgb(files[i]) for pair in pairs for i in pair if i is not None}
        return [(loaded[a], loaded[b] if b is not None else None) for a, b in pairs]

    def summary(self) -> dict[str, int]:
        return {"clips": len(self)}


class ImageFolderSource(PathClips):
    """Still images under ``root`` (recursive): for single-frame targets (crops) only."""

    def __init__(self, root: str | Path) -> None:
        root = need_dir(root, "image")
        self.paths = [str(p) for p in list_files(root, IMAGE_EXTENSIONS)]
        if not self.paths:
            raise DataError(
                f"no images ({', '.join(IMAGE_EXTENSIONS)}) under {root}; check data.path"
            )
        self.root = root

    def read(
        self, index: int, rng: np.random.Generator, count: int, gap: tuple[int, int] | None
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        if gap is not None:
            raise ConfigError(
                f"the image source ({self.root}) holds still images: it has no later "
                "frames, so it only serves single-frame targets (crop); use a video or "
                "frame-folder source for time-based targets"
            )
        image = load_rgb(self.paths[index])
        # The same decoded image serves every repeated sample; views must not write into it.
        image.flags.writeable = False
        return [(image, None) for _ in range(count)]

    def summary(self) -> dict[str, int]:
        return {"clips": len(self)}
