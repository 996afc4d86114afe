from pathlib import Path

import av
import numpy as np
import pytest
from synthetic_videos import frame_level, write_video

from crobo.data.video import BadClipError, VideoReader, draw_targets, sample_clip

ISCC = Path(__import__("iscc_samples").__file__).parent / "files" / "video"


def _sequential(path: Path, reader: VideoReader) -> dict[int, np.ndarray]:
    with av.open(str(path)) as container:
        return {
            reader._index_of(f): f.to_ndarray(format="rgb24") for f in container.decode(video=0)
        }


@pytest.mark.parametrize("name", ["demo.mp4", "demo.avi", "demo.mkv", "demo.webm"])
def test_random_access_matches_sequential_decode_on_a_real_clip(name: str) -> None:
    """The iscc-samples clip (60 s, 176x144, 24 fps, irregular keyframes): seeking is exact."""
    path = ISCC / name
    with VideoReader(path) as video:
        reference = _sequential(path, video)
        assert video.num_frames >= 1440 and (video.width, video.height) == (176, 144)
        wanted = [1, 7, 100, 101, 133, 720, 1000, 1004, 1300, 1440]
        got = video.frames_at(wanted)
    for index in wanted:
        expected = reference.get(index, reference[min(i for i in reference if i >= index)])
        assert np.array_equal(got[index], expected), f"{name} frame {index}"


def test_close_partner_is_decoded_without_a_second_seek(tmp_path: Path, monkeypatch) -> None:
    path = write_video(tmp_path / "clip.mp4", frames=60, keyint=30)
    seeks = []
    original = VideoReader._seek
    monkeypatch.setattr(VideoReader, "_seek", lambda self, i: (seeks.append(i), original(self, i)))
    with VideoReader(path, keyint=30) as video:
        frames = video.frames_at([2, 9])  # same keyframe group: one seek
        assert len(seeks) == 1
        frames.update(video.frames_at([45]))  # the next group: a second seek
        assert len(seeks) == 2
    assert [frame_level(frames[i]) for i in (2, 9, 45)] == [2, 9, 45]


def test_keyframes_come_from_the_mp4_index(tmp_path: Path, monkeypatch) -> None:
    path = write_video(tmp_path / "clip.mp4", frames=60, keyint=10)
    seeks = []
    original = VideoReader._seek
    monkeypatch.setattr(VideoReader, "_seek", lambda self, i: (seeks.append(i), original(self, i)))
    with VideoReader(path) as video:
        assert list(video._keyframes()) == [0, 10, 20, 30, 40, 50]
        frames = video.frames_at([3, 9, 12, 25])  # 3 -> 9 decode on, 12 decode on, 25 seek to 20
    assert len(seeks) == 2
    assert [frame_level(frames[i]) for i in (3, 9, 12, 25)] == [3, 9, 12, 25]


def test_learns_the_keyframe_interval_without_an_index(tmp_path: Path) -> None:
    path = write_video(tmp_path / "clip.mkv", frames=60, keyint=10)  # Matroska: sparse cues only
    with VideoReader(path) as video:
        assert video._keyframes() is None
        video.frames_at([0, 25])
        assert video._gop == 10
        assert video.info(exact=True).keyint == 10


def test_sample_clip_returns_rgb_pairs_at_the_gap(tmp_path: Path) -> None:
    path = write_video(tmp_path / "clip.mkv", frames=30, size=(40, 24))
    rng = np.random.default_rng(3)
    samples = sample_clip(path, rng, count=3, gap=(5, 8))
    for frame, later in samples:
        assert frame.shape == later.shape == (24, 40, 3) and frame.dtype == np.uint8
        assert 5 <= frame_level(later) - frame_level(frame) <= 8


def test_draw_targets_stays_inside_the_clip() -> None:
    rng = np.random.default_rng(0)
    for first, later in draw_targets(10, rng, 200, (2, 30)):
        assert 0 <= first < later <= 9 and later - first >= 2
    assert all(b is None for _, b in draw_targets(10, rng, 5, None))
    with pytest.raises(BadClipError) as err:
        draw_targets(4, rng, 1, (4, 8), "short.mp4")
    assert err.value.reason == "too_short" and "short.mp4" in str(err.value)


def _broken(tmp_path: Path, kind: str) -> Path:
    good = write_video(tmp_path / "good.mp4", frames=40)
    data = good.read_bytes()
    path = tmp_path / f"{kind}.mp4"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("this is not a video\n" * 50)
    elif kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "garbage":
        noise = np.random.default_rng(0).integers(0, 256, len(data) // 4, dtype=np.uint8).tobytes()
        cut = len(data) // 3
        path.write_bytes(data[:cut] + noise + data[cut + len(noise) :])
    return path


@pytest.mark.parametrize(
    "kind,reasons",
    [
        ("empty", {"empty"}),
        ("text", {"unreadable"}),
        ("truncated", {"unreadable", "truncated"}),
        ("garbage", {"decode_error", "truncated"}),
    ],
)
def test_broken_files_raise_bad_clip_error_naming_the_file(
    tmp_path: Path, kind: str, reasons: set
) -> None:
    path = _broken(tmp_path, kind)
    with pytest.raises(BadClipError) as err:
        with VideoReader(path) as video:
            video.frames_at(list(range(video.num_frames)))
    assert err.value.reason in reasons and str(path) in str(err.value)


def test_missing_file_is_a_bad_clip(tmp_path: Path) -> None:
    with pytest.raises(BadClipError) as err:
        VideoReader(tmp_path / "nope.mp4")
    assert err.value.reason == "missing"


def test_bad_clip_error_survives_pickling() -> None:
    import pickle

    err = pickle.loads(pickle.dumps(BadClipError("x.mp4", "truncated", "ends early")))
    assert (err.path, err.reason) == ("x.mp4", "truncated") and "ends early" in str(err)
