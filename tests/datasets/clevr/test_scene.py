"""Scene geometry of the CLEVR-style generator: arena in view, projection, spawning."""

import numpy as np

from crobo.datasets.clevr import scene


def test_arena_stays_in_view_with_the_tallest_object():
    K, extrinsics = scene.intrinsics(128, 128), scene.world_to_camera()
    corners = np.array([[x, y, 0.0] for x, y in scene.ARENA])
    tops = corners + [0, 0, 2 * scene.SIZES["large"]]
    uv, depth = scene.project(np.concatenate([corners, tops]), K, extrinsics)
    assert (depth > 0).all()
    assert (uv >= 0).all() and (uv <= 128).all(), uv


def test_projection_maps_the_look_at_point_to_the_image_centre():
    uv, depth = scene.project(
        np.array([scene.CAMERA_LOOKAT]), scene.intrinsics(64, 48), scene.world_to_camera()
    )
    np.testing.assert_allclose(uv[0], [32, 24], atol=1e-9)
    np.testing.assert_allclose(
        depth[0], np.linalg.norm(np.subtract(scene.CAMERA_POSITION, scene.CAMERA_LOOKAT))
    )
    R = scene.world_to_camera()[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_spawned_objects_are_inside_the_arena_and_apart():
    for seed in range(20):
        objects = scene.sample_objects(np.random.default_rng(seed), 3, 10)
        assert 3 <= len(objects) <= 10
        for i, a in enumerate(objects):
            assert scene.arena_distance(np.array(a.xy)) >= a.radius
            lo, hi = scene.SPEED_RANGE
            assert lo - 1e-9 <= np.hypot(*a.velocity) <= hi + 1e-9
            for b in objects[i + 1 :]:
                assert np.hypot(a.xy[0] - b.xy[0], a.xy[1] - b.xy[1]) > a.radius + b.radius


def test_arena_distance_sign():
    assert scene.arena_distance(np.array([0.0, 0.0])) > 1
    assert scene.arena_distance(np.array([0.0, -10.0])) < 0
    assert scene.arena_distance(np.array([10.0, 0.0])) < 0


def test_substeps_divide_a_frame_interval_exactly():
    for fps in (5, 12, 24, 30):
        steps, dt = scene.physics_substeps(fps)
        assert dt <= scene.PHYSICS_DT + 1e-12
        assert abs(steps * dt - 1 / fps) < 1e-12
