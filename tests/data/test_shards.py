"""The shard format (crobo.data.shards): written from each kind of source, read with the videos'
draws, broken shards and frames skipped and counted, preparation resumed, samples independent of
workers, world size and resume."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from synthetic_videos import frame_level, write_frames, write_video

from crobo.data.clip_source import BadDataWarning
from crobo.data.dataset import PretrainDataset
from crobo.data.sampler import BatchPlan, MicroBatchSampler
from crobo.data.shard_writer import ShardSettings, prepare_shards
from crobo.data.shards import INDEX_NAME, ShardSource
from crobo.data.sources import DataConfig, build_source
from crobo.data.video import BadClipError
from crobo.data.views import ViewConfig, ViewSampler
from crobo.errors import ConfigError, DataError

pytest.importorskip("simplejpeg")


def _videos(root: Path, n: int = 5, frames: int = 20) -> Path:
    for i in range(n):
        write_video(root / f"c{i}.mp4", frames=frames, size=(64, 48))
    return root


def _prepare(kind: str, src: Path, out: Path, **settings) -> dict:
    source = build_source(DataConfig(source=kind, path=str(src))).source
    settings = {"short_side": 48, "clips_per_shard": 2, **settings}
    return prepare_shards(source, src, out, ShardSettings(**settings), workers=1, progress=False)


def test_shards_draw_the_frames_the_videos_draw(tmp_path: Path) -> None:
    videos = _videos(tmp_path / "v")
    result = _prepare("video_folder", videos, tmp_path / "s")
    assert result["clips"] == 5 and result["frames"] == 100 and result["written"] == 3
    shards = build_source(DataConfig(source="shards", path=str(tmp_path / "s")))
    plain = build_source(DataConfig(source="video_folder", path=str(videos)))
    assert len(shards) == 5 and shards.describe(3).endswith("shard-00001.tar:c3.mp4")
    for index in range(5):
        for gap in (None, (4, 8)):
            rng_a, rng_b = (np.random.default_rng([0, 0, index]) for _ in range(2))
            got, want = shards.read(index, rng_a, 2, gap), plain.read(index, rng_b, 2, gap)
            for (a, a_later), (b, b_later) in zip(got, want):
                assert a.shape == b.shape == (48, 64, 3)
                # the same frames: levels 4 apart per frame, the JPEG and the resize move < 2
                assert abs(float(a.mean()) - float(b.mean())) < 2
                if gap:
                    assert abs(float(a_later.mean()) - float(b_later.mean())) < 2
            assert rng_a.random() == rng_b.random()  # the same draws consumed


def test_official_size_rule_and_the_kinetics_layout(tmp_path: Path) -> None:
    root = tmp_path / "k400"
    write_video(root / "train" / "abseiling" / "id1_000001_000011.mp4", frames=6, size=(340, 256))
    (root / "train.csv").write_text(
        "label,youtube_id,time_start,time_end,split\nabseiling,id1,1,11,train\n"
    )
    source = build_source(DataConfig(source="kinetics", path=str(root), split="train")).source
    prepare_shards(source, root, tmp_path / "s", ShardSettings(), workers=1, progress=False)
    shards = ShardSource(tmp_path / "s")
    [(frame, _)] = shards.read(0, np.random.default_rng(0), 1, None)
    assert frame.shape == (224, 296, 3)  # make_224scale.py: 340x256 -> 296x224
    assert shards.clips[0]["name"] == "train/abseiling/id1_000001_000011.mp4"


def test_frame_folders_and_images_become_shards(tmp_path: Path) -> None:
    write_frames(tmp_path / "davis" / "JPEGImages" / "480p" / "bear", 10, size=(64, 48))
    write_frames(tmp_path / "davis" / "JPEGImages" / "480p" / "car", 6, size=(64, 48))
    _prepare("frames", tmp_path / "davis", tmp_path / "s")
    shards = ShardSource(tmp_path / "s")
    assert [c["frames"] for c in shards.clips] == [10, 6]
    for frame, later in shards.read(0, np.random.default_rng(0), 3, (2, 4)):
        assert 2 <= frame_level(later) - frame_level(frame) <= 4
    write_frames(tmp_path / "stills" / "a", 3, size=(64, 48))
    _prepare("images", tmp_path / "stills", tmp_path / "i")
    images = ShardSource(tmp_path / "i")
    assert len(images) == 3 and [frame_level(images.frame(2, 0))] == [2]


def test_every_kth_frame_keeps_the_draws_on_kept_frames(tmp_path: Path) -> None:
    videos = _videos(tmp_path / "v", n=2, frames=40)
    result = _prepare("video_folder", videos, tmp_path / "s", every=4)
    assert result["frames"] == 20  # 40 / 4 per clip
    shards = ShardSource(tmp_path / "s")
    rng = np.random.default_rng(0)
    for _ in range(20):
        for frame, later in shards.read(0, rng, 2, (8, 16)):  # 2-4 stored frames on
            assert frame_level(frame) % 4 == 0  # frame i stored is video frame 4i
            assert 8 <= frame_level(later) - frame_level(frame) <= 16
    with pytest.raises(ConfigError, match="no multiple of 4"):
        shards.read(0, rng, 1, (1, 3))


def test_a_rerun_keeps_finished_shards(tmp_path: Path) -> None:
    videos = _videos(tmp_path / "v")
    _prepare("video_folder", videos, tmp_path / "s")
    before = (tmp_path / "s" / "shard-00000.tar").stat().st_mtime_ns
    (tmp_path / "s" / "shard-00002.json").unlink()  # as if killed while writing the last one
    again = _prepare("video_folder", videos, tmp_path / "s")
    assert again["written"] == 1 and again["kept"] == 2 and again["clips"] == 5
    assert (tmp_path / "s" / "shard-00000.tar").stat().st_mtime_ns == before
    write_video(videos / "a_new.mp4", frames=20)  # sorts first: every shard's clips change
    with pytest.raises(DataError, match="the source changed"):
        _prepare("video_folder", videos, tmp_path / "s")


@pytest.mark.parametrize("damage", [b"{not json", b'{"clips": []}', b"[1, 2]"])
def test_a_rerun_writes_a_damaged_sidecars_shard_again(tmp_path: Path, damage: bytes) -> None:
    videos = _videos(tmp_path / "v")
    first = _prepare("video_folder", videos, tmp_path / "s")
    (tmp_path / "s" / "shard-00001.json").write_bytes(damage)
    with pytest.warns(UserWarning, match=r"shard-00001\.json .*writing shard 1 again"):
        again = _prepare("video_folder", videos, tmp_path / "s")
    assert again["written"] == 1 and again["kept"] == 2 and again["clips"] == first["clips"]
    assert len(ShardSource(tmp_path / "s")) == first["clips"]


def test_broken_videos_are_left_out_at_preparation_and_counted(tmp_path: Path) -> None:
    videos = _videos(tmp_path / "v", n=9)
    (videos / "empty.mp4").write_bytes(b"")
    result = _prepare("video_folder", videos, tmp_path / "s")
    assert result["clips"] == 9 and result["broken"] == 1
    source = build_source(DataConfig(source="shards", path=str(tmp_path / "s")))
    assert source.summary()["empty"] == 1 and len(source) == 9
    with pytest.raises(DataError, match="too much broken data"):
        build_source(DataConfig(source="shards", path=str(tmp_path / "s"), max_bad_fraction=0.05))


def test_truncated_shards_and_bad_frames_are_skipped_and_counted(tmp_path: Path) -> None:
    videos = _videos(tmp_path / "v", n=6)
    _prepare("video_folder", videos, tmp_path / "s")
    out = tmp_path / "s"
    data = (out / "shard-00001.tar").read_bytes()  # clips 2 and 3
    (out / "shard-00001.tar").write_bytes(data[:2048])  # cut inside clip 2's first frames
    bare = ShardSource(out)
    with pytest.raises(BadClipError, match="truncated"):
        bare.read(3, np.random.default_rng(0), 1, None)
    frames = np.load(out / "crobo-shards-frames.npy")
    offset, length = frames[bare.clips[4]["first"] + 5]
    blob = bytearray((out / "shard-00002.tar").read_bytes())
    blob[offset : offset + length] = bytes(length)  # frame 5 of clip 4 zeroed
    (out / "shard-00002.tar").write_bytes(bytes(blob))
    with pytest.raises(BadClipError, match="does not decode"):
        ShardSource(out).frame(4, 5)
    (out / "shard-00000.tar").unlink()
    source = build_source(DataConfig(source="shards", path=str(out), max_bad_fraction=0.9))
    rng = np.random.default_rng(0)
    with pytest.warns(BadDataWarning):
        for _ in range(5):
            for index in range(6):
                source.read(index, rng, 2, None)
    summary = source.summary()
    assert summary["missing"] == 2 and summary["truncated"] >= 1 and summary["bad"] >= 3


def test_an_index_that_is_not_ours_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no shard index"):
        ShardSource(tmp_path)
    (tmp_path / INDEX_NAME).write_text(json.dumps({"format": "other"}))
    with pytest.raises(DataError, match="prepare it again"):
        ShardSource(tmp_path)
    with pytest.raises(ConfigError, match="data.manifest"):
        build_source(DataConfig(source="shards", path=str(tmp_path), manifest="auto"))


def test_samples_do_not_depend_on_workers_world_size_or_resume(tmp_path: Path) -> None:
    """A sample is drawn from rng([seed, pass, index]) whoever reads it: a pickled copy (a
    loader worker) reading in another order, two ranks, and a resumed sampler give the same
    bytes for the same (pass, index)."""
    _prepare("video_folder", _videos(tmp_path / "v", n=8), tmp_path / "s")
    views = ViewSampler(ViewConfig(target="crop", local_from="global_view"), 32)

    def dataset():
        return PretrainDataset(
            build_source(DataConfig(source="shards", path=str(tmp_path / "s"))), views, 2, 4, 0
        )

    def samples(world: int, start: int, ds) -> dict:
        plan = BatchPlan(8, repeats=2, global_batch=4, micro_batch=4 // world, world_size=world)
        out = {}
        for rank in range(world):
            for keys in MicroBatchSampler(plan, 0, rank, start, 4):
                for key in keys:
                    out[key] = ds[key]
        return out

    one = samples(1, 0, dataset())
    two = samples(2, 0, pickle.loads(pickle.dumps(dataset())))
    resumed = samples(1, 2, dataset())
    assert one.keys() == two.keys() and set(resumed) < set(one) and len(one) == 16
    for key, sample in resumed.items():
        assert all(np.array_equal(sample[k], one[key][k]) for k in sample)
    for key, sample in two.items():
        assert all(np.array_equal(sample[k], one[key][k]) for k in sample)
