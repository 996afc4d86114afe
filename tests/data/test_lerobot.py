"""data.source=lerobot: LeRobot v3.0 (episodes sharing files) and v2.1 (a file per episode)
datasets written by crobo.data.lerobot_writer.write_dataset, read back frame by frame.

Frame k of episode e is a flat grey of level 16 * e + k (camera "top") or 63 - 16 * e - k
(camera "wrist"), so each sample says which episode, frame and camera it came from."""

import json
from pathlib import Path

import numpy as np
import pytest
from synthetic_videos import frame_level

from crobo.data.clip_source import BadDataWarning, ClipSource
from crobo.data.lerobot import LeRobotSource
from crobo.data.lerobot_writer import write_dataset
from crobo.data.sources import DataConfig, build_source
from crobo.errors import ConfigError, DataError

pytest.importorskip("pyarrow")
av = pytest.importorskip("av")

TOP, WRIST = "observation.images.top", "observation.images.wrist"
LENGTHS = [10, 14, 9, 12]


def _level(camera: str, episode: int, k: int) -> int:
    return 16 * episode + k if camera == TOP else 63 - 16 * episode - k


def _episodes(lengths=LENGTHS, cameras=(TOP, WRIST), size=(64, 48)) -> list[dict]:
    w, h = size
    return [
        {
            cam: np.stack([np.full((h, w, 3), 4 * _level(cam, e, k), np.uint8) for k in range(n)])
            for cam in cameras
        }
        for e, n in enumerate(lengths)
    ]


def _write(root: Path, version: str, **kwargs) -> Path:
    kwargs = {"codec": "libx264", "keyint": 4, "crf": 10, "fps": 10} | kwargs
    episodes = kwargs.pop("episodes", None) or _episodes()
    return write_dataset(root, episodes, version=version, **kwargs)


def _check_every_clip(source, lengths=LENGTHS, cameras=(TOP, WRIST)) -> None:
    """Each clip's frames and later frames come from its own episode's range, in order."""
    seen = set()
    for i in range(len(source)):
        clip = source.source.clips[i] if hasattr(source, "source") else source.clips[i]
        e, cam = clip.episode, clip.camera
        seen.add((e, cam))
        for frame, later in source.read(i, np.random.default_rng(i), 6, (1, 5)):
            k = {_level(cam, e, j): j for j in range(lengths[e])}
            first, second = k[frame_level(frame)], k[frame_level(later)]
            assert 1 <= second - first <= 5, source.describe(i)
    assert seen == {(e, c) for e in range(len(lengths)) for c in cameras}


def test_v3_episodes_sharing_files_read_only_their_own_range(tmp_path: Path) -> None:
    root = _write(tmp_path / "ds", "v3.0", episodes_per_file=3)  # file-000: 0-2, file-001: 3
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert (
        info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    assert info["features"][TOP]["dtype"] == "video"
    assert info["features"][TOP]["info"]["video.codec"] == "h264"
    assert (root / "videos" / TOP / "chunk-000" / "file-001.mp4").is_file()
    assert (root / "data" / "chunk-000" / "file-000.parquet").is_file()
    import pyarrow.parquet as pq

    rows = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert rows["length"] == LENGTHS and rows[f"videos/{TOP}/file_index"] == [0, 0, 0, 1]
    assert rows[f"videos/{TOP}/from_timestamp"] == [0.0, 1.0, 2.4, 0.0]
    assert rows[f"videos/{TOP}/to_timestamp"] == [1.0, 2.4, 3.3, 1.2]

    source = build_source(DataConfig(source="lerobot", path=str(root)))
    assert isinstance(source, ClipSource) and len(source) == 8  # 4 episodes x 2 cameras
    assert "episode 2 camera observation.images.top (frames 24-32" in source.describe(4)
    _check_every_clip(source)


# 10 fps: frame 24's time is 24576 ticks of 1/10240 in float 24575.99..., which the seek once
# truncated, landing one keyframe group early (in the episode before)
@pytest.mark.parametrize("fps", [8, 10])
def test_a_sample_decodes_only_inside_its_episode(tmp_path: Path, monkeypatch, fps) -> None:
    """Each episode starts on a keyframe, so seeking to one of its frames never decodes the
    episodes before it in the shared file."""
    from crobo.data import video

    episodes = _episodes(LENGTHS, (TOP,), (32, 32))
    root = _write(tmp_path / "ds", "v3.0", episodes=episodes, fps=fps)
    decoded: list[int] = []
    next_frame = video.VideoReader._next

    def record(self, wanted):
        frame = next_frame(self, wanted)
        decoded.append(self._pos)
        return frame

    monkeypatch.setattr(video.VideoReader, "_next", record)
    source = LeRobotSource(root)
    for i, clip in enumerate(source.clips):
        decoded.clear()
        source.read(i, np.random.default_rng(i), 3, (1, 6))
        assert decoded and clip.start <= min(decoded) and max(decoded) < clip.start + clip.frames


def test_v21_a_file_per_episode(tmp_path: Path) -> None:
    root = _write(tmp_path / "ds", "v2.1")
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v2.1" and info["chunks_size"] == 1000
    assert (root / "videos" / "chunk-000" / WRIST / "episode_000003.mp4").is_file()
    lines = (root / "meta" / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(x)["length"] for x in lines] == LENGTHS
    source = LeRobotSource(root)
    assert source.version == "v2.1" and len(source) == 8
    _check_every_clip(source)


def test_data_cameras_and_data_split_choose_clips_and_unknown_ones_are_named(tmp_path):
    root = _write(tmp_path / "ds", "v3.0", episodes=_episodes([6, 6], size=(32, 32)))
    source = build_source(DataConfig(source="lerobot", path=str(root), cameras=WRIST))
    assert len(source) == 2 and all(c.camera == WRIST for c in source.source.clips)
    _check_every_clip(source, [6, 6], (WRIST,))
    both = build_source(DataConfig(source="lerobot", path=str(root), cameras=f"{TOP}, {WRIST}"))
    assert len(both) == 4
    info = json.loads((root / "meta" / "info.json").read_text())
    info["splits"] = {"train": "0:1", "test": "1:2"}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    test = build_source(DataConfig(source="lerobot", path=str(root), split="test"))
    assert {c.episode for c in test.source.clips} == {1} and len(test) == 2
    with pytest.raises(ConfigError, match="its splits: train, test"):
        build_source(DataConfig(source="lerobot", path=str(root), split="val"))
    with pytest.raises(ConfigError, match=f"its keys: {TOP}, {WRIST}"):
        build_source(DataConfig(source="lerobot", path=str(root), cameras="observation.images.x"))
    with pytest.raises(DataError, match="not a LeRobot dataset"):
        build_source(DataConfig(source="lerobot", path=str(tmp_path)))
    with pytest.raises(ConfigError, match="does not use it"):
        build_source(DataConfig(source="lerobot", path=str(root), manifest="auto"))


def test_gap_in_seconds_uses_the_dataset_fps(tmp_path: Path) -> None:
    root = _write(tmp_path / "ds", "v2.1", episodes=_episodes([12], (TOP,), (32, 32)))
    source = LeRobotSource(root, gap_unit="seconds")
    for frame, later in source.read(0, np.random.default_rng(0), 4, (0.5, 0.5)):
        assert frame_level(later) - frame_level(frame) == 5  # 0.5 s at 10 fps


def test_broken_episodes_are_skipped_counted_and_named(tmp_path: Path) -> None:
    # v3.0: episode 2's range is moved past the end of its shared file
    v3 = _write(tmp_path / "v3", "v3.0", episodes=_episodes([8, 8, 8, 8], (TOP,), (32, 32)))
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = v3 / "meta/episodes/chunk-000/file-000.parquet"
    rows = pq.read_table(meta).to_pydict()
    rows[f"videos/{TOP}/from_timestamp"][2] += 1.0
    rows[f"videos/{TOP}/to_timestamp"][2] += 1.0
    pq.write_table(pa.table(rows), meta)
    # v2.1: episode 1's file is gone, episode 3's is not a video
    v2 = _write(tmp_path / "v2", "v2.1", episodes=_episodes([8, 8, 8, 8], (TOP,), (32, 32)))
    (v2 / "videos/chunk-000" / TOP / "episode_000001.mp4").unlink()
    (v2 / "videos/chunk-000" / TOP / "episode_000003.mp4").write_bytes(b"not a video" * 50)

    for root, broken in [(v3, {2: "out_of_range"}), (v2, {1: "missing", 3: "unreadable"})]:
        source = build_source(DataConfig(source="lerobot", path=str(root), max_bad_fraction=0.6))
        with pytest.warns(BadDataWarning) as caught:
            for i in range(len(source)):
                [(frame, _)] = source.read(i, np.random.default_rng(i), 1, None)
                assert frame_level(frame) // 16 not in broken  # a replacement from a good one
        messages = [str(w.message) for w in caught]
        for episode in broken:
            assert any(f"episode {episode} camera {TOP}" in m for m in messages), messages
            assert any(str(root) in m for m in messages)
        summary = source.summary()
        assert summary["bad"] == len(broken)
        assert all(summary[reason] == 1 for reason in broken.values())
    with pytest.raises(DataError, match="too much broken data"):
        source = build_source(DataConfig(source="lerobot", path=str(v2), max_bad_fraction=0.3))
        with pytest.warns(BadDataWarning):
            for i in range(len(source)):
                source.read(i, np.random.default_rng(i), 1, None)


@pytest.mark.skipif(
    "libsvtav1" not in av.codecs_available or "libdav1d" not in av.codecs_available,
    reason="this PyAV wheel lacks the SVT-AV1 encoder or the dav1d decoder",
)
def test_av1_dataset_is_decoded(tmp_path: Path) -> None:
    """LeRobot's default codec: PyAV's wheel encodes with libsvtav1, decodes with libdav1d."""
    episodes = _episodes([9, 7], (TOP,), (64, 64))
    root = _write(tmp_path / "ds", "v3.0", episodes=episodes, codec="libsvtav1", keyint=4)
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["features"][TOP]["info"]["video.codec"] == "av1"
    with av.open(str(root / "videos" / TOP / "chunk-000" / "file-000.mp4")) as container:
        assert container.streams.video[0].codec_context.name in ("libdav1d", "av1")
    _check_every_clip(LeRobotSource(root), [9, 7], (TOP,))


def test_pretrain_runs_on_a_lerobot_dataset(tmp_path: Path) -> None:
    from conftest import run_cli_here

    root = _write(tmp_path / "ds", "v3.0", episodes=_episodes([12] * 4, size=(64, 48)))
    run = tmp_path / "run"
    out = run_cli_here(
        "pretrain", "--config", "tiny_test", "data.source=lerobot", f"data.path={root}",
        f"run.out_dir={run}", "optim.epochs=2", "optim.warmup_epochs=1",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "step 2/2" in out.stderr
    assert (run / "checkpoints" / "last.pt").is_file()
