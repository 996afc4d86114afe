import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import crobo
from crobo.encoders import FrozenEncoder, load_encoder
from crobo.errors import CheckpointError, CroboError
from crobo.models import vit as vit_module
from crobo.models.pretrain import ModelConfig, PretrainModel
from crobo.models.vit import VisionTransformer, ViTConfig


def test_random_encoder_contract():
    enc = load_encoder("random:tiny:3")
    assert isinstance(enc, FrozenEncoder) and enc.embed_dim == 192 and enc.name == "random-tiny"
    imgs = np.random.default_rng(0).integers(0, 256, (3, 100, 150, 3), dtype=np.uint8)
    f = enc(imgs)
    assert f.shape == (3, 192) and f.dtype == torch.float32
    torch.testing.assert_close(
        enc(torch.from_numpy(imgs).permute(0, 3, 1, 2)), f
    )  # channels-first too
    assert not any(p.requires_grad for p in enc.parameters())
    enc.train()
    assert not enc.training
    assert (
        enc.cache_key
        == load_encoder("random:tiny:3").cache_key
        != load_encoder("random:tiny:4").cache_key
    )


def test_random_encoder_of_a_small_architecture():
    enc = load_encoder("random:tiny/8@64:1")
    assert (enc.vit.patch_size, enc.vit.cfg.img_size, enc.resolution) == (8, 64, 64)
    assert enc.name == "random-tiny-8@64"
    assert enc(np.zeros((2, 128, 128, 3), np.uint8)).shape == (2, 192)
    assert enc.cache_key != load_encoder("random:tiny/8@64:2").cache_key
    for bad in ("random:huge", "random:tiny/8@60", "random:tiny:x", "random:tiny/8"):
        with pytest.raises(CheckpointError, match="random:<size>|not a multiple"):
            load_encoder(bad)


def test_preprocessing_is_resize_256_center_crop_224():
    enc = load_encoder("random:tiny")
    x = enc.preprocess(np.zeros((1, 480, 640, 3), np.uint8))
    assert x.shape == (1, 3, 224, 224)
    torch.testing.assert_close(x[0, :, 0, 0], -enc.mean[0, :, 0, 0] / enc.std[0, :, 0, 0])


def test_relatives_checkpoint_dicts_load(tmp_path):
    """MAE / CropMAE / RSP / ToBo save {'model': ...} with decoder keys, sometimes module.
    prefixes."""
    torch.manual_seed(0)
    pm = PretrainModel(
        ModelConfig(
            size="tiny",
            img_size=32,
            decoder_dim=32,
            decoder_depth=1,
            decoder_heads=2,
            mask_count="masked_floor",
        )  # fmt: skip
    )
    enc_sd = pm.encoder.state_dict()
    foreign = {f"module.{k}": v for k, v in enc_sd.items()}
    foreign |= {
        "module.decoder_embed.weight": torch.zeros(32, 192),
        "module.mask_token": torch.zeros(1, 1, 32),
    }
    torch.save({"model": foreign, "epoch": 199}, tmp_path / "mae.pth")
    enc = load_encoder(tmp_path / "mae.pth")
    x = torch.rand(1, 3, 224, 224)
    ref = FrozenEncoder(pm.encoder, "ref")
    torch.testing.assert_close(enc(x), ref(x))


def test_shape_mismatch_and_foreign_files_are_refused(tmp_path):
    sd = VisionTransformer(ViTConfig(size="tiny", img_size=32)).state_dict()
    sd["blocks.0.attn.qkv.weight"] = torch.zeros(10, 192)
    torch.save(sd, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="blocks.0.attn.qkv.weight.*shape"):
        load_encoder(tmp_path / "bad.pt")
    torch.save({"something": [1, 2]}, tmp_path / "odd.pt")
    with pytest.raises(CheckpointError, match="neither a crobo checkpoint"):
        load_encoder(tmp_path / "odd.pt")
    (tmp_path / "x.safetensors").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="safetensors"):
        load_encoder(tmp_path / "x.safetensors")
    with pytest.raises(CheckpointError, match="does not exist"):
        crobo.load_encoder(tmp_path / "missing")


# --- DINOv2 layouts --------------------------------------------------------------------------
# Real ViT-S/14 widths with 2 blocks (VIT_SIZES patched), so files are small and forwards quick.


@pytest.fixture
def two_block_small(monkeypatch):
    monkeypatch.setitem(vit_module.VIT_SIZES, "small", (384, 2, 6))


def dinov2_state(registers: int = 0, seed: int = 0) -> dict[str, torch.Tensor]:
    """A state dict in the official dinov2_vits14(_reg4)_pretrain.pth layout (random values)."""
    g = torch.Generator().manual_seed(seed)
    D, H = 384, 1536

    def r(*shape, s=0.02):
        return torch.randn(*shape, generator=g) * s

    sd = {
        "cls_token": r(1, 1, D),
        "pos_embed": r(1, 1 + 37 * 37, D, s=0.5),
        "mask_token": torch.zeros(1, D),
        "patch_embed.proj.weight": r(D, 3, 14, 14, s=0.05),
        "patch_embed.proj.bias": r(D),
        "norm.weight": 1 + r(D),
        "norm.bias": r(D),
    }
    if registers:
        sd["register_tokens"] = r(1, registers, D, s=0.5)
    for i in range(2):
        b = f"blocks.{i}."
        sd |= {
            b + "norm1.weight": 1 + r(D),
            b + "norm1.bias": r(D),
            b + "attn.qkv.weight": r(3 * D, D, s=0.05),
            b + "attn.qkv.bias": r(3 * D),
            b + "attn.proj.weight": r(D, D, s=0.05),
            b + "attn.proj.bias": r(D),
            b + "ls1.gamma": 0.5 + r(D, s=0.1),
            b + "norm2.weight": 1 + r(D),
            b + "norm2.bias": r(D),
            b + "mlp.fc1.weight": r(H, D, s=0.05),
            b + "mlp.fc1.bias": r(H),
            b + "mlp.fc2.weight": r(D, H, s=0.05),
            b + "mlp.fc2.bias": r(D),
            b + "ls2.gamma": 0.5 + r(D, s=0.1),
        }
    return sd


def dinov2_reference_cls(
    sd: dict[str, torch.Tensor], x: torch.Tensor, registers: int
) -> torch.Tensor:
    """DINOv2's forward written out from its published definition: patch tokens + resized table,
    [CLS], registers after [CLS] without positions, layer-scaled pre-norm blocks, final norm."""
    B, _, Hh, Ww = x.shape
    D, heads = 384, 6
    tok = (
        F.conv2d(x, sd["patch_embed.proj.weight"], sd["patch_embed.proj.bias"], stride=14)
        .flatten(2)
        .transpose(1, 2)
    )
    h, w = Hh // 14, Ww // 14
    grid = sd["pos_embed"][:, 1:].reshape(1, 37, 37, D).permute(0, 3, 1, 2)
    if registers:  # reg models: exact size, antialiased
        grid = F.interpolate(grid, size=(h, w), mode="bicubic", antialias=True)
    else:  # plain models: scale factor with a 0.1 offset
        grid = F.interpolate(grid, scale_factor=((h + 0.1) / 37, (w + 0.1) / 37), mode="bicubic")
    pos = torch.cat([sd["pos_embed"][:, :1], grid.permute(0, 2, 3, 1).reshape(1, h * w, D)], dim=1)
    t = torch.cat([sd["cls_token"].expand(B, -1, -1), tok], dim=1) + pos
    if registers:
        t = torch.cat([t[:, :1], sd["register_tokens"].expand(B, -1, -1), t[:, 1:]], dim=1)
    for i in range(2):
        b = f"blocks.{i}."
        y = F.layer_norm(t, (D,), sd[b + "norm1.weight"], sd[b + "norm1.bias"], eps=1e-6)
        qkv = F.linear(y, sd[b + "attn.qkv.weight"], sd[b + "attn.qkv.bias"]).reshape(
            B, -1, 3, heads, D // heads
        )
        q, k, v = qkv.permute(2, 0, 3, 1, 4)
        a = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(D // heads), -1) @ v
        a = F.linear(
            a.transpose(1, 2).reshape(B, -1, D),
            sd[b + "attn.proj.weight"],
            sd[b + "attn.proj.bias"],
        )
        t = t + a * sd[b + "ls1.gamma"]
        y = F.layer_norm(t, (D,), sd[b + "norm2.weight"], sd[b + "norm2.bias"], eps=1e-6)
        m = F.linear(
            F.gelu(F.linear(y, sd[b + "mlp.fc1.weight"], sd[b + "mlp.fc1.bias"])),
            sd[b + "mlp.fc2.weight"],
            sd[b + "mlp.fc2.bias"],
        )
        t = t + m * sd[b + "ls2.gamma"]
    return F.layer_norm(t, (D,), sd["norm.weight"], sd["norm.bias"], eps=1e-6)[:, 0]


@pytest.mark.parametrize("registers", [0, 4])
def test_dinov2_official_layout_matches_its_definition(tmp_path, two_block_small, registers):
    sd = dinov2_state(registers)
    name = "dinov2_vits14_reg4_pretrain.pth" if registers else "dinov2_vits14_pretrain.pth"
    torch.save(sd, tmp_path / name)
    enc = load_encoder(tmp_path / name)
    cfg = enc.vit.cfg
    assert (cfg.patch_size, cfg.img_size, cfg.layer_scale, cfg.num_registers, cfg.pos_embed) == (
        14,
        518,
        True,
        registers,
        "learned",
    )
    assert (
        enc.load_info["used"] == len(sd) - 1 and enc.load_info["ignored"] == []
    )  # mask_token dropped
    x = torch.rand(2, 3, 224, 224)
    torch.testing.assert_close(
        enc(x), dinov2_reference_cls(sd, enc.preprocess(x), registers), atol=2e-4, rtol=1e-4
    )
    # the position table is really resized (16x16 grid at 224 px), not the 37x37 one
    assert enc.vit.position_table(16, 16).shape == (1, 257, 384)


def test_dinov2_chunked_keys_and_wrapped_dicts_load(tmp_path, two_block_small):
    sd = dinov2_state(0, seed=1)
    chunked = {
        (f"blocks.0.{k[len('blocks.') :]}" if k.startswith("blocks.") else k): v
        for k, v in sd.items()
    }
    torch.save(
        {"model": {f"backbone.{k}": v for k, v in chunked.items()}}, tmp_path / "teacher.pth"
    )
    torch.save(sd, tmp_path / "plain.pth")
    x = torch.rand(1, 3, 224, 224)
    torch.testing.assert_close(
        load_encoder(tmp_path / "teacher.pth")(x), load_encoder(tmp_path / "plain.pth")(x)
    )


def test_dinov2_file_that_does_not_fit_is_refused_with_the_reason(tmp_path, two_block_small):
    sd = dinov2_state(0)
    sd["blocks.1.ls2.gamma"] = torch.ones(100)
    torch.save(sd, tmp_path / "bad.pth")
    with pytest.raises(CheckpointError, match=r"blocks.1.ls2.gamma.*\(100,\).*expects \(384,\)"):
        load_encoder(tmp_path / "bad.pth")
    sd = dinov2_state(0)
    sd["pos_embed"] = sd["pos_embed"][:, :-5]
    torch.save(sd, tmp_path / "bad_pos.pth")
    with pytest.raises(CheckpointError, match="pos_embed.*square patch grid"):
        load_encoder(tmp_path / "bad_pos.pth")
    sd = dinov2_state(4)
    del sd["register_tokens"], sd["blocks.0.ls1.gamma"]
    torch.save(sd, tmp_path / "missing.pth")
    with pytest.raises(CheckpointError, match="missing"):
        load_encoder(tmp_path / "missing.pth")


def test_exported_dinov2_round_trips_and_crobo_layout_is_unchanged(tmp_path, two_block_small):
    from crobo.command import export_main

    torch.save(dinov2_state(4), tmp_path / "d.pth")
    assert export_main([str(tmp_path / "d.pth"), "--out", str(tmp_path / "d.safetensors")]) == 0
    x = torch.rand(1, 3, 224, 224)
    torch.testing.assert_close(
        load_encoder(tmp_path / "d.safetensors")(x), load_encoder(tmp_path / "d.pth")(x)
    )
    own = set(VisionTransformer(ViTConfig(size="tiny", img_size=32)).state_dict())
    assert not any("ls1" in k or "register" in k for k in own) and "pos_embed" in own


def test_a_run_below_224_px_is_evaluated_at_its_own_resolution(tmp_path):
    from evaluation.analysis_inputs import write_tiny_run

    from crobo.command import export_main

    run = write_tiny_run(tmp_path / "run")  # tiny_test: 32 px, patch 16
    enc = load_encoder(run)
    assert (enc.resolution, enc.resize) == (32, 36)  # int(32 x 256 / 224 = 36.6), as timm
    assert enc.preprocess(np.zeros((1, 90, 120, 3), np.uint8)).shape == (1, 3, 32, 32)
    assert export_main([str(run), "--out", str(tmp_path / "e.safetensors")]) == 0
    assert load_encoder(tmp_path / "e.safetensors").resolution == 32
    assert load_encoder(run, resolution=64).resolution == 64  # the caller decides
    full = load_encoder(run, resolution=32, resize=32)  # whole frame, no crop margin
    assert full.preprocess(np.zeros((1, 32, 32, 3), np.uint8)).shape == (1, 3, 32, 32)
    with pytest.raises(CroboError, match="multiple of its patch size 16"):
        load_encoder(run, resolution=40)
    # external encoders and random ones keep the protocols' 256 / 224
    assert load_encoder("random:tiny").resolution == 224
    pm = PretrainModel(ModelConfig(size="tiny", img_size=32, mask_count="masked_floor"))
    torch.save({"model": pm.state_dict()}, tmp_path / "mae.pth")
    assert load_encoder(tmp_path / "mae.pth").resolution == 224
