import json

import numpy as np
import pytest

from crobo.evaluation.common import mean_ci, prepare_out, write_json


def test_mean_ci_is_a_t_interval_and_one_value_has_none():
    ci = mean_ci([1.0, 2.0, 3.0])  # sd 1, sem 1/sqrt(3), t(0.975, 2) = 4.302653
    assert ci.mean == 2.0 and ci.n == 3 and ci.std == pytest.approx(1.0)
    assert ci.half_width == pytest.approx(4.302653 / 3**0.5, rel=1e-5)
    assert ci.as_dict() == {"mean": 2.0, "ci95": ci.half_width, "std": ci.std, "n": 3}
    one = mean_ci([5.0])
    assert (one.half_width, one.n, str(one)) == (0.0, 1, "5.0")
    assert one.as_dict()["ci95"] is None
    with pytest.raises(ValueError, match="no values"):
        mean_ci([])


def test_results_are_strict_json_and_not_replaced_without_force(tmp_path):
    out = prepare_out(tmp_path / "out", force=False)
    assert not out.exists()  # created by what writes into it
    write_json(out / "results.json", {"a": float("nan"), "b": [1.0, float("inf")]})
    assert json.loads((out / "results.json").read_text()) == {"a": None, "b": [1.0, None]}
    with pytest.raises(Exception, match="--force"):
        prepare_out(out, force=False)
    assert prepare_out(out, force=True) == out
    assert np.isfinite(mean_ci([1.0, 2.0]).half_width)


def test_embed_clips_batches_across_clips_and_gives_each_clip_its_own_frames(tmp_path):
    """Frames gathered across clips into one ViT batch come back to the right clip in order,
    equal to encoding each clip alone; a broken clip between them is dropped, not mixed in."""
    import torch
    from straightness_inputs import frames_folder

    from crobo.encoders import load_encoder
    from crobo.evaluation.clips import find_clips
    from crobo.evaluation.common import embed_clips

    for i, n in enumerate((5, 3, 7)):
        frames_folder(tmp_path / "clips" / f"c{i}", n, seed=i)
    (tmp_path / "clips" / "c1b.mp4").write_bytes(b"not a video")  # sorts between c1 and c2
    clips = find_clips([tmp_path / "clips"])
    torch.manual_seed(0)
    enc = load_encoder("random:tiny/8@32", device="cpu")
    together = embed_clips([enc], clips, 0, 0, batch=4, progress=False, stride=2)
    alone = {
        c.name: embed_clips([enc], [c], 0, 0, batch=1, progress=False, stride=2)
        for c in clips
        if c.name != "c1b.mp4"
    }
    got = together.features[enc.name]
    assert [n for n, _ in together.skipped] == ["c1b.mp4"]
    assert sorted(got) == ["c0", "c1", "c2"] and together.frames == 3 + 2 + 4
    for name, traj in alone.items():
        assert got[name].shape == (len(range(0, {"c0": 5, "c1": 3, "c2": 7}[name], 2)), 192)
        np.testing.assert_allclose(got[name], traj.features[enc.name][name], atol=1e-5)
