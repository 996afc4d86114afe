"""The optional ViT parts used for foreign encoders (DINOv2): off by default, shapes as
documented."""

import torch

from crobo.models.vit import VisionTransformer, ViTConfig, resize_pos_table


def test_defaults_keep_crobo_layout():
    keys = set(VisionTransformer(ViTConfig(size="tiny", img_size=32)).state_dict())
    assert not any(".ls1." in k or ".ls2." in k or k == "register_tokens" for k in keys)
    assert "pos_embed" not in dict(
        VisionTransformer(ViTConfig(size="tiny", img_size=32)).named_parameters()
    )


def test_registers_are_left_out_of_the_output_and_learned_tables_resize():
    cfg = ViTConfig(
        size="tiny",
        img_size=28,
        patch_size=14,
        layer_scale=True,
        num_registers=4,
        pos_embed="learned",
    )
    vit = VisionTransformer(cfg)
    assert vit.register_tokens.shape == (1, 4, 192) and vit.blocks[0].ls1.gamma.shape == (192,)
    x = torch.rand(2, 3, 56, 42)
    assert vit.forward_features(x).shape == (2, 1 + 4 * 3, 192)
    before = vit(x)
    with torch.no_grad():
        vit.register_tokens.normal_()
    assert not torch.allclose(vit(x), before)  # registers take part in attention
    table = torch.randn(1, 1 + 9, 8)
    same = resize_pos_table(table, 3, 3)
    torch.testing.assert_close(same, table)  # exact-size bicubic at the same grid is the identity
    bigger = resize_pos_table(table, 5, 4, offset=0.1)
    assert bigger.shape == (1, 21, 8) and torch.equal(bigger[:, :1], table[:, :1])
