import numpy as np
import pytest
import torch

import crobo
from crobo.encoders import FrozenEncoder, load_encoder
from crobo.errors import CheckpointError
from crobo.models.pretrain import ModelConfig, PretrainModel
from crobo.models.vit import ViTConfig, VisionTransformer


def test_random_encoder_contract():
    enc = load_encoder("random:tiny:3")
    assert isinstance(enc, FrozenEncoder) and enc.embed_dim == 192 and enc.name == "random-tiny"
    imgs = np.random.default_rng(0).integers(0, 256, (3, 100, 150, 3), dtype=np.uint8)
    f = enc(imgs)
    assert f.shape == (3, 192) and f.dtype == torch.float32
    torch.testing.assert_close(enc(torch.from_numpy(imgs).permute(0, 3, 1, 2)), f)  # channels-first too
    assert not any(p.requires_grad for p in enc.parameters())
    enc.train()
    assert not enc.training
    assert enc.cache_key == load_encoder("random:tiny:3").cache_key != load_encoder("random:tiny:4").cache_key


def test_preprocessing_is_resize_256_center_crop_224():
    enc = load_encoder("random:tiny")
    x = enc.preprocess(np.zeros((1, 480, 640, 3), np.uint8))
    assert x.shape == (1, 3, 224, 224)
    torch.testing.assert_close(x[0, :, 0, 0], -enc.mean[0, :, 0, 0] / enc.std[0, :, 0, 0])


def test_relatives_checkpoint_dicts_load(tmp_path):
    """MAE / CropMAE / RSP / ToBo save {'model': ...} with decoder keys, sometimes module. prefixes."""
    torch.manual_seed(0)
    pm = PretrainModel(ModelConfig(size="tiny", img_size=32, decoder_dim=32, decoder_depth=1, decoder_heads=2))
    enc_sd = pm.encoder.state_dict()
    foreign = {f"module.{k}": v for k, v in enc_sd.items()}
    foreign |= {"module.decoder_embed.weight": torch.zeros(32, 192), "module.mask_token": torch.zeros(1, 1, 32)}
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
