"""A damaged shard folder fails with a message, never a traceback: a malformed index or frame
table is a DataError naming the file and the entry when the folder is opened; damage that
touches one clip (a row outside its shard, a failing read) is that clip's BadClipError, skipped
and counted, and a pre-training run over a folder with one corrupt frame goes on."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli_here
from shard_folders import prepare_frames
from synthetic_videos import write_frames

from crobo.data import shards as shards_module
from crobo.data.clip_source import BadDataWarning
from crobo.data.shard_index import FRAMES_NAME, INDEX_NAME
from crobo.data.shard_writer import ShardSettings, prepare_shards
from crobo.data.shards import ShardSource
from crobo.data.sources import DataConfig, build_source
from crobo.data.video import BadClipError
from crobo.errors import DataError

pytest.importorskip("simplejpeg")


@pytest.fixture(scope="module")
def prepared(tmp_path_factory) -> Path:
    """6 clips of 8 frames in 3 shards, written once; tests damage a copy (`folder`)."""
    root = tmp_path_factory.mktemp("prepared")
    return prepare_frames(root / "src", root / "shards", clips=6, frames=8)


@pytest.fixture
def folder(prepared: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(prepared, tmp_path / "shards"))


def edit_index(folder: Path, edit) -> None:
    index = json.loads((folder / INDEX_NAME).read_text())
    edit(index)
    (folder / INDEX_NAME).write_text(json.dumps(index))


def edit_table(folder: Path, edit) -> np.ndarray:
    table = np.load(folder / FRAMES_NAME)  # (F, 2) offset, length
    table = edit(table)
    np.save(folder / FRAMES_NAME, table)
    return table


def _set(key: str, value):
    return lambda index: index.__setitem__(key, value)


def _clip(i: int, key: str, value):
    return lambda index: index["clips"][i].__setitem__(key, value)


def _drop(i: int, key: str):
    return lambda index: index["clips"][i].pop(key)


# each edit of crobo-shards.json -> what the message must say
INDEX_DAMAGE = {
    "not_ours": (lambda index: index.clear() or index.update(x=1), "format None"),
    "no_every": (lambda index: index.pop("every"), "'every' is None, not an integer >= 1"),
    "zero_every": (_set("every", 0), "'every' is 0"),
    "shards_not_a_list": (_set("shards", "shard-00000.tar"), "'shards' is not a list"),
    "clips_not_a_list": (_set("clips", {"a": 1}), "'clips' is dict, not a list"),
    "shard_outside": (
        lambda index: index["shards"].__setitem__(1, "../elsewhere.tar"),
        "shard '../elsewhere.tar' is not a file name inside",
    ),
    "no_clips": (_set("clips", []), "lists no readable clip"),
    "clip_not_an_object": (lambda index: index["clips"].__setitem__(2, 7), "clip 2 (None)"),
    "missing_first": (_drop(1, "first"), "clip 1 ('c1') has 'first' None"),
    "negative_first": (_clip(3, "first", -8), "clip 3 ('c3') has 'first' -8, not an integer >= 0"),
    "frames_as_text": (_clip(0, "frames", "8"), "has 'frames' '8', not an integer >= 1"),
    "zero_frames": (_clip(0, "frames", 0), "has 'frames' 0"),
    "bool_width": (_clip(0, "width", True), "has 'width' True"),
    "no_name": (_clip(5, "name", None), "clip 5 (None) has 'name' None, not a string"),
    "shard_out_of_range": (_clip(4, "shard", 3), "has 'shard' 3, but the index lists 3 shards"),
    "negative_fps": (_clip(0, "fps", -25), "has 'fps' -25, not a number > 0 or null"),
    "nan_fps": (_clip(0, "fps", float("nan")), "has 'fps' nan"),
    "broken_not_entries": (_set("broken", ["x"]), "'broken' is not a list"),
    "past_the_table": (
        _clip(5, "first", 44),
        "holds 48 frame rows, but crobo-shards.json needs 52",
    ),
}


@pytest.mark.parametrize("damage", INDEX_DAMAGE, ids=list(INDEX_DAMAGE))
def test_a_malformed_index_names_the_file_and_the_entry(folder, damage):
    edit, says = INDEX_DAMAGE[damage]
    edit_index(folder, edit)
    with pytest.raises(DataError) as info:
        ShardSource(folder)
    message = str(info.value)
    assert says in message
    names = (INDEX_NAME, FRAMES_NAME) if damage == "past_the_table" else (INDEX_NAME,)
    assert any(str(folder / name) in message for name in names), message
    assert not isinstance(info.value, BadClipError)  # the folder's error, not a clip's


def test_an_index_cut_short_or_not_an_object_is_refused(folder):
    text = (folder / INDEX_NAME).read_text()
    (folder / INDEX_NAME).write_text(text[: len(text) // 2])  # a partial copy
    with pytest.raises(DataError, match=rf"shard index {folder / INDEX_NAME} cannot be read"):
        ShardSource(folder)
    (folder / INDEX_NAME).write_bytes(b"\xff\xfe not text")
    with pytest.raises(DataError, match="cannot be read"):
        ShardSource(folder)
    (folder / INDEX_NAME).write_text("[1, 2]")
    with pytest.raises(DataError, match=rf"{folder / INDEX_NAME} holds a JSON list"):
        ShardSource(folder)


def test_a_malformed_frame_table_names_the_file(folder):
    path = folder / FRAMES_NAME
    good = path.read_bytes()
    edit_table(folder, lambda t: t[:-3])  # a table shorter than the index says
    with pytest.raises(DataError, match=rf"{path} holds 45 frame rows, but .* needs 48 \(clip 5"):
        ShardSource(folder)
    path.write_bytes(good[: len(good) - 100])  # the file cut inside its rows
    with pytest.raises(DataError, match=rf"the frame table {path} cannot be read"):
        ShardSource(folder)
    path.write_bytes(good[:50])  # cut inside the .npy header
    with pytest.raises(DataError, match=rf"the frame table {path} cannot be read"):
        ShardSource(folder)
    path.write_bytes(good)
    edit_table(folder, lambda t: t.astype(np.float32))
    with pytest.raises(DataError, match=rf"{path} holds a float32 array .* not the \(F, 2\) int"):
        ShardSource(folder)
    edit_table(folder, lambda t: np.zeros((48, 3), np.int64))
    with pytest.raises(DataError, match=r"shape \(48, 3\)"):
        ShardSource(folder)
    path.unlink()
    with pytest.raises(DataError, match=rf"{folder} has an index but no frame table {FRAMES_NAME}"):
        ShardSource(folder)


def test_a_row_outside_its_shard_is_the_clips_error_skipped_and_counted(folder):
    clips = ShardSource(folder).clips
    shard_size = (folder / "shard-00000.tar").stat().st_size

    def damage(t):
        t[clips[0]["first"] + 3, 0] = -512  # clip 0: a negative offset
        t[clips[1]["first"] + 7, 1] = shard_size  # clip 1: a length past the shard's end
        return t

    edit_table(folder, damage)
    source = ShardSource(folder)
    with pytest.raises(BadClipError, match=r"row 3 of crobo-shards-frames.npy .* offset -512"):
        source.frame(0, 3)
    with pytest.raises(BadClipError, match=rf"c1: the shard ends before frame 7 \({shard_size}"):
        source.frame(1, 7)
    assert source.frame(0, 2).shape == (48, 64, 3)  # the clip's other frames still read
    robust = build_source(DataConfig(source="shards", path=str(folder), max_bad_fraction=0.5))
    rng = np.random.default_rng(0)
    with pytest.warns(BadDataWarning, match="skipping a broken clip"):
        for _ in range(10):
            for index in range(6):
                robust.read(index, rng, 4, None)  # 4 frames a draw: the bad rows get drawn
    summary = robust.summary()
    assert summary["bad_index"] == 1 and summary["truncated"] == 1 and summary["bad"] == 2


def test_a_disk_error_is_the_clips_error(folder, monkeypatch):
    source = ShardSource(folder)

    def failing_pread(fd, length, offset):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(shards_module.os, "pread", failing_pread)
    with pytest.raises(BadClipError, match=r"c2: reading frame 0 failed: .*Input/output error"):
        source.frame(2, 0)


def test_a_run_over_a_folder_with_one_corrupt_frame_skips_and_counts_it(tmp_path, capsys):
    """tiny_test pre-trains on 8 one-frame clips, one of them corrupt: the run finishes, the clip
    is skipped once and counted in metrics.jsonl and the checkpoint."""
    from crobo.config import load_config
    from crobo.runs import load_pretrain_checkpoint
    from crobo.training import loop

    stills = tmp_path / "stills"
    write_frames(stills, 8, size=(64, 48))  # one image a clip: its one frame is drawn first
    source = build_source(DataConfig(source="images", path=str(stills))).source
    out = tmp_path / "shards"
    settings = ShardSettings(48, clips_per_shard=4)
    prepare_shards(source, stills, out, settings, workers=1, progress=False)
    offset, length = np.load(out / FRAMES_NAME)[5]
    blob = bytearray((out / "shard-00001.tar").read_bytes())
    blob[offset + 100 : offset + length] = bytes(length - 100)  # its entropy-coded data zeroed
    (out / "shard-00001.tar").write_bytes(bytes(blob))
    run = tmp_path / "run"
    cfg = load_config(
        "tiny_test",
        ["data.source=shards", f"data.path={out}", "data.max_bad_fraction=0.2",
         f"run.out_dir={run}", "optim.epochs=2", "optim.warmup_epochs=1"],
    )  # fmt: skip
    with pytest.warns(BadDataWarning, match=r"shard-00001.tar:\S*00005.png .*decode_error"):
        loop.train(cfg)
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and rows[-1]["skipped_clips"] == 1  # the run's 2 steps
    assert load_pretrain_checkpoint(run / "checkpoints" / "last.pt")["skipped_clips"] == 1
    assert "1 draws hit a broken clip and were replaced" in capsys.readouterr().err


def test_pretrain_on_a_malformed_folder_stops_with_one_line(folder, tmp_path):
    edit_table(folder, lambda t: t[:40])  # a partial copy of the frame table
    args = ["--config", "tiny_test", "data.source=shards", f"data.path={folder}"]
    proc = run_cli_here("pretrain", *args, f"run.out_dir={tmp_path / 'run'}", check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("crobo pretrain: error: ") and f"{folder / FRAMES_NAME} holds 40" in last
