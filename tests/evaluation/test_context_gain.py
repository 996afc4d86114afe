import json

import numpy as np
import pytest
import torch
import torch.nn as nn
from analysis_inputs import write_images, write_tiny_run
from conftest import run_cli

from crobo.errors import CroboError
from crobo.evaluation import context_gain
from crobo.models.pretrain import ModelConfig, PretrainModel

P = 8  # patch side of the hand-built models


class MeanColourEncoder(nn.Module):
    """[CLS] = the image's mean colour; patch tokens carry nothing (zeros)."""

    def forward_features(self, x: torch.Tensor, ids_keep: torch.Tensor | None = None):
        B = len(x)
        K = ids_keep.shape[1] if ids_keep is not None else (x.shape[-1] // P) ** 2
        return torch.cat([x.mean((2, 3))[:, None], torch.zeros(B, K, 3)], 1)  # (B, 1+K, 3)


class BroadcastDecoder(nn.Module):
    """Predicts every pixel as the source [CLS] colour (uses_cls) or as 0 (ignores it)."""

    def __init__(self, uses_cls: bool):
        super().__init__()
        self.uses_cls = uses_cls

    def forward(self, tgt_tokens, ids_restore, source_tokens):
        B, N = ids_restore.shape
        colour = source_tokens[:, 0] if self.uses_cls else torch.zeros(B, 3)  # (B, 3)
        return colour.repeat(1, P * P)[:, None].expand(B, N, P * P * 3)  # (B, N, P) patchified


def hand_built(uses_cls: bool) -> PretrainModel:
    cfg = ModelConfig(
        size="tiny",
        img_size=32,
        patch_size=P,
        norm_pix_loss=False,
        decoder_dim=32,
        decoder_depth=1,
        decoder_heads=2,
    )
    model = PretrainModel(cfg)
    model.encoder, model.decoder = MeanColourEncoder(), BroadcastDecoder(uses_cls)
    return model


def solid_pairs(clips: int = 6, per_clip: int = 3):
    """Source and target of pair i: the same solid colour, one colour per clip (plus a little
    per-pair shade), so only the source says what the hidden target patches hold."""
    rng = np.random.default_rng(0)
    colours = rng.normal(size=(clips, 3))
    names, rows = [], []
    for c in range(clips):
        for _ in range(per_clip):
            names.append(f"clip{c}")
            rows.append(colours[c] + 0.05 * rng.normal(size=3))
    img = torch.tensor(np.array(rows), dtype=torch.float32)[:, :, None, None].expand(-1, 3, 32, 32)
    noise = torch.rand(len(rows), 16, generator=torch.Generator().manual_seed(0))
    return img.contiguous(), img.contiguous(), noise, names


def test_gain_is_positive_when_the_decoder_uses_the_cls_and_zero_when_it_ignores_it():
    src, tgt, noise, names = solid_pairs()
    uses = context_gain.summarise(
        context_gain.losses(hand_built(True), src, tgt, noise, names), names
    )
    assert uses["loss_own"] < 0.01 < uses["loss_other"]
    assert uses["gain"] > 0.5 and uses["gain_ci95"][0] > 0 and uses["blank_gain"] > 0
    assert uses["gain_ci95"][0] < uses["gain"] < uses["gain_ci95"][1]
    assert uses["pairs"] == 18 and uses["clips"] == 6
    ignores = context_gain.summarise(
        context_gain.losses(hand_built(False), src, tgt, noise, names), names
    )
    assert ignores["gain"] == 0 and ignores["gain_ci95"] == [0, 0]
    assert ignores["loss_own"] == ignores["loss_other"] == ignores["loss_zeros"] > 0.1


def test_another_clip_is_always_a_different_clip():
    assert context_gain.other_clip(["a", "a", "b", "c", "c"]).tolist() == [2, 2, 3, 0, 0]
    with pytest.raises(CroboError, match="at least two clips"):
        context_gain.other_clip(["a", "a"])
    model = hand_built(True)
    model.cfg = ModelConfig(size="tiny", img_size=32, patch_size=P, context="none")
    src, tgt, noise, names = solid_pairs(2, 1)
    with pytest.raises(CroboError, match="no source view"):
        context_gain.losses(model, src, tgt, noise, names)


def test_recon_cli_reports_the_gain_with_an_interval(tmp_path):
    run = write_tiny_run(tmp_path / "run")
    images = write_images(tmp_path / "imgs", 4)
    out = tmp_path / "out"
    proc = run_cli(
        "eval",
        "recon",
        "--encoder",
        str(run),
        "--images",
        str(images),
        "--out",
        str(out),
        "--samples",
        "2",
        "--gain-pairs",
        "12",
    )
    g = json.loads((out / "results.json").read_text())["context_gain"]
    assert g["pairs"] == 12 and g["clips"] == 4
    lo, hi = g["gain_ci95"]
    assert lo <= g["gain"] <= hi and np.isfinite([lo, hi]).all()
    assert np.isclose(g["loss_other"] - g["loss_own"], g["gain"], atol=1e-6)  # 3 pairs per clip
    assert "context gain" in proc.stdout
    res = run_cli(
        "eval",
        "recon",
        "--encoder",
        str(run),
        "--images",
        str(images),
        "--out",
        str(tmp_path / "o2"),
        "--samples",
        "2",
        "--gain-pairs",
        "0",
    )
    assert "context gain" not in res.stdout
    assert json.loads((tmp_path / "o2" / "results.json").read_text())["context_gain"] is None
