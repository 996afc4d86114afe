import pytest
import torch

from crobo.models.masking import num_masked, num_visible, random_masking


def test_exact_counts_for_paper_ratios():
    for ratio, expected in [(0.75, 147), (0.9, 176), (0.95, 186), (0.985, 193)]:
        assert num_masked(196, ratio) == expected
        m = random_masking(torch.rand(5, 196), num_visible(196, ratio, "masked_floor"))
        assert (m.mask.sum(1) == expected).all()
        assert m.ids_keep.shape == (5, 196 - expected)


def test_float_error_does_not_lose_a_patch():
    assert num_masked(10, 0.7) == 7  # 10 * 0.7 = 6.999999...


@pytest.mark.parametrize(
    "ratio,paper,relatives",
    # CroBo's paper text masks floor(rN): 20 of 196 visible at 0.9. MAE's `random_masking`
    # (facebookresearch/mae models_mae.py line 130: len_keep = int(L * (1 - mask_ratio))), the
    # same line in RSP models_rsp.py 262, ToBo models_tobo.py 309 and CropMAE
    # models/components/mae/models_mae.py 141, keeps int(N (1 - r)): MAE 49 at 0.75, ToBo 19 at
    # 0.9, SiamMAE 9 at 0.95, CropMAE 2 at 0.985; the official CroBo code (KoreanChirs/CroBo
    # pretraining/models_crobo.py, random_masking) writes the same line: 4 at 0.975.
    [(0.75, 49, 49), (0.9, 20, 19), (0.95, 10, 9), (0.975, 5, 4), (0.985, 3, 2)],
)
def test_visible_counts_of_the_two_rules(ratio, paper, relatives):
    assert num_visible(196, ratio, "masked_floor") == paper
    assert num_visible(196, ratio, "visible_int") == relatives
    assert num_visible(196, ratio) == relatives  # the default is the code's rule
    with pytest.raises(ValueError, match="unknown mask count rule"):
        num_visible(196, ratio, "nearest")


def test_restore_is_inverse_and_mask_matches_kept_ids():
    noise = torch.rand(3, 49)
    m = random_masking(noise, num_visible(49, 0.9))
    ids_shuffle = torch.argsort(noise, dim=1)
    assert torch.equal(torch.gather(ids_shuffle, 1, m.ids_restore), torch.arange(49).expand(3, 49))
    for b in range(3):
        kept = set(m.ids_keep[b].tolist())
        assert kept == {i for i in range(49) if m.mask[b, i] == 0}
        # the kept patches are those with the smallest noise
        assert kept == set(torch.topk(noise[b], len(kept), largest=False).indices.tolist())


def test_per_sample_masks_differ():
    m = random_masking(torch.rand(4, 196), 20)
    assert len({tuple(row.tolist()) for row in m.mask}) == 4


def test_keeping_nothing_or_too_much_is_refused():
    for keep in (0, 50):
        with pytest.raises(ValueError, match="cannot keep"):
            random_masking(torch.rand(2, 49), keep)
