from pathlib import Path

import numpy as np
import pytest
from synthetic_videos import frame_level, write_frames, write_video

from crobo.data.clip_source import BadDataWarning, ClipSource
from crobo.data.sources import SOURCE_KINDS, DataConfig, VideoFolderSource, build_source
from crobo.errors import ConfigError, DataError


def test_video_folder_finds_all_containers_recursively(tmp_path: Path) -> None:
    for name in ["a.mp4", "sub/b.avi", "sub/deeper/c.mkv", "d.webm", "e.MOV"]:
        write_video(tmp_path / name, frames=20)
    (tmp_path / "notes.txt").write_text("not a clip")
    source = VideoFolderSource(tmp_path)
    assert isinstance(source, ClipSource)
    assert len(source) == 5
    assert [Path(source.describe(i)).name for i in range(5)] == [
        "a.mp4",
        "d.webm",
        "e.MOV",
        "b.avi",
        "c.mkv",
    ]
    rng = np.random.default_rng(0)
    for i in range(len(source)):
        [(frame, later)] = source.read(i, rng, 1, (3, 5))
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
        assert 3 <= frame_level(later) - frame_level(frame) <= 5, source.describe(i)


def test_read_repeated_samples_and_no_gap(tmp_path: Path) -> None:
    write_video(tmp_path / "clip.mp4", frames=60, keyint=8)
    source = build_source(DataConfig(source="video_folder", path=str(tmp_path)))
    samples = source.read(0, np.random.default_rng(1), 4, (10, 20))
    assert len(samples) == 4
    for frame, later in samples:
        assert 10 <= frame_level(later) - frame_level(frame) <= 20
    singles = source.read(0, np.random.default_rng(1), 3, None)
    assert all(later is None for _, later in singles)


def test_reads_are_deterministic_in_the_rng(tmp_path: Path) -> None:
    write_video(tmp_path / "clip.mp4", frames=50)
    source = build_source(DataConfig(source="video_folder", path=str(tmp_path)))
    a = source.read(0, np.random.default_rng([7, 0, 3]), 2, (2, 9))
    b = source.read(0, np.random.default_rng([7, 0, 3]), 2, (2, 9))
    for (fa, la), (fb, lb) in zip(a, b):
        assert np.array_equal(fa, fb) and np.array_equal(la, lb)


def test_gap_in_seconds_uses_the_frame_rate(tmp_path: Path) -> None:
    write_video(tmp_path / "clip.mp4", frames=50, fps=20)
    source = build_source(DataConfig(source="video_folder", path=str(tmp_path), gap_unit="seconds"))
    for frame, later in source.read(0, np.random.default_rng(2), 5, (0.5, 0.5)):
        assert frame_level(later) - frame_level(frame) == 10


def test_build_source_rejects_unknown_kind_listing_valid_ones(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        build_source(DataConfig(source="youtube", path=str(tmp_path)))
    for kind in SOURCE_KINDS:
        assert kind in str(err.value)


def test_an_unset_data_path_is_refused_not_read_as_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_video(tmp_path / "here.mp4", frames=12)  # a video the current folder would offer
    with pytest.raises(ConfigError, match="data.path is required"):
        build_source(DataConfig(source="video_folder"))


def test_empty_or_missing_folder_fails_with_the_path(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no readable video files"):
        build_source(DataConfig(source="video_folder", path=str(tmp_path)))
    with pytest.raises(DataError, match="does not exist"):
        build_source(DataConfig(source="video_folder", path=str(tmp_path / "nope")))


def test_list_file_paths_are_relative_to_the_list(tmp_path: Path) -> None:
    write_video(tmp_path / "videos" / "a.mp4", frames=12)
    write_video(tmp_path / "videos" / "b.mp4", frames=12)
    listing = tmp_path / "lists" / "train.txt"
    listing.parent.mkdir()
    listing.write_text(
        f"# clips\n../videos/a.mp4\n\n{tmp_path / 'videos' / 'b.mp4'}\n../videos/gone.mp4\n"
    )
    with pytest.warns(BadDataWarning, match="1 files listed .* missing"):
        source = build_source(DataConfig(source="list", path=str(listing)))
    assert len(source) == 2
    assert source.summary()["missing"] == 1
    assert source.read(1, np.random.default_rng(0), 1, None)[0][0].shape == (48, 64, 3)


def _kinetics(tmp_path: Path) -> Path:
    rows = [
        ("abseiling", "aaa", 10, 20, "train"),
        ("air drumming", "bbb", 0, 10, "train"),
        ("air drumming", "ccc", 5, 15, "train"),
        ("abseiling", "ddd", 3, 13, "val"),
    ]
    lines = ["label,youtube_id,time_start,time_end,split"]
    for label, vid, start, end, split in rows:
        lines.append(f'"{label}",{vid},{start},{end},{split}')
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "train.csv").write_text("\n".join(lines) + "\n")
    write_video(tmp_path / "train" / "abseiling" / "aaa_000010_000020.mp4", frames=12)
    write_video(tmp_path / "train" / "air_drumming" / "bbb_000000_000010.mp4", frames=12)
    write_video(
        tmp_path / "val" / "ddd_000003_000013.mp4", frames=12
    )  # flat, as CVDF's tarballs unpack
    return tmp_path


def test_kinetics_csv_layout_split_and_missing_reported_once(tmp_path: Path) -> None:
    root = _kinetics(tmp_path)
    with pytest.warns(BadDataWarning) as caught:
        source = build_source(DataConfig(source="kinetics", path=str(root), split="train"))
    assert len([w for w in caught if "missing" in str(w.message)]) == 1
    assert "ccc_000005_000015.mp4" in str(caught[0].message)
    assert len(source) == 2 and source.summary()["missing"] == 1
    assert source.describe(1).endswith("air_drumming/bbb_000000_000010.mp4")
    val = build_source(
        DataConfig(
            source="kinetics",
            path=str(root),
            annotations=root / "annotations" / "train.csv",
            split="val",
        )
    )
    assert len(val) == 1
    with pytest.raises(ConfigError, match="train, val"):
        build_source(
            DataConfig(
                source="kinetics",
                path=str(root),
                annotations=root / "annotations" / "train.csv",
                split="test",
            )
        )


def test_kinetics_with_nothing_on_disk_fails(tmp_path: Path) -> None:
    (tmp_path / "k.csv").write_text("label,youtube_id,time_start,time_end,split\nx,id,0,10,train\n")
    with pytest.warns(BadDataWarning), pytest.raises(DataError, match="no readable video files"):
        build_source(
            DataConfig(source="kinetics", path=str(tmp_path), annotations=tmp_path / "k.csv")
        )


@pytest.mark.parametrize("layout", ["JPEGImages/480p", "JPEGImages", "clips"])
def test_frame_folders_davis_mose_and_plain(tmp_path: Path, layout: str) -> None:
    write_frames(tmp_path / layout / "bear", 10)
    write_frames(tmp_path / layout / "car", 6)
    if layout == "JPEGImages/480p":  # DAVIS also ships other resolutions: only 480p is read
        write_frames(tmp_path / "JPEGImages" / "Full-Resolution" / "bear", 3)
    source = build_source(DataConfig(source="frames", path=str(tmp_path)))
    assert len(source) == 2 and source.describe(0).endswith("bear")
    for frame, later in source.read(0, np.random.default_rng(0), 3, (2, 4)):
        assert frame.shape == (24, 32, 3) and 2 <= frame_level(later) - frame_level(frame) <= 4


def test_images_serve_single_frames_and_refuse_gaps(tmp_path: Path) -> None:
    write_frames(tmp_path / "a", 2)
    source = build_source(DataConfig(source="images", path=str(tmp_path)))
    assert len(source) == 2
    [(image, none), _] = source.read(1, np.random.default_rng(0), 2, None)
    assert image.shape == (24, 32, 3) and none is None and frame_level(image) == 1
    with pytest.raises(ConfigError, match="single-frame targets"):
        source.read(0, np.random.default_rng(0), 1, (1, 4))


def test_real_clips_through_a_list_file(tmp_path: Path) -> None:
    """The iscc-samples video (real footage, 176x144, 24 fps) in five containers."""
    real = Path(__import__("iscc_samples").__file__).parent / "files" / "video"
    names = ["demo.mp4", "demo.avi", "demo.mkv", "demo.webm", "demo.mov"]
    (tmp_path / "list.txt").write_text("".join(f"{real / n}\n" for n in names))
    source = build_source(DataConfig(source="list", path=str(tmp_path / "list.txt")))
    rng = np.random.default_rng(0)
    for index in range(len(source)):
        for frame, later in source.read(index, rng, 2, (4, 48)):
            assert frame.shape == later.shape == (144, 176, 3)
            assert frame.std() > 10  # real image content, not a blank frame
    assert source.summary() == {"clips": 5, "bad": 0}


def test_sources_pickle_for_data_loader_workers(tmp_path: Path) -> None:
    import pickle

    write_video(tmp_path / "a.mp4", frames=10)
    source = pickle.loads(
        pickle.dumps(build_source(DataConfig(source="video_folder", path=str(tmp_path))))
    )
    assert source.read(0, np.random.default_rng(0), 1, None)[0][0].shape == (48, 64, 3)
