"""crobo.data.lerobot_stats: LeRobot's statistics layout, and the dataset's mean and std
combined exactly from the episodes'."""

import numpy as np

from crobo.data.lerobot_stats import aggregate, episode_stats, sample_indices, video_stats


def test_episodes_aggregate_to_the_statistics_of_all_rows() -> None:
    rng = np.random.default_rng(0)
    parts = [rng.normal(size=(n, 3)) * (1 + n) for n in (4, 9, 1)]  # (T, 3) each
    stats = aggregate([episode_stats({"action": p}, {}) for p in parts])["action"]
    rows = np.concatenate(parts)
    np.testing.assert_allclose(stats["mean"], rows.mean(0))
    np.testing.assert_allclose(stats["std"], rows.std(0))
    np.testing.assert_array_equal(stats["min"], rows.min(0))
    np.testing.assert_array_equal(stats["max"], rows.max(0))
    assert stats["count"].tolist() == [14] and stats["q50"].shape == (3,)


def test_video_statistics_are_per_channel_in_zero_one() -> None:
    frames = np.zeros((5, 8, 8, 3), np.uint8)  # (T, H, W, 3)
    frames[..., 0] = 255
    frames[:, :4, :, 1] = 51  # half the green pixels at 0.2, half at 0
    stats = video_stats(frames)
    assert stats["mean"].shape == (3, 1, 1) and stats["count"].tolist() == [5]
    np.testing.assert_allclose(stats["mean"].ravel(), [1.0, 0.1, 0.0])
    np.testing.assert_allclose(stats["std"].ravel(), [0.0, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(stats["q99"].ravel(), [1.0, 0.2, 0.0])
    np.testing.assert_allclose(stats["q01"].ravel(), [1.0, 0.0, 0.0])


def test_frames_are_sampled_as_lerobot_samples_them() -> None:
    assert sample_indices(7).tolist() == list(range(7))
    assert len(sample_indices(500)) == 105 and len(sample_indices(1000)) == 177
    assert sample_indices(1000)[[0, -1]].tolist() == [0, 999]
