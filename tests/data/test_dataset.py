import torch
from conftest import ArraySource

from crobo.data.dataset import PretrainDataset, flatten_repeats
from crobo.data.views import ViewConfig, ViewSampler


def make(target="crop", seed=0):
    return PretrainDataset(
        ArraySource(), ViewSampler(ViewConfig(target=target, frame_gap=(1, 4)), 32), 3, 4, seed
    )


def test_sample_shapes_and_determinism():
    ds = make()
    a = ds[(0, 2)]
    assert a["source"].shape == (3, 32, 32, 3) and a["source"].dtype == torch.uint8
    assert a["noise"].shape == (3, 4)
    b = make()[(0, 2)]
    for k in a:
        assert torch.equal(a[k], b[k])
    c = ds[(1, 2)]  # another pass: other draws
    assert not torch.equal(a["noise"], c["noise"])
    assert not torch.equal(make(seed=1)[(0, 2)]["noise"], a["noise"])


def test_repeats_are_independent_pairs_and_flatten():
    ds = make("later_crop")
    s = ds[(0, 0)]
    assert not torch.equal(s["target"][0], s["target"][1])
    batch = flatten_repeats({k: torch.stack([s[k], ds[(0, 1)][k]]) for k in s})
    assert batch["source"].shape == (6, 32, 32, 3)
