import pytest
import torch

from crobo.models.pretrain import (
    ModelConfig,
    PretrainModel,
    masked_mse,
    patch_targets,
    patchify,
    unpatchify,
)

# 4 patches: the default count (int(N(1-r))) keeps none at 90%, so these keep floor's one
SMALL = dict(
    size="tiny", img_size=32, decoder_dim=32, decoder_depth=2, decoder_heads=2,
    mask_count="masked_floor",
)  # fmt: skip


def batch(B=3, N=4, size=32):
    torch.manual_seed(1)
    return torch.randn(B, 3, size, size), torch.randn(B, 3, size, size), torch.rand(B, N)


@pytest.mark.parametrize(
    "context,aux", [("none", False), ("cls", False), ("cls", True), ("patches", False)]
)
def test_every_parameter_gets_a_gradient(context, aux):
    model = PretrainModel(
        ModelConfig(context=context, aux_patches_loss=aux, mask_ratio=0.5, **SMALL)
    )
    loss, pred, mask = model(*batch())
    loss.backward()
    missing = [
        n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0
    ]
    assert missing == []
    assert pred.shape == (3, 4, 16 * 16 * 3) and mask.shape == (3, 4)


def test_patchify_round_trip():
    x = torch.randn(2, 3, 32, 48)
    p = patchify(x, 16)
    assert p.shape == (2, 6, 768)
    torch.testing.assert_close(unpatchify(p, 16, 2, 3), x)
    # patch 1 is the top row's second patch
    torch.testing.assert_close(p[0, 1].view(16, 16, 3), x[0, :, :16, 16:32].permute(1, 2, 0))


def test_loss_ignores_visible_target_pixels():
    target = torch.randn(2, 3, 32, 32)
    pred = torch.randn(2, 4, 768)
    mask = torch.tensor([[1.0, 0, 1, 0], [0, 1, 1, 1]])
    base = masked_mse(pred, patch_targets(target, 16, True), mask)
    changed = target.clone()
    changed[0, :, :16, 16:] += 5.0  # patch 1 of sample 0: visible
    assert torch.equal(base, masked_mse(pred, patch_targets(changed, 16, True), mask))
    changed[0, :, :16, :16] *= 3.0  # patch 0 of sample 0: masked
    changed[0, :, :16, :16] += torch.randn(3, 16, 16)
    assert not torch.equal(base, masked_mse(pred, patch_targets(changed, 16, True), mask))


def test_norm_pix_targets_use_unbiased_variance():
    t = patch_targets(torch.randn(1, 3, 16, 16), 16, True)
    assert torch.allclose(t.mean(-1), torch.zeros(1, 1), atol=1e-5)
    assert torch.allclose(t.var(-1), torch.ones(1, 1), atol=1e-4)


def _decoder_inputs(model, B=2):
    src_tokens = torch.randn(B, 5, 192)
    tgt_tokens = torch.randn(B, 3, 192)
    ids_restore = torch.stack([torch.randperm(4) for _ in range(B)])
    return tgt_tokens, ids_restore, src_tokens


def test_cls_context_sees_only_the_source_cls():
    model = PretrainModel(ModelConfig(context="cls", **SMALL)).eval()
    tgt, ids, src = _decoder_inputs(model)
    pred = model.decoder(tgt, ids, src)
    other = src.clone()
    other[:, 1:] = torch.randn_like(other[:, 1:])  # new source patch tokens, same source [CLS]
    torch.testing.assert_close(model.decoder(tgt, ids, other), pred, rtol=0, atol=0)
    other[:, 0] += 1.0  # the [CLS] itself does matter
    assert not torch.allclose(model.decoder(tgt, ids, other), pred)


def test_patches_context_sees_source_patches():
    model = PretrainModel(ModelConfig(context="patches", **SMALL)).eval()
    tgt, ids, src = _decoder_inputs(model)
    other = src.clone()
    other[:, 1:] = torch.randn_like(other[:, 1:])
    assert not torch.allclose(model.decoder(tgt, ids, other), model.decoder(tgt, ids, src))


def test_config_validation():
    with pytest.raises(ValueError, match="context"):
        ModelConfig(context="everything")
    with pytest.raises(ValueError, match="mask_ratio"):
        ModelConfig(mask_ratio=1.0)
