"""`crobo data verify DIR`: an intact folder exits 0 with its summary; each kind of damage exits
1 with the damaged clip (and only it) in the --bad-list file; the folder is left as it was; an
index that cannot be opened is one line on stderr, no traceback."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli_here
from shard_folders import prepare_frames

from crobo.data.shard_index import FRAMES_NAME, INDEX_NAME
from crobo.data.shard_verify import verify_folder

pytest.importorskip("simplejpeg")


@pytest.fixture(scope="module")
def prepared(tmp_path_factory) -> Path:
    """6 clips (c0 ... c5) of 8 frames, 2 clips a shard; tests damage a copy (`folder`)."""
    root = tmp_path_factory.mktemp("prepared")
    return prepare_frames(root / "src", root / "shards", clips=6, frames=8)


@pytest.fixture
def folder(prepared: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(prepared, tmp_path / "shards"))


def snapshot(folder: Path) -> dict[str, tuple[str, int]]:
    return {
        str(p.relative_to(folder)): (
            hashlib.sha256(p.read_bytes()).hexdigest(),
            p.stat().st_mtime_ns,
        )
        for p in sorted(folder.rglob("*"))
    }


def verify(folder: Path, bad_list: Path, *options: str):
    """(the run, {clip name: reason} read back from the bad list)."""
    proc = run_cli_here("data", "verify", folder, "--bad-list", bad_list, *options, check=False)
    lines = bad_list.read_text().splitlines()
    assert lines[0] == "# name\tshard\treason\tdetail"
    rows = [line.split("\t") for line in lines[1:]]
    assert all(len(row) == 4 for row in rows), rows
    return proc, {name: reason for name, _, reason, _ in rows}


def frame_span(folder: Path, clip: int, frame: int) -> tuple[str, int, int]:
    """(shard file, offset, length) of a stored frame."""
    index = json.loads((folder / INDEX_NAME).read_text())
    entry = index["clips"][clip]
    offset, length = np.load(folder / FRAMES_NAME)[entry["first"] + frame].tolist()
    return index["shards"][entry["shard"]], offset, length


def overwrite(folder: Path, shard: str, at: int, data: bytes) -> None:
    blob = bytearray((folder / shard).read_bytes())
    blob[at : at + len(data)] = data
    (folder / shard).write_bytes(bytes(blob))


def test_an_intact_folder_passes_with_its_summary_and_is_left_as_it_was(folder, tmp_path):
    before = snapshot(folder)
    proc, bad = verify(folder, tmp_path / "bad.tsv", "--workers", "1")
    assert proc.returncode == 0 and bad == {}
    assert "verified 6 clips" in proc.stdout and "6 intact, 0 broken; 48 frames" in proc.stdout
    assert "0 broken clips listed in" in proc.stdout
    proc, bad = verify(folder, tmp_path / "bad.tsv", "--decode", "--workers", "2")
    assert proc.returncode == 0 and "read and decoded" in proc.stdout
    assert snapshot(folder) == before  # read-only: no byte and no mtime changed, nothing added


def _cut_tar(folder: Path) -> None:
    shard, offset, _ = frame_span(folder, 3, 4)  # c3's frame 4 and on are gone; c2 is whole
    (folder / shard).write_bytes((folder / shard).read_bytes()[:offset])


def _zero_frame(folder: Path) -> None:
    shard, offset, length = frame_span(folder, 4, 5)
    overwrite(folder, shard, offset, bytes(length))


def _scramble_entropy_data(folder: Path) -> None:
    shard, offset, length = frame_span(folder, 0, 6)  # SOI, headers and EOI kept
    overwrite(folder, shard, offset + length - 40, bytes(range(7, 45)))


def _negative_row(folder: Path) -> None:
    table = np.load(folder / FRAMES_NAME)
    table[json.loads((folder / INDEX_NAME).read_text())["clips"][1]["first"] + 2] = (-1, 100)
    np.save(folder / FRAMES_NAME, table)


def _swapped_rows(folder: Path) -> None:  # the table and the tar disagree: an edit
    table = np.load(folder / FRAMES_NAME)
    first = json.loads((folder / INDEX_NAME).read_text())["clips"][0]["first"]
    table[[first, first + 1]] = table[[first + 1, first]]
    np.save(folder / FRAMES_NAME, table)


def _tar_header(folder: Path) -> None:
    shard, offset, _ = frame_span(folder, 5, 3)
    overwrite(folder, shard, offset - 512, b"x" * 512)


def _wrong_size(folder: Path) -> None:
    index = json.loads((folder / INDEX_NAME).read_text())
    index["clips"][2]["width"] = 60
    (folder / INDEX_NAME).write_text(json.dumps(index))


# damage -> (the clips it breaks with their reason, options verify needs to see it)
DAMAGE = {
    "truncated_tar": (_cut_tar, {"c3": "truncated"}, ()),
    "missing_tar": (
        lambda f: (f / "shard-00002.tar").unlink(),
        {"c4": "missing", "c5": "missing"},
        (),
    ),
    "zeroed_frame": (_zero_frame, {"c4": "corrupt"}, ()),
    "scrambled_jpeg": (_scramble_entropy_data, {"c0": "decode_error"}, ("--decode",)),
    "negative_row": (_negative_row, {"c1": "bad_index"}, ()),
    "swapped_rows": (_swapped_rows, {"c0": "corrupt"}, ()),
    "tar_header": (_tar_header, {"c5": "corrupt"}, ()),
    "wrong_size": (_wrong_size, {"c2": "wrong_size"}, ("--decode",)),
}


@pytest.mark.parametrize("damage", DAMAGE, ids=list(DAMAGE))
def test_each_kind_of_damage_fails_and_lists_the_clip(folder, tmp_path, damage):
    edit, want, options = DAMAGE[damage]
    edit(folder)
    before = snapshot(folder)
    proc, bad = verify(folder, tmp_path / "bad.tsv", "--workers", "1", *options)
    assert proc.returncode == 1 and bad == want, proc.stdout
    assert (
        f"{6 - len(want)} intact, {len(want)} broken, {len(want)} {next(iter(want.values()))}"
        in (proc.stdout)
    )
    for name in want:
        assert f".tar:{name}: " in proc.stdout  # each named on its own line as well
    assert snapshot(folder) == before


def test_the_markers_and_headers_pass_a_scrambled_jpeg_that_only_decoding_finds(folder):
    _scramble_entropy_data(folder)
    assert verify_folder(folder, workers=1, progress=False)["bad"] == []
    [check] = verify_folder(folder, decode=True, workers=1, progress=False)["bad"]
    assert (check.index, check.reason, check.frames) == (0, "decode_error", 6)  # frames 0-5 ok


def test_workers_find_what_one_process_finds(folder):
    _zero_frame(folder)
    _negative_row(folder)
    one = verify_folder(folder, workers=1, progress=False)
    two = verify_folder(folder, workers=2, progress=False)
    assert one["bad"] == two["bad"] and [c.index for c in one["bad"]] == [1, 4]
    assert one["frames"] == two["frames"] == 48 - 6 - 3  # c1 stops at frame 2, c4 at 5


def test_an_index_that_cannot_be_opened_is_one_line_and_no_traceback(folder, tmp_path):
    text = (folder / INDEX_NAME).read_text()
    (folder / INDEX_NAME).write_text(text[: len(text) // 3])
    proc = run_cli_here("data", "verify", folder, "--bad-list", tmp_path / "bad.tsv", check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith(f"crobo data verify: error: the shard index {folder / INDEX_NAME}")
    assert not (tmp_path / "bad.tsv").exists()


def test_a_bad_list_inside_the_folder_is_refused(folder):
    before = snapshot(folder)
    proc = run_cli_here("data", "verify", folder, "--bad-list", folder / INDEX_NAME, check=False)
    assert proc.returncode == 1 and "lies inside" in proc.stderr
    assert snapshot(folder) == before


def test_help_says_what_is_checked_and_the_exit_codes():
    proc = run_cli_here("data", "verify", "--help")
    text = " ".join(proc.stdout.split())
    for part in ("--decode", "--bad-list FILE", "--workers", "Exits 0 when every clip is intact"):
        assert part in text
    assert "verify" in run_cli_here("data", "--help").stdout
