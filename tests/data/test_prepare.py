import os
from pathlib import Path

import av
import pytest
from conftest import run_cli
from synthetic_videos import frame_level, write_video

from crobo.data.prepare import EncodeSettings, _remove_stale_partials, output_size, prepare
from crobo.data.video import VideoReader
from crobo.errors import ConfigError


def _keyframes(path: Path) -> list[int]:
    with av.open(str(path)) as container:
        return [i for i, p in enumerate(container.demux(video=0)) if p.size and p.is_keyframe]


def test_output_size_follows_make_224scale() -> None:
    """KoreanChirs/CroBo data_preprocessing/make_224scale.py scales the short side to 224 (up as
    well as down) and the long one to trunc(224 * long / short / 2) * 2."""
    assert output_size(340, 256, 224) == (296, 224)  # 297.5 -> 296, not rounded up to 298
    assert output_size(256, 340, 224) == (224, 296)
    assert output_size(456, 256, 224) == (398, 224)
    assert output_size(320, 180, 224) == (398, 224)  # scaled up, as the official script does
    assert output_size(320, 180, 224, upscale=False) == (320, 180)
    assert output_size(224, 224, 224) == (224, 224)
    assert output_size(340, 256, 128) == (170, 128)
    assert output_size(480, 854, 256) == (256, 454)
    assert EncodeSettings().short_side == 224 and EncodeSettings().upscale


def test_prepare_mirrors_resizes_and_sets_keyframes(tmp_path: Path) -> None:
    src, dst = tmp_path / "src", tmp_path / "dst"
    write_video(src / "a.avi", frames=40, size=(96, 64), keyint=100)
    write_video(src / "x" / "b.mkv", frames=20, size=(64, 96), keyint=100)
    before = {p: p.stat().st_mtime_ns for p in src.rglob("*") if p.is_file()}
    result = prepare(
        src,
        dst,
        EncodeSettings(short_side=32, keyint=8, crf=12, preset="ultrafast"),
        workers=1,
        progress=False,
    )
    assert result == {"done": 2, "skipped": 0, "failed": 0, "errors": []}
    assert {p: p.stat().st_mtime_ns for p in src.rglob("*") if p.is_file()} == before
    with VideoReader(dst / "a.mp4") as video:
        assert (video.width, video.height, video.num_frames, video.fps) == (48, 32, 40, 25.0)
        frames = video.frames_at([0, 17, 39])
    assert [frame_level(frames[i]) for i in (0, 17, 39)] == [0, 17, 39]
    assert _keyframes(dst / "a.mp4") == [0, 8, 16, 24, 32]
    with VideoReader(dst / "x" / "b.mp4") as video:
        assert (video.width, video.height) == (32, 48)
    assert not list(dst.rglob(".*partial*"))


def test_prepare_resumes_and_reports_broken_inputs(tmp_path: Path) -> None:
    src, dst = tmp_path / "src", tmp_path / "dst"
    write_video(src / "a.mp4", frames=10)
    write_video(src / "b.mp4", frames=10)
    (src / "bad.mp4").write_text("not a video")
    settings = EncodeSettings(short_side=32, keyint=4, preset="ultrafast")
    first = prepare(src, dst, settings, workers=1, progress=False)
    assert (first["done"], first["failed"]) == (2, 1) and "bad.mp4" in first["errors"][0]
    assert not (dst / "bad.mp4").exists()
    done = (dst / "a.mp4").stat().st_mtime_ns
    (dst / "b.mp4").unlink()
    (dst / ".b.999999999.partial.mp4").write_bytes(b"left by an interrupted run (no such process)")
    second = prepare(src, dst, settings, workers=1, progress=False)
    assert (second["done"], second["skipped"], second["failed"]) == (1, 1, 1)
    assert (dst / "a.mp4").stat().st_mtime_ns == done
    with VideoReader(dst / "b.mp4") as video:
        assert video.num_frames == 10
    assert not list(dst.glob(".*partial*"))


def test_stale_sweep_keeps_a_longer_names_live_temporary(tmp_path: Path) -> None:
    """`a.mp4`'s sweep globs `.a.*.partial.mp4`, which also matches `a.b.mp4`'s temporary."""
    ours_dead = tmp_path / ".a.999999999.partial.mp4"
    longer_live = tmp_path / f".a.b.{os.getpid()}.partial.mp4"
    longer_dead = tmp_path / ".a.b.999999999.partial.mp4"
    for path in (ours_dead, longer_live, longer_dead):
        path.write_bytes(b"x")
    _remove_stale_partials(tmp_path / "a.mp4")
    assert not ours_dead.exists()
    assert longer_live.exists() and longer_dead.exists()  # a.b.mp4's own sweep decides those
    _remove_stale_partials(tmp_path / "a.b.mp4")
    assert longer_live.exists() and not longer_dead.exists()


def test_prepare_refuses_output_inside_source(tmp_path: Path) -> None:
    write_video(tmp_path / "a.mp4", frames=5)
    with pytest.raises(ConfigError, match="outside"):
        prepare(tmp_path, tmp_path / "out", EncodeSettings(), workers=1, progress=False)


def test_prepare_command_in_parallel(tmp_path: Path) -> None:
    for i in range(3):
        write_video(tmp_path / "src" / f"v{i}.webm", frames=12, size=(80, 60))
    proc = run_cli(
        "data",
        "prepare",
        tmp_path / "src",
        tmp_path / "dst",
        "--short-side",
        "30",
        "--keyint",
        "4",
        "--workers",
        "2",
        "--preset",
        "ultrafast",
    )
    assert "re-encoded 3 videos" in proc.stdout
    assert sorted(p.name for p in (tmp_path / "dst").iterdir()) == ["v0.mp4", "v1.mp4", "v2.mp4"]
    assert _keyframes(tmp_path / "dst" / "v1.mp4") == [0, 4, 8]
    again = run_cli("data", "prepare", tmp_path / "src", tmp_path / "dst", "--workers", "2")
    assert "skipped 3 already done" in again.stdout
