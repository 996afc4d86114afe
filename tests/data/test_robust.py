from pathlib import Path

import numpy as np
import pytest
from synthetic_videos import frame_level, write_frames, write_video

from crobo.data.clip_source import BadDataWarning
from crobo.data.robust import RobustSource
from crobo.data.sources import DataConfig, build_source
from crobo.data.video import BadClipError
from crobo.errors import DataError


def _broken_folder(tmp_path: Path, good: int) -> Path:
    for i in range(good):
        write_video(tmp_path / f"good{i}.mp4", frames=20)
    (tmp_path / "empty.mp4").write_bytes(b"")
    (tmp_path / "text.avi").write_text("not a video")
    data = (tmp_path / "good0.mp4").read_bytes()
    (tmp_path / "truncated.mp4").write_bytes(data[: len(data) // 2])
    write_video(tmp_path / "short.mkv", frames=3)
    return tmp_path


def test_robust_source_skips_each_broken_clip_once_and_counts_it(tmp_path: Path) -> None:
    root = _broken_folder(tmp_path, good=36)
    source = build_source(DataConfig(source="video_folder", path=str(root), max_bad_fraction=0.2))
    assert len(source) == 40
    rng = np.random.default_rng(0)
    with pytest.warns(BadDataWarning) as caught:
        for _ in range(3):
            for index in range(len(source)):
                [(frame, later)] = source.read(index, rng, 1, (4, 8))
                assert 4 <= frame_level(later) - frame_level(frame) <= 8
    named = sorted(Path(str(w.message).split(": ")[1]).name for w in caught)
    assert named == ["empty.mp4", "short.mkv", "text.avi", "truncated.mp4"]
    summary = source.summary()
    assert summary["bad"] == 4 and summary["clips"] == 40
    assert summary["empty"] == 1 and summary["too_short"] == 1 and summary["unreadable"] == 2


def test_replacement_draw_is_deterministic(tmp_path: Path) -> None:
    root = _broken_folder(tmp_path, good=36)
    results = []
    for _ in range(2):
        source = build_source(
            DataConfig(source="video_folder", path=str(root), max_bad_fraction=0.5)
        )
        index = next(i for i in range(len(source)) if source.describe(i).endswith("empty.mp4"))
        with pytest.warns(BadDataWarning):
            [(frame, _)] = source.read(index, np.random.default_rng(5), 1, None)
        results.append(frame)
    assert np.array_equal(*results)


def test_too_many_broken_clips_stop_with_a_summary(tmp_path: Path) -> None:
    root = _broken_folder(tmp_path, good=4)
    source = build_source(DataConfig(source="video_folder", path=str(root), max_bad_fraction=0.1))
    with pytest.warns(BadDataWarning), pytest.raises(DataError, match="too much broken data"):
        for index in range(len(source)):
            source.read(index, np.random.default_rng(index), 1, None)


def test_nothing_readable_fails_at_once(tmp_path: Path) -> None:
    (tmp_path / "a.mp4").write_bytes(b"")
    source = build_source(
        DataConfig(source="video_folder", path=str(tmp_path), max_bad_fraction=1.0)
    )
    with pytest.warns(BadDataWarning), pytest.raises(DataError, match="no clip of 1 is readable"):
        source.read(0, np.random.default_rng(0), 1, None)


def test_unreadable_frame_in_a_frame_folder(tmp_path: Path) -> None:
    for name in ("a", "b", "c", "d", "e"):
        write_frames(tmp_path / name, 3)
    (tmp_path / "c" / "00002.png").write_bytes(b"\x89PNG broken")  # every gap-2 pair needs it
    source = RobustSource(
        build_source(DataConfig(source="frames", path=str(tmp_path))).source, max_bad_fraction=0.5
    )
    with pytest.warns(BadDataWarning, match="00002.png"):
        for index in range(len(source)):
            source.read(index, np.random.default_rng(0), 1, (2, 2))
    assert source.summary()["unreadable_image"] == 1


class _Stub:
    """A source whose clips with index % every == 0 are broken (no files needed)."""

    def __init__(self, n: int, every: int) -> None:
        self.n, self.every = n, every

    def __len__(self) -> int:
        return self.n

    def describe(self, index: int) -> str:
        return f"clip{index}"

    def read(self, index, rng, count, gap):
        if index % self.every == 0:
            raise BadClipError(f"clip{index}", "decode_error", "stub")
        return [(np.full((2, 2, 3), index, np.int32), None)] * count


def test_bad_share_is_estimated_from_the_clips_a_worker_reads() -> None:
    """A worker that reads a quarter of 2,000 clips, 1 in 5 broken, stops in its first epoch."""
    share = [int(i) for i in np.random.default_rng(1).permutation(2000)[:500]]
    source = RobustSource(_Stub(2000, every=5), max_bad_fraction=0.1)
    with pytest.warns(BadDataWarning), pytest.raises(DataError, match="clips read so far"):
        for index in share:
            source.read(index, np.random.default_rng(index), 1, None)
    assert len(source.seen) < 100
    fine = RobustSource(_Stub(2000, every=20), max_bad_fraction=0.1)
    with pytest.warns(BadDataWarning):
        for index in share:
            [(frame, _)] = fine.read(index, np.random.default_rng(index), 1, None)
            assert frame[0, 0, 0] % 20 != 0
    assert 0.03 < fine.summary()["bad"] / len(fine.seen) < 0.07
