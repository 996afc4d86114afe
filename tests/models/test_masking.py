import torch

from crobo.models.masking import num_masked, random_masking


def test_exact_counts_for_paper_ratios():
    for ratio, expected in [(0.75, 147), (0.9, 176), (0.95, 186), (0.985, 193)]:
        assert num_masked(196, ratio) == expected
        m = random_masking(torch.rand(5, 196), ratio)
        assert (m.mask.sum(1) == expected).all()
        assert m.ids_keep.shape == (5, 196 - expected)


def test_float_error_does_not_lose_a_patch():
    assert num_masked(10, 0.7) == 7  # 10 * 0.7 = 6.999999...


def test_restore_is_inverse_and_mask_matches_kept_ids():
    noise = torch.rand(3, 49)
    m = random_masking(noise, 0.9)
    ids_shuffle = torch.argsort(noise, dim=1)
    assert torch.equal(torch.gather(ids_shuffle, 1, m.ids_restore), torch.arange(49).expand(3, 49))
    for b in range(3):
        kept = set(m.ids_keep[b].tolist())
        assert kept == {i for i in range(49) if m.mask[b, i] == 0}
        # the kept patches are those with the smallest noise
        assert kept == set(torch.topk(noise[b], len(kept), largest=False).indices.tolist())


def test_per_sample_masks_differ():
    m = random_masking(torch.rand(4, 196), 0.9)
    assert len({tuple(row.tolist()) for row in m.mask}) == 4
