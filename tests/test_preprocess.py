"""FrozenEncoder.preprocess against the protocols' transform, torchvision's Resize(short,
BICUBIC) -> CenterCrop(S) -> ToTensor -> Normalize on PIL images, restated here with Pillow
alone (torchvision is not in the default install); and, marked slow, crobo's [CLS] from uint8
frames against timm's own transform and model in .venv-timm (scripts/setup_timm_env.sh)."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from crobo.encoders import center_crop_box, load_encoder, protocol_resize, resized_size

REPO = Path(__file__).resolve().parents[1]
TIMM_PY = REPO / ".venv-timm" / "bin" / "python"
# (H, W): odd margins (crop offsets x.5, where round and floor part), near-square, square,
# landscape and portrait; 400 x 100 shrinks the height by more than twice the width, where
# Pillow >= 13 resamples vertically first
SIZES = [(80, 96), (240, 320), (255, 257), (224, 224), (320, 240), (400, 100)]
ENCODERS = {64: "random:tiny/8@64", 224: "random:tiny"}


def torchvision_on_pil(image: np.ndarray, short: int, crop: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (crop, crop, 3) uint8 as torchvision does on a PIL image: Resize(short)
    sets the shorter side to `short` and the longer to int(short * long / shorter)
    (torchvision/transforms/functional.py, _compute_resized_output_size), resampled by PIL's
    bicubic; CenterCrop offsets int(round((H - crop) / 2.0)) (functional.py, center_crop)."""
    H, W = image.shape[:2]
    if W <= H:
        h, w = int(short * H / W), short
    else:
        h, w = short, int(short * W / H)
    pil = Image.fromarray(image)
    if (h, w) != (H, W):
        pil = pil.resize((w, h), Image.BICUBIC)
    top, left = int(round((h - crop) / 2.0)), int(round((w - crop) / 2.0))
    return np.asarray(pil.crop((left, top, left + crop, top + crop)))


def frames(n: int, H: int, W: int, seed: int = 0) -> np.ndarray:
    """(n, H, W, 3) uint8: noise (the hardest input for a resampler) over a smooth gradient."""
    rng = np.random.default_rng(seed)
    ramp = np.linspace(0, 255, W)[None, :, None] * np.linspace(0.2, 1, H)[:, None, None]
    noise = rng.integers(-60, 61, (n, H, W, 3))
    return np.clip(ramp[None] + noise, 0, 255).astype(np.uint8)


def grey_levels(enc, x: torch.Tensor) -> np.ndarray:
    """(B, 3, S, S) normalised -> (B, S, S, 3) float grey levels (the transform undone)."""
    return ((x * enc.std + enc.mean) * 255).permute(0, 2, 3, 1).cpu().numpy()


def test_size_rule_and_offsets_are_torchvisions():
    assert protocol_resize(64) == 73 and protocol_resize(96) == 109 and protocol_resize(224) == 256
    assert resized_size(80, 96, 73) == (73, 87)  # int(87.6): truncated, not rounded to 88
    assert resized_size(96, 80, 73) == (87, 73)
    # 87 - 64 = 23: round(11.5) = 12 (half to even), where a floor gives 11
    assert center_crop_box(73, 87, 64) == (4, 12, 64, 64)
    assert center_crop_box(256, 341, 224) == (16, 58, 224, 224)  # round(58.5) = 58
    with pytest.raises(ValueError, match="does not fit"):
        center_crop_box(60, 90, 64)


@pytest.mark.parametrize("side", [64, 224])
@pytest.mark.parametrize("size", SIZES, ids=[f"{h}x{w}" for h, w in SIZES])
def test_preprocess_is_torchvision_on_pil(side: int, size: tuple[int, int]):
    enc = load_encoder(ENCODERS[side])
    assert (enc.crop, enc.resize) == (side, protocol_resize(side))
    images = frames(3, *size, seed=side)
    want = np.stack([torchvision_on_pil(im, enc.resize, side) for im in images]).astype(float)
    hwc = enc.preprocess(images)  # (3, 3, S, S)
    chw = enc.preprocess(torch.from_numpy(images).permute(0, 3, 1, 2))
    single = enc.preprocess(images[1])  # (H, W, 3) without B
    single_chw = enc.preprocess(torch.from_numpy(images[1]).permute(2, 0, 1))
    assert hwc.shape == (3, 3, side, side) and hwc.dtype == torch.float32
    assert single.shape == single_chw.shape == (1, 3, side, side)
    for got, ref in ((hwc, want), (chw, want), (single, want[1:2]), (single_chw, want[1:2])):
        d = np.abs(grey_levels(enc, got) - ref)
        # measured with Pillow 13.0.0: max 0 (float rounding of the normalisation aside)
        assert d.max() <= 1 + 1e-3, (size, side, d.max())
    torch.testing.assert_close(single, hwc[1:2], rtol=0, atol=0)  # a batch changes nothing


def test_float_input_is_the_uint8_image_it_rounds_to():
    enc = load_encoder(ENCODERS[64])
    images = frames(2, 80, 96)
    as_float = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255  # LeRobot's frames
    torch.testing.assert_close(enc.preprocess(as_float), enc.preprocess(images), rtol=0, atol=0)


def test_identity_resize_is_a_plain_centre_crop():
    enc = load_encoder(ENCODERS[64], resize=64)
    images = frames(2, 64, 81)  # 17 px of margin: round(8.5) = 8
    got = grey_levels(enc, enc.preprocess(images))
    np.testing.assert_allclose(got, images[:, :, 8:72].astype(float), atol=1e-3)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_tensors_give_the_cpu_result():
    enc = load_encoder(ENCODERS[64])
    images = torch.from_numpy(frames(3, 240, 320)).permute(0, 3, 1, 2).float() / 255
    cpu = enc.preprocess(images)
    enc.cuda()
    on_device = enc.preprocess(images.cuda())
    assert on_device.is_cuda
    torch.testing.assert_close(on_device.cpu(), cpu, rtol=0, atol=1e-6)


def real_frames() -> dict[str, np.ndarray]:
    """Frames without a download: matplotlib's sample photograph cut to the test sizes, and
    renders of crobo's Franka Kitchen from both cameras (256 x 256)."""
    from matplotlib import cbook

    from crobo.envs.kitchen import CAMERAS, make

    with cbook.get_sample_data("grace_hopper.jpg") as f:
        photo = np.asarray(Image.open(f).convert("RGB"))  # (600, 512, 3)
    out = {f"photo_{h}x{w}": photo[None, 100 : 100 + h, 50 : 50 + w] for h, w in SIZES}
    out["photo_full"] = photo[None]
    with make("micro_open", seed=0) as env:
        env.reset(seed=0)
        out["kitchen"] = np.stack([env.render(c) for c in CAMERAS])  # (2, 256, 256, 3)
    return {k: np.array(v) for k, v in out.items()}  # writable copies


TIMM_CODE = """
import json, sys, numpy as np, torch, timm
from PIL import Image
frames, folders = dict(np.load(sys.argv[1])), json.loads(sys.argv[2])
out, tensors = {"timm": timm.__version__, "torch": torch.__version__}, {}
for side, folder in folders.items():
    m = timm.create_model("local-dir:" + folder, pretrained=True).eval()
    cfg = timm.data.resolve_data_config({}, model=m)
    t = timm.data.create_transform(**cfg)
    out[side] = {"transform": repr(t)}
    for name, batch in frames.items():
        x = torch.stack([t(Image.fromarray(im)) for im in batch])
        with torch.no_grad():
            f = m.forward_head(m.forward_features(x), pre_logits=True)
        tensors[f"{side}/{name}"] = {"x": x, "f": f}
torch.save(tensors, sys.argv[3])
print(json.dumps(out))
"""


@pytest.mark.slow
@pytest.mark.skipif(not TIMM_PY.exists(), reason="no .venv-timm (bash scripts/setup_timm_env.sh)")
def test_timm_transform_and_model_give_crobos_cls_from_images(tmp_path):
    """crobo's [CLS] from uint8 frames against timm's create_transform(**resolve_data_config({},
    model=m)) and the timm model built from crobo's exported hub folder, at 64 px (the demo's
    ViT-Ti/8) and 96 px (crobo_cpu96's side, where the resize is 109 = floor(96 / 0.875))."""
    from evaluation.analysis_inputs import write_tiny_run

    from crobo.command import export_main

    images = real_frames()
    np.savez(tmp_path / "frames.npz", **images)
    folders, encoders = {}, {}
    for side, patch in ((64, 8), (96, 16)):
        run = write_tiny_run(
            tmp_path / f"run{side}", (f"model.img_size={side}", f"model.patch_size={patch}")
        )
        out = tmp_path / f"hub{side}"
        assert export_main([str(run), "--hub", str(out), "--hub-id", f"crobo-test/t{side}"]) == 0
        folders[str(side)], encoders[str(side)] = str(out), load_encoder(run)
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(
        [TIMM_PY, "-c", TIMM_CODE, tmp_path / "frames.npz", json.dumps(folders), tmp_path / "t.pt"],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    timm_out = torch.load(tmp_path / "t.pt")
    worst = {}  # side/frames -> (min cosine, max |f diff|, max |input diff| in grey levels)
    for side, enc in encoders.items():
        assert f"Resize(size={protocol_resize(int(side))}" in got[side]["transform"], got[side]
        for name, batch in images.items():
            theirs = timm_out[f"{side}/{name}"]
            mine, x = enc(batch), enc.preprocess(batch)  # (B, D), (B, 3, S, S)
            cos = torch.nn.functional.cosine_similarity(mine, theirs["f"], dim=1).min().item()
            grey = ((x - theirs["x"]) * enc.std * 255).abs().max().item()
            worst[f"{side}/{name}"] = (cos, (mine - theirs["f"]).abs().max().item(), grey)
    print({"timm": got["timm"], "torch": got["torch"], "cos, max|df|, max|dx| grey": worst})
    # measured: cosine >= 0.9999998, |df| <= 2.7e-6, the input tensors bit-identical (dx 0)
    assert all(cos >= 0.99999 and grey <= 1 + 1e-3 for cos, _, grey in worst.values()), worst
