import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli
from synthetic_videos import write_video

from crobo.data import manifest
from crobo.data.clip_source import BadDataWarning
from crobo.data.sources import DataConfig, build_source
from crobo.errors import DataError


def _folder(root: Path) -> Path:
    write_video(root / "a.mp4", frames=30, keyint=10)
    write_video(root / "sub" / "b.mkv", frames=17, keyint=5, fps=20)
    (root / "broken.mp4").write_text("no video")
    return root


def test_build_records_exact_metadata_and_broken_files(tmp_path: Path) -> None:
    root = _folder(tmp_path / "data")
    paths = [str(root / "a.mp4"), str(root / "sub" / "b.mkv"), str(root / "broken.mp4")]
    entries = manifest.build(paths, root / "index.json", workers=1, progress=False)
    a, b, bad = (entries[os.path.abspath(p)] for p in paths)
    assert (a.status, a.frames, a.fps, a.width, a.height, a.keyint) == ("ok", 30, 25.0, 64, 48, 10)
    assert (b.frames, b.fps, b.keyint) == (17, 20.0, 5) and b.duration == pytest.approx(0.85)
    assert bad.status == "broken" and bad.reason == "unreadable" and "broken.mp4" in bad.error
    saved = json.loads((root / "index.json").read_text())
    assert saved["format"] == "crobo-manifest"
    assert sorted(e["path"] for e in saved["entries"]) == ["a.mp4", "broken.mp4", "sub/b.mkv"]


def test_unchanged_files_are_reused_and_changed_ones_reindexed(tmp_path: Path, monkeypatch) -> None:
    root = _folder(tmp_path)
    paths = [str(root / "a.mp4"), str(root / "sub" / "b.mkv")]
    manifest.build(paths, root / "index.csv", workers=1, progress=False)
    probed = []
    original = manifest.probe
    monkeypatch.setattr(
        manifest, "probe", lambda p, full=False: (probed.append(p), original(p, full))[1]
    )
    again = manifest.build(paths, root / "index.csv", workers=1, progress=False)
    assert probed == [] and again[os.path.abspath(paths[0])].frames == 30
    write_video(root / "a.mp4", frames=12)
    again = manifest.build(paths, root / "index.csv", workers=1, progress=False)
    assert probed == [os.path.abspath(paths[0])] and again[probed[0]].frames == 12


def test_parallel_build_matches_serial(tmp_path: Path) -> None:
    for i in range(6):
        write_video(tmp_path / f"v{i}.mp4", frames=10 + i)
    paths = [str(tmp_path / f"v{i}.mp4") for i in range(6)]
    entries = manifest.build(paths, tmp_path / "m.json", workers=2, progress=False)
    assert [entries[os.path.abspath(p)].frames for p in paths] == [10, 11, 12, 13, 14, 15]


def test_source_with_manifest_leaves_out_broken_files(tmp_path: Path) -> None:
    root = _folder(tmp_path / "data")
    out = tmp_path / "run" / "index.json"
    with pytest.warns(BadDataWarning, match="broken.mp4"):
        source = build_source(
            DataConfig(source="video_folder", path=str(root), manifest=out, max_bad_fraction=0.5)
        )
    assert len(source) == 2 and out.exists()
    assert source.summary() == {"clips": 2, "unreadable": 1, "bad": 0}
    assert source.source.infos[source.describe(0)].keyint == 10
    for frame, later in source.read(1, np.random.default_rng(0), 2, (2, 4)):
        assert frame.shape == (48, 64, 3) and later is not None
    with pytest.warns(BadDataWarning), pytest.raises(DataError, match="too much broken data"):
        build_source(
            DataConfig(source="video_folder", path=str(root), manifest=out, max_bad_fraction=0.1)
        )


def test_auto_manifest_on_a_read_only_folder_asks_for_a_path(tmp_path: Path, monkeypatch) -> None:
    write_video(tmp_path / "a.mp4", frames=5)
    source = build_source(DataConfig(source="video_folder", path=str(tmp_path), manifest="auto"))
    assert len(source) == 1 and (tmp_path / manifest.MANIFEST_NAME).exists()
    monkeypatch.setattr(manifest.os, "access", lambda path, mode: False)  # root may write anywhere
    with pytest.raises(DataError, match="read-only"):
        build_source(DataConfig(source="video_folder", path=str(tmp_path), manifest="auto"))


def test_damaged_manifest_says_to_delete_it(tmp_path: Path) -> None:
    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(DataError, match="delete it"):
        manifest.load(tmp_path / "m.json")


def test_index_command(tmp_path: Path) -> None:
    root = _folder(tmp_path / "data")
    proc = run_cli("data", "index", root, "--workers", "1")
    assert (
        "indexed 3 files" in proc.stdout and "2 ok" in proc.stdout and "1 unreadable" in proc.stdout
    )
    assert (root / manifest.MANIFEST_NAME).exists()


def test_concurrent_builds_take_turns(tmp_path: Path) -> None:
    """Two processes indexing into one file (distributed ranks): one probes, the other reuses."""
    import subprocess
    import sys

    for i in range(3):
        write_video(tmp_path / "data" / f"v{i}.mp4", frames=8)
    script = (
        "import sys; from crobo.data import manifest; "
        "probed = []; original = manifest.probe; "
        "manifest.probe = lambda p, full=False: (probed.append(p), original(p, full))[1]; "
        "manifest.build(sorted(map(str, "
        f"__import__('pathlib').Path({str(tmp_path / 'data')!r}).glob('*.mp4'))), "
        f"{str(tmp_path / 'm.json')!r}, workers=1, progress=False); print(len(probed))"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(manifest.__file__).parents[2])}
    procs = [
        subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env)
        for _ in range(2)
    ]
    counts = sorted(int(p.communicate(timeout=120)[0]) for p in procs)
    assert counts == [0, 3]
