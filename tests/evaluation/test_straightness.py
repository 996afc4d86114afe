import json

import numpy as np
import pytest
from conftest import run_cli, run_cli_here
from straightness_inputs import frames_folder

from crobo.evaluation.clips import find_clips, iter_chunks, prefetch
from crobo.evaluation.straightness import RunningCurvature, curvature, pca_2d


def test_straight_trajectory_has_zero_curvature():
    t = np.arange(20, dtype=np.float64)[:, None]
    z = t * np.random.default_rng(0).normal(size=(1, 64)) + 3.0  # points on a line, even spacing
    assert curvature(z).shape == (18,)
    # the protocol's u = v / (|v| + 1e-8) is a hair short of unit length: arccos(1 - ~1e-9) ~ 0.004
    # deg
    np.testing.assert_allclose(curvature(z), 0.0, atol=0.02)
    z_uneven = (t**2) * np.ones((1, 8))  # still a line, uneven steps
    np.testing.assert_allclose(curvature(z_uneven), 0.0, atol=0.02)


@pytest.mark.parametrize("angle", [30.0, 90.0, 135.0])
def test_zigzag_has_its_known_angle(angle):
    a = np.deg2rad(angle)
    steps = np.array([[1.0, 0.0], [np.cos(a), np.sin(a)]])  # alternate two directions at `angle`
    z = np.concatenate([np.zeros((1, 2)), np.cumsum(np.tile(steps, (10, 1)), axis=0)])
    np.testing.assert_allclose(curvature(z), angle, atol=0.02)


def test_random_high_dimensional_steps_are_near_90_degrees():
    z = np.cumsum(np.random.default_rng(1).normal(size=(200, 4096)), axis=0)
    c = curvature(z)
    assert abs(c.mean() - 90.0) < 1.0
    back = np.array([[0.0], [1.0], [0.0], [1.0], [0.0]]) * np.ones(
        (1, 5)
    )  # jitter: steps point back
    np.testing.assert_allclose(curvature(back), 180.0, atol=0.02)


def test_running_curvature_matches_the_batch_one_chunk_by_chunk():
    frames = np.random.default_rng(2).integers(0, 256, (11, 6, 5, 3), dtype=np.uint8)
    run = RunningCurvature()
    for part in np.array_split(frames, 4):
        run.push(part)
    np.testing.assert_allclose(run.angles, curvature(frames.astype(np.float64)), atol=1e-6)


def test_pca():
    xy, share = pca_2d(np.outer(np.arange(10.0), np.ones(7)))
    assert xy.shape == (10, 2) and share[0] > 0.999


def test_davis_root_and_frame_folders_are_found(tmp_path):
    davis = tmp_path / "DAVIS"
    for name, n in (("bear", 6), ("cows", 4), ("dog", 5)):
        frames_folder(davis / "JPEGImages" / "480p" / name, n, len(name))
    (davis / "ImageSets" / "2017").mkdir(parents=True)
    (davis / "ImageSets" / "2017" / "val.txt").write_text("bear\ncows\n")
    clips = find_clips([davis])
    assert [c.name for c in clips] == ["bear", "cows"]
    skipped = []
    chunks = list(prefetch(iter_chunks(clips, frames=5, batch=2, min_frames=5, skipped=skipped)))
    assert [(c.clip, len(c.frames), c.last) for c in chunks] == [
        (0, 2, False),
        (0, 2, False),
        (0, 1, True),
    ]
    assert skipped[0][0] == "cows"
    assert [c.name for c in find_clips([davis / "JPEGImages"])] == [
        "480p/bear",
        "480p/cows",
        "480p/dog",
    ]


def test_cli_on_frame_folders_and_a_real_video(tmp_path):
    import iscc_samples

    video = next(p for p in iscc_samples.videos() if p.suffix == ".mp4")
    a = frames_folder(tmp_path / "clips" / "a", 6, 0)
    frames_folder(tmp_path / "clips" / "b", 3, 1)  # too short: skipped
    out = tmp_path / "out"
    run_cli(
        "eval",
        "straightness",
        "--encoder",
        "random:tiny",
        "--encoder",
        "random:tiny:1",
        "--videos",
        str(tmp_path / "clips"),
        str(video),
        "--frames",
        "6",
        "--out",
        str(out),
        "--batch",
        "4",
        "--threads",
        "1",
    )
    res = json.loads((out / "results.json").read_text())
    assert res["videos"] == ["a", video.name] and res["skipped"][0]["video"] == "b"
    assert set(res["summary"]) == {"random-tiny#1", "random-tiny#2", "pixels"}
    for row in res["summary"].values():
        assert row["n"] == 2 and 0 <= row["mean"] <= 180 and row["ci95"] is not None
    assert (
        res["per_video"]["pixels"]["a"] < 1.0
    )  # a brightness ramp is a straight line in pixels (until clipping)
    for fig in res["figures"].values():
        assert (out / fig).stat().st_size > 1000
    assert len([k for k in res["figures"] if k.startswith("pca/")]) == 2
    again = run_cli_here(
        "eval",
        "straightness",
        "--encoder",
        "random:tiny",
        "--videos",
        str(a),
        "--out",
        str(out),
        check=False,
    )
    assert again.returncode == 1 and "--force" in again.stderr


def test_broken_videos_are_skipped_with_a_reason_and_loader_errors_reach_the_caller(tmp_path):
    good = frames_folder(tmp_path / "clips" / "good", 4, 0)
    (tmp_path / "clips" / "broken.mp4").write_bytes(b"not a video at all")
    clips = find_clips([tmp_path / "clips"])
    skipped = []
    chunks = list(prefetch(iter_chunks(clips, frames=4, batch=8, skipped=skipped)))
    assert [n for n, _ in skipped] == ["broken.mp4"] and "not a readable video" in skipped[0][1]
    assert [len(c.frames) for c in chunks if not c.extra.get("broken")] == [4]
    with pytest.raises(Exception, match="not a readable video"):
        list(
            prefetch(iter_chunks(clips, frames=4, batch=8))
        )  # without a skip list the error propagates
    assert good.is_dir()


def test_fewer_than_three_frames_is_a_clear_error_and_the_json_stays_strict(tmp_path):
    short = frames_folder(tmp_path / "v" / "short", 2, seed=0)
    out = tmp_path / "out"
    r = run_cli_here("eval", "straightness", "--encoder", "random:tiny", "--videos", str(short),
                "--out", str(out), "--frames", "2", check=False)  # fmt: skip
    assert r.returncode == 1 and "needs at least 3 frames" in r.stderr
    r = run_cli_here("eval", "straightness", "--encoder", "random:tiny", "--videos", str(short),
                "--out", str(out), "--frames", "0", "--min-frames", "0", check=False)  # fmt: skip
    assert r.returncode == 1 and "a curvature needs 3 frames or more" in r.stderr
    assert not out.exists()  # a refused input leaves no empty folder
    frames_folder(tmp_path / "v" / "long", 6, seed=1)
    args = ["--videos", str(tmp_path / "v"), "--out", str(out), "--frames", "0"]
    run_cli("eval", "straightness", "--encoder", "random:tiny", *args, "--min-frames", "0")

    def no_nan(token):
        raise AssertionError(f"{token} in results.json")

    res = json.loads((out / "results.json").read_text(), parse_constant=no_nan)
    assert res["videos"] == ["long"]
    assert res["skipped"] == [
        {"video": "short", "reason": "fewer than 3 frames: a curvature needs two steps"}
    ]
