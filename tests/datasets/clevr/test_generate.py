"""The CLEVR-style generator: files, labels against MuJoCo's own segmentation, determinism, CLI."""

import json

import av
import numpy as np
import pytest
from conftest import run_cli, run_cli_here
from PIL import Image

from crobo.datasets.clevr import scene
from crobo.datasets.clevr.generate import generate
from crobo.datasets.clevr.labels import list_videos, load_labels, read_meta
from crobo.datasets.clevr.output import ClevrArgs
from crobo.envs.gl import load_mujoco
from crobo.errors import ConfigError, DataError

mujoco = load_mujoco()

ARGS = dict(videos=2, frames=8, size=64, seed=3, min_objects=3, max_objects=5)
FIELDS = {
    "id",
    "shape",
    "color",
    "material",
    "size",
    "radius",
    "position",
    "quaternion",
    "velocity",
    "pixel",
    "depth",
    "in_frame",
    "visible_pixels",
    "visible",
}


@pytest.fixture(scope="module")
def clevr_dir(tmp_path_factory):
    return generate(tmp_path_factory.mktemp("clevr") / "set", ClevrArgs(**ARGS), progress=False)


def test_layout_meta_and_split(clevr_dir):
    meta = read_meta(clevr_dir)
    assert meta["complete"] and meta["width"] == meta["height"] == 64
    assert meta["args"]["seed"] == 3 and meta["args"]["frames"] == 8
    K = np.array(meta["camera"]["intrinsics"])
    assert K.shape == (3, 3) and K[0, 2] == K[1, 2] == 32
    assert np.array(meta["camera"]["world_to_camera"]).shape == (4, 4)
    entries = list_videos(clevr_dir)
    assert [e.name for e in entries] == ["clevr_00000", "clevr_00001"]
    assert all(e.video.is_file() and e.labels.is_file() for e in entries)
    assert (
        [e.name for e in list_videos(clevr_dir, split="test")]
        == meta["split"]["test"]
        == ["clevr_00001"]
    )
    assert meta["split"]["train"] == ["clevr_00000"]
    assert not list(clevr_dir.rglob("*.part"))
    with Image.open(clevr_dir / "preview.png") as preview:
        assert preview.size == (128, 64)  # the first frame of each video, side by side


def test_mp4_decodes_to_frames_of_the_right_size(clevr_dir):
    for entry in list_videos(clevr_dir):
        with av.open(str(entry.video)) as container:
            stream = container.streams.video[0]
            assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
        assert len(frames) == 8
        assert all(f.shape == (64, 64, 3) for f in frames)
        assert frames[0].std() > 5  # a scene, not a blank image


def test_labels_have_every_object_in_every_frame(clevr_dir):
    for entry in list_videos(clevr_dir):
        raw = json.loads(entry.labels.read_text())
        labels = load_labels(entry.labels)
        assert len(labels.frames) == 8 and 3 <= labels.num_objects <= 5
        assert labels.num_objects == entry.num_objects
        for frame_raw, frame in zip(raw["frames"], labels.frames):
            assert [o["id"] for o in frame_raw["objects"]] == list(range(labels.num_objects))
            assert all(set(o) == FIELDS for o in frame_raw["objects"])
            for obj, first in zip(frame.objects, labels.frames[0].objects):
                assert (obj.shape, obj.color, obj.material, obj.size) == (
                    first.shape,
                    first.color,
                    first.material,
                    first.size,
                )
                assert obj.shape in scene.SHAPES and obj.color in scene.COLORS
                assert obj.material in scene.MATERIALS and obj.radius == scene.SIZES[obj.size]
                assert obj.visible == (obj.visible_pixels > 0) and obj.depth > 0
        assert labels.positions().shape == (8, labels.num_objects, 3)
        assert all(o.in_frame for f in labels.frames for o in f.objects)  # walls keep them in view
        assert labels.visible()[0].mean() >= 0.5


def _segmentation(labels, frame_index: int, size: int, fps: float):
    """Render MuJoCo's segmentation of the scene state stored in the labels."""
    frame = labels.frames[frame_index]
    objects = [
        scene.ObjectSpec(o.shape, o.color, o.material, o.size, o.position[:2], 0.0, (0.0, 0.0))
        for o in frame.objects
    ]
    model = scene.build_model(objects, fps)
    data = mujoco.MjData(model)
    for o in frame.objects:
        adr = model.jnt_qposadr[model.joint(f"joint{o.id}").id]
        data.qpos[adr : adr + 7] = [*o.position, *o.quaternion]
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, size, size)
    try:
        renderer.update_scene(data, scene.CAMERA_NAME)
        renderer.enable_segmentation_rendering()
        seg = renderer.render()[..., 0].copy()  # (S, S) geom id
    finally:
        renderer.close()
    geom_to_object = {model.geom(f"obj{o.id}").id: o.id for o in frame.objects}
    return np.vectorize(lambda g: geom_to_object.get(g, -1))(seg)


def test_pixel_positions_match_segmentation(clevr_dir):
    hits = checked = 0
    for entry in list_videos(clevr_dir):
        labels = load_labels(entry.labels)
        for t in (0, 7):
            owner = _segmentation(labels, t, labels.width, labels.fps)  # (S, S) object id or -1
            objects = labels.frames[t].objects
            counts = np.bincount(owner[owner >= 0], minlength=len(objects))
            for obj in objects:
                # The labelled pixel count is the same segmentation, up to the rounding of the
                # state.
                assert abs(int(counts[obj.id]) - obj.visible_pixels) <= max(
                    3, 0.05 * obj.visible_pixels
                )
                if not obj.in_frame or obj.visible_pixels < 6:
                    continue
                col, row = int(obj.pixel[0]), int(obj.pixel[1])
                window = owner[max(row - 1, 0) : row + 2, max(col - 1, 0) : col + 2]
                at_centre = owner[row, col]
                checked += 1
                if obj.id in window:
                    hits += 1
                else:  # only an object nearer to the camera may cover the centre
                    assert at_centre >= 0 and objects[at_centre].depth < obj.depth, (
                        entry.name,
                        t,
                        obj,
                    )
    assert checked >= 6 and hits >= 0.8 * checked


def test_objects_move_between_first_and_last_frame(clevr_dir):
    for entry in list_videos(clevr_dir):
        positions = load_labels(entry.labels).positions()  # (T, N, 3)
        moved = np.linalg.norm(positions[-1, :, :2] - positions[0, :, :2], axis=1)
        assert (moved > 0.2).mean() >= 0.5, moved
        assert np.abs(positions[:, :, 2]).max() < 2.0  # they stay on the floor
        pixels = load_labels(entry.labels).pixels()
        assert np.linalg.norm(pixels[-1] - pixels[0], axis=1).max() > 2


def test_same_seed_same_labels_and_videos_whatever_the_workers(clevr_dir, tmp_path):
    again = generate(tmp_path / "again", ClevrArgs(**ARGS), workers=2, progress=False)
    for name in ("clevr_00000", "clevr_00001"):
        assert (again / "labels" / f"{name}.json").read_text() == (
            clevr_dir / "labels" / f"{name}.json"
        ).read_text()
        assert (again / "videos" / f"{name}.mp4").read_bytes() == (
            clevr_dir / "videos" / f"{name}.mp4"
        ).read_bytes()
    other = generate(
        tmp_path / "other", ClevrArgs(**{**ARGS, "videos": 1, "seed": 4}), progress=False
    )
    assert (other / "labels/clevr_00000.json").read_text() != (
        clevr_dir / "labels/clevr_00000.json"
    ).read_text()


def test_cli_reuses_a_finished_set_and_refuses_foreign_folders(clevr_dir, tmp_path):
    flags = [
        "--videos",
        "2",
        "--frames",
        "8",
        "--size",
        "64",
        "--seed",
        "3",
        "--min-objects",
        "3",
        "--max-objects",
        "5",
    ]
    before = {p: p.stat().st_mtime_ns for p in clevr_dir.rglob("*") if p.is_file()}
    proc = run_cli("data", "clevr", "--out", clevr_dir, *flags)
    assert "reusing" in proc.stdout
    assert {p: p.stat().st_mtime_ns for p in clevr_dir.rglob("*") if p.is_file()} == before

    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    proc = run_cli_here("data", "clevr", "--out", foreign, *flags, check=False)
    assert proc.returncode == 1 and "--force" in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]

    proc = run_cli(
        "data",
        "clevr",
        "--out",
        foreign,
        "--videos",
        "1",
        "--frames",
        "4",
        "--size",
        "32",
        "--force",
        "--no-progress",
    )
    assert (foreign / "notes.txt").read_text() == "keep me"
    assert [e.name for e in list_videos(foreign)] == ["clevr_00000"]


def test_missing_videos_are_redone_and_changed_args_replace_the_set(tmp_path):
    out = generate(tmp_path / "s", ClevrArgs(videos=2, frames=4, size=32, seed=0), progress=False)
    first = (out / "labels/clevr_00000.json").stat().st_mtime_ns
    (out / "labels/clevr_00001.json").unlink()  # as if the run had stopped before video 1 finished
    generate(out, ClevrArgs(videos=2, frames=4, size=32, seed=0), progress=False)
    assert (out / "labels/clevr_00000.json").stat().st_mtime_ns == first  # kept, not redone
    assert (out / "labels/clevr_00001.json").is_file()
    assert len(list_videos(out)) == 2
    generate(out, ClevrArgs(videos=1, frames=4, size=32, seed=1), progress=False)
    assert sorted(p.name for p in (out / "videos").iterdir()) == ["clevr_00000.mp4"]
    assert read_meta(out)["args"]["seed"] == 1


def test_bad_input_raises_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="--size"):
        generate(tmp_path / "x", ClevrArgs(videos=1, frames=4, size=33))
    with pytest.raises(ConfigError, match="--min-objects"):
        generate(
            tmp_path / "x", ClevrArgs(videos=1, frames=4, size=32, min_objects=4, max_objects=2)
        )
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="bad.json"):
        load_labels(bad)
    with pytest.raises(DataError, match="meta.json"):
        list_videos(tmp_path)


def test_an_interrupted_run_keeps_the_videos_it_finished(tmp_path, monkeypatch):
    import crobo.datasets.clevr.generate as clevr

    real = clevr.render_video

    def stop_at_second(args, index, out_dir):
        if index == 1:
            raise KeyboardInterrupt
        return real(args, index, out_dir)

    monkeypatch.setattr(clevr, "render_video", stop_at_second)
    with pytest.raises(KeyboardInterrupt):
        generate(tmp_path / "s", ClevrArgs(videos=2, frames=4, size=32), progress=False)
    assert not (tmp_path / "s/labels/clevr_00001.json").exists()
    with pytest.raises(DataError, match="not finished"):
        list_videos(tmp_path / "s")
    kept = (tmp_path / "s/labels/clevr_00000.json").stat().st_mtime_ns
    monkeypatch.setattr(clevr, "render_video", real)
    generate(tmp_path / "s", ClevrArgs(videos=2, frames=4, size=32), progress=False)
    assert (tmp_path / "s/labels/clevr_00000.json").stat().st_mtime_ns == kept
    assert len(list_videos(tmp_path / "s")) == 2
