"""The decoder blocks, each as the relative's code orders it (forward hooks record the order).

- cross_self: huiwon-jang/RSP models_rsp.py CSABlock.forward (lines 66-72) and naver-ai/tobo
  models_tobo.py CSABlock.forward, path "csm" (lines 129-134): x + cattn(norm1(x),
  norm_kv1(kvx)); x + attn(norm3(x)); x + mlp2(norm4(x)); path "sm" (line 135, ToBo's
  bottleneck pass) skips the cross-attention; main_pretrain_tobo.py lines 87-88 pick csm / sm.
- post_norm: alexandre-eymael/CropMAE models/components/DecoderBlock.py, __init__ defaults
  (lines 42-43: dim_feedforward 2048, dropout 0.1, norm_first False) and forward (lines
  103-105): norm2(x + mha(x, mem)); norm3(x + ff(x)); norm1(x + sa(x)).
- self_cross: crobo's first block (self-attention, cross-attention on un-normalised source).
"""

import pytest
import torch

from crobo.models.decoder import CrossSelfBlock, Decoder, PostNormBlock, SelfCrossBlock
from crobo.models.pretrain import ModelConfig, PretrainModel


def call_order(block, x, context):
    order = []
    hooks = [
        m.register_forward_hook(lambda mod, inp, out, name=name: order.append((name, inp)))
        for name, m in block.named_children()
        if name != "drop"
    ]
    block(x, context)
    for h in hooks:
        h.remove()
    return order


@pytest.mark.parametrize(
    "kind,expected",
    [
        (CrossSelfBlock, ["norm_q", "norm_kv", "cross_attn", "norm1", "attn", "norm2", "mlp"]),
        (PostNormBlock, ["cross_attn", "norm_cross", "mlp", "norm_mlp", "attn", "norm_self"]),
        (SelfCrossBlock, ["norm1", "attn", "norm_cross", "cross_attn", "norm2", "mlp"]),
    ],
)
def test_block_order(kind, expected):
    torch.manual_seed(0)
    block = kind(16, 2, 32).eval()
    x, src = torch.randn(2, 5, 16), torch.randn(2, 7, 16)
    order = call_order(block, x, src)
    assert [name for name, _ in order] == expected
    inputs = dict(order)
    if kind is CrossSelfBlock:
        assert torch.equal(inputs["norm_kv"][0], src)  # a LayerNorm on the source tokens
    if kind is PostNormBlock:
        assert torch.equal(inputs["cross_attn"][0], x)  # post-norm: the raw sequence goes in
    if kind is SelfCrossBlock:
        assert torch.equal(inputs["cross_attn"][1], src)  # source tokens not normalised
    # without source tokens (ToBo's bottleneck pass) the cross-attention is skipped
    assert "cross_attn" not in [name for name, _ in call_order(block, x, None)]


def test_post_norm_dropout_acts_in_training_only():
    torch.manual_seed(0)
    block = PostNormBlock(16, 2, 32, dropout=0.1)
    x, src = torch.randn(2, 5, 16), torch.randn(2, 7, 16)
    block.train()
    assert not torch.allclose(block(x, src), block(x, src))
    block.eval()
    torch.testing.assert_close(block(x, src), block(x, src), rtol=0, atol=0)


def test_source_positions_are_a_setting():
    # CropMAE models/SiamMAE.py forward_decoder: line 92 x_unmasked = decoder_embed(x_unmasked),
    # no position table (only the masked sequence gets one, line 99)
    for with_pos in (True, False):
        torch.manual_seed(0)
        dec = Decoder(12, 2, 12, context="patches", dim=16, depth=1, num_heads=2, hidden=32,
                      source_positions=with_pos).eval()  # fmt: skip
        seen = []
        dec.decoder_blocks[0].register_forward_hook(
            lambda m, inp, out, seen=seen: seen.append(inp[1])
        )
        src = torch.randn(2, 5, 12)
        dec(torch.randn(2, 2, 12), torch.stack([torch.randperm(4)] * 2), src)
        expected = dec.decoder_embed(src) + (dec.decoder_pos_embed if with_pos else 0)
        torch.testing.assert_close(seen[0], expected)


@pytest.mark.parametrize("block", ["cross_self", "post_norm", "self_cross"])
@pytest.mark.parametrize("context,aux", [("patches", False), ("cls", True)])
def test_every_parameter_of_each_block_gets_a_gradient(block, context, aux):
    cfg = ModelConfig(size="tiny", img_size=32, decoder_dim=32, decoder_depth=2, decoder_heads=2,
                      mask_ratio=0.5, context=context, aux_patches_loss=aux, decoder_block=block,
                      decoder_hidden=48, decoder_dropout=0.1)  # fmt: skip
    model = PretrainModel(cfg)
    torch.manual_seed(1)
    loss, pred, mask = model(torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32), torch.rand(2, 4))
    loss.backward()
    assert [n for n, p in model.named_parameters() if p.grad is None or not p.grad.any()] == []
    assert model.decoder.decoder_blocks[0].mlp.fc1.out_features == 48


def test_cropmae_preset_builds_its_own_decoder():
    from crobo.config import load_config

    model = PretrainModel(load_config("cropmae_vits16").model)
    blocks = model.decoder.decoder_blocks
    assert len(blocks) == 4 and all(isinstance(b, PostNormBlock) for b in blocks)
    assert blocks[0].mlp.fc1.out_features == 2048 and blocks[0].attn.num_heads == 8
    assert blocks[0].attn.dropout == 0.1 and not model.decoder.source_positions
