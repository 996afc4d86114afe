import json

import numpy as np
import pytest
import torch
from analysis_inputs import write_images, write_tiny_run
from conftest import run_cli, run_cli_here

from crobo.command import export_main
from crobo.errors import CheckpointError, ConfigError
from crobo.evaluation import recon
from crobo.evaluation.clips import image_clips


@pytest.fixture
def tiny_run(tmp_path):
    return write_tiny_run(tmp_path / "run")


def test_recon_cli_writes_a_figure_per_sample_seeded(tmp_path, tiny_run):
    images = write_images(tmp_path / "imgs", 3)
    out = tmp_path / "out"
    run_cli(
        "eval",
        "recon",
        "--encoder",
        str(tiny_run),
        "--images",
        str(images),
        "--out",
        str(out),
        "--samples",
        "4",
        "--mask-ratio",
        "0.5",
    )
    res = json.loads((out / "results.json").read_text())
    assert (
        res["mask_ratio"] == 0.5 and len(res["samples"]) == 4 and res["views"]["target"] == "crop"
    )
    assert [s["clip"] for s in res["samples"]] == [
        "img_0.png",
        "img_1.png",
        "img_2.png",
        "img_0.png",
    ]
    assert all(np.isfinite(res["masked_mse"]["per_sample"]))
    for fig in res["figures"].values():
        assert (out / fig).stat().st_size > 1000
    assert len(res["figures"]) == 5  # grid + one per sample
    again = recon.run(
        str(tiny_run), image_clips([images]), tmp_path / "again", samples=4, mask_ratio=0.5
    )
    assert again["masked_mse"] == res["masked_mse"] and again["samples"] == res["samples"]


def test_the_decoder_really_uses_the_reference_cls(tmp_path, tiny_run):
    """Same target and mask, different reference views -> different reconstructions."""
    model, cfg, _ = recon.load_pretrain_model(tiny_run)
    torch.manual_seed(0)
    tgt = torch.randn(1, 3, 32, 32)
    noise = torch.rand(1, 4)
    preds = [model(torch.randn(1, 3, 32, 32), tgt, noise)[1] for _ in range(2)]
    assert not torch.allclose(preds[0], preds[1])


def test_bare_encoders_get_a_clear_error(tmp_path, tiny_run):
    with pytest.raises(CheckpointError, match="decoder"):
        recon.load_pretrain_model("random:tiny")
    export_main([str(tiny_run), "--out", str(tmp_path / "e.safetensors")])
    with pytest.raises(CheckpointError, match="decoder"):
        recon.load_pretrain_model(tmp_path / "e.safetensors")
    torch.save(
        {"model": torch.load(tiny_run / "checkpoints" / "last.pt", weights_only=True)["model"]},
        tmp_path / "m.pth",
    )
    with pytest.raises(CheckpointError, match="pre-training checkpoint"):
        recon.load_pretrain_model(tmp_path / "m.pth")
    model, cfg, _ = recon.load_pretrain_model(tiny_run)
    with pytest.raises(ConfigError):
        recon.override_config(cfg, None, "nonsense", None, None, None)
    proc = run_cli_here(
        "eval",
        "recon",
        "--encoder",
        "random:tiny",
        "--images",
        str(write_images(tmp_path / "i", 1)),
        "--out",
        str(tmp_path / "o"),
        check=False,
    )
    assert proc.returncode == 1 and "decoder" in proc.stderr
