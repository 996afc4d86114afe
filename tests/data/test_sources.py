from pathlib import Path

import numpy as np
import pytest
from synthetic_videos import frame_level, write_video

from crobo.data.sources import (SOURCE_KINDS, BadDataWarning, ClipSource, RobustSource, VideoFolderSource,
                                build_source)
from crobo.errors import ConfigError, DataError


def test_video_folder_finds_all_containers_recursively(tmp_path: Path) -> None:
    for name in ["a.mp4", "sub/b.avi", "sub/deeper/c.mkv", "d.webm", "e.MOV"]:
        write_video(tmp_path / name, frames=20)
    (tmp_path / "notes.txt").write_text("not a clip")
    source = VideoFolderSource(tmp_path)
    assert isinstance(source, ClipSource)
    assert len(source) == 5
    assert [Path(source.describe(i)).name for i in range(5)] == ["a.mp4", "d.webm", "e.MOV", "b.avi", "c.mkv"]
    rng = np.random.default_rng(0)
    for i in range(len(source)):
        [(frame, later)] = source.read(i, rng, 1, (3, 5))
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
        assert 3 <= frame_level(later) - frame_level(frame) <= 5, source.describe(i)


def test_read_repeated_samples_and_no_gap(tmp_path: Path) -> None:
    write_video(tmp_path / "clip.mp4", frames=60, keyint=8)
    source = build_source("video_folder", tmp_path)
    samples = source.read(0, np.random.default_rng(1), 4, (10, 20))
    assert len(samples) == 4
    for frame, later in samples:
        assert 10 <= frame_level(later) - frame_level(frame) <= 20
    singles = source.read(0, np.random.default_rng(1), 3, None)
    assert all(later is None for _, later in singles)


def test_reads_are_deterministic_in_the_rng(tmp_path: Path) -> None:
    write_video(tmp_path / "clip.mp4", frames=50)
    source = build_source("video_folder", tmp_path)
    a = source.read(0, np.random.default_rng([7, 0, 3]), 2, (2, 9))
    b = source.read(0, np.random.default_rng([7, 0, 3]), 2, (2, 9))
    for (fa, la), (fb, lb) in zip(a, b):
        assert np.array_equal(fa, fb) and np.array_equal(la, lb)


def test_gap_in_seconds_uses_the_frame_rate(tmp_path: Path) -> None:
    write_video(tmp_path / "clip.mp4", frames=50, fps=20)
    source = build_source("video_folder", tmp_path, gap_unit="seconds")
    for frame, later in source.read(0, np.random.default_rng(2), 5, (0.5, 0.5)):
        assert frame_level(later) - frame_level(frame) == 10


def test_build_source_rejects_unknown_kind_listing_valid_ones(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        build_source("youtube", tmp_path)
    for kind in SOURCE_KINDS:
        assert kind in str(err.value)


def test_empty_or_missing_folder_fails_with_the_path(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no readable video files"):
        build_source("video_folder", tmp_path)
    with pytest.raises(DataError, match="does not exist"):
        build_source("video_folder", tmp_path / "nope")


def test_list_file_paths_are_relative_to_the_list(tmp_path: Path) -> None:
    write_video(tmp_path / "videos" / "a.mp4", frames=12)
    write_video(tmp_path / "videos" / "b.mp4", frames=12)
    listing = tmp_path / "lists" / "train.txt"
    listing.parent.mkdir()
    listing.write_text(f"# clips\n../videos/a.mp4\n\n{tmp_path / 'videos' / 'b.mp4'}\n../videos/gone.mp4\n")
    with pytest.warns(BadDataWarning, match="1 files listed .* missing"):
        source = build_source("list", listing)
    assert len(source) == 2
    assert source.summary()["missing"] == 1
    assert source.read(1, np.random.default_rng(0), 1, None)[0][0].shape == (48, 64, 3)
