import math

import numpy as np
import pytest
import torch

from crobo.models.pos_embed import sincos_2d
from crobo.models.vit import VisionTransformer, ViTConfig


def mae_reference_table(dim, grid):
    """MAE's published recipe, re-derived in numpy independently of crobo's code."""

    def one_d(d, pos):
        omega = 1.0 / 10000 ** (np.arange(d // 2, dtype=np.float64) / (d / 2.0))
        out = np.outer(pos.reshape(-1), omega)
        return np.concatenate([np.sin(out), np.cos(out)], axis=1)

    gw, gh = np.meshgrid(np.arange(grid, dtype=np.float32), np.arange(grid, dtype=np.float32))
    emb = np.concatenate([one_d(dim // 2, gw), one_d(dim // 2, gh)], axis=1)
    return np.concatenate([np.zeros((1, dim)), emb], axis=0)


def test_position_table_matches_mae_recipe():
    ours = sincos_2d(64, 5, 5).numpy()
    np.testing.assert_allclose(ours, mae_reference_table(64, 5), atol=1e-6)
    assert np.all(ours[0] == 0)


def test_timm_key_layout():
    keys = set(VisionTransformer(ViTConfig(size="tiny", img_size=32)).state_dict())
    for k in [
        "patch_embed.proj.weight",
        "patch_embed.proj.bias",
        "cls_token",
        "pos_embed",
        "norm.weight",
        "blocks.0.norm1.weight",
        "blocks.0.attn.qkv.weight",
        "blocks.0.attn.proj.bias",
        "blocks.11.norm2.bias",
        "blocks.11.mlp.fc1.weight",
        "blocks.11.mlp.fc2.bias",
    ]:
        assert k in keys, k


@pytest.mark.parametrize(
    "size,dim,params_m", [("tiny", 192, 5.5), ("small", 384, 21.7), ("base", 768, 85.8)]
)
def test_sizes(size, dim, params_m):
    vit = VisionTransformer(ViTConfig(size=size))
    assert vit.embed_dim == dim
    n = sum(p.numel() for p in vit.parameters()) / 1e6
    assert math.isclose(n, params_m, rel_tol=0.02)


def test_subset_encoding_and_other_sizes():
    vit = VisionTransformer(ViTConfig(size="tiny", img_size=64))
    x = torch.randn(2, 3, 64, 64)
    assert vit.forward_features(x).shape == (2, 17, 192)
    ids = torch.tensor([[0, 5, 9], [1, 2, 15]])
    assert vit.forward_features(x, ids).shape == (2, 4, 192)
    assert vit(torch.randn(1, 3, 96, 128)).shape == (1, 192)  # other grid: table recomputed
    with pytest.raises(ValueError, match="divisible"):
        vit(torch.randn(1, 3, 50, 64))


def test_subset_encoding_equals_encoding_those_patches_alone():
    """Gathering kept tokens before the blocks = a ViT over exactly those patches (with their
    positions)."""
    torch.manual_seed(0)
    vit = VisionTransformer(ViTConfig(size="tiny", img_size=32)).eval()
    x = torch.randn(1, 3, 32, 32)
    full_tokens = vit.patch_embed(x) + vit.pos_embed[:, 1:]
    ids = torch.tensor([[3, 0]])
    h = torch.cat([vit.cls_token + vit.pos_embed[:, :1], full_tokens[:, [3, 0]]], dim=1)
    for blk in vit.blocks:
        h = blk(h)
    torch.testing.assert_close(vit.forward_features(x, ids), vit.norm(h))


def test_unknown_size_names_valid_ones():
    with pytest.raises(ValueError, match="tiny, small, base, large"):
        ViTConfig(size="huge")


def test_cpu_bf16_attention_path_matches_sdpa():
    import torch.nn.functional as F

    from crobo.models.vit import attention

    torch.manual_seed(0)
    q, k, v = (torch.randn(2, 3, 17, 16) for _ in range(3))
    ref = F.scaled_dot_product_attention(q, k, v)
    torch.testing.assert_close(attention(q, k, v), ref)  # fp32: the library kernel itself
    got = attention(q.bfloat16(), k.bfloat16(), v.bfloat16())  # bf16 on CPU: matmuls + softmax
    assert got.dtype == torch.bfloat16
    torch.testing.assert_close(got.float(), ref, atol=3e-2, rtol=3e-2)
