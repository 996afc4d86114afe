"""Small shard folders for the tests of crobo.data.shard_index and crobo.data.shard_verify."""

from pathlib import Path

from synthetic_videos import write_frames

from crobo.data.shard_writer import ShardSettings, prepare_shards
from crobo.data.sources import DataConfig, build_source


def prepare_frames(src: Path, out: Path, clips: int, frames: int) -> Path:
    """`clips` frame folders c0, c1, ... of `frames` 64x48 frames, as shards of 2 clips."""
    for c in range(clips):
        write_frames(src / f"c{c}", frames, size=(64, 48))
    source = build_source(DataConfig(source="frames", path=str(src))).source
    settings = ShardSettings(short_side=48, clips_per_shard=2)
    prepare_shards(source, src, out, settings, workers=1, progress=False)
    return out
