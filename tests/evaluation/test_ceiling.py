import json
import shutil

import numpy as np
import pytest
import torch
from clevr_writer import write_clevr_set

from crobo.errors import CheckpointError
from crobo.evaluation import ceiling, ceiling_cache
from crobo.evaluation.ceiling import CeilingRecipe
from crobo.evaluation.ceiling_cache import ceiling_vit
from crobo.evaluation.ceiling_frames import centre_cells, flip_batch, resize_frames
from crobo.evaluation.clevr_targets import load_clevr_set
from crobo.models.vit import ViTConfig

TOY = ViTConfig(size="tiny", img_size=16, patch_size=8)
RECIPE = CeilingRecipe(epochs=2, batch=8, precision="fp32")


@pytest.fixture
def toy_set(tmp_path):
    return write_clevr_set(tmp_path / "clevr", videos=6, frames=4, size=32, test=1)


def test_the_ceiling_is_trained_once_then_reused(toy_set, tmp_path):
    data = load_clevr_set(toy_set)
    vit, info = ceiling_vit(data, TOY, recipe=RECIPE, progress=False)
    folder = toy_set / "ceilings" / f"tiny-p8-16px-{ceiling_cache.fingerprint(data, TOY, RECIPE)}"
    assert info["trained_now"] and info["path"] == str(folder / "ceiling.pt")
    assert info["frames"] == 4 * 4 and info["steps"] == 4  # 4 fit videos x 4 frames, 2 epochs
    assert [row["step"] for row in info["curve"]][-1] == 4 and not (folder / "partial.pt").exists()
    assert json.loads((folder / "curve.json").read_text())["curve"] == info["curve"]
    again, info2 = ceiling_vit(load_clevr_set(toy_set), TOY, recipe=RECIPE, progress=False)
    assert not info2["trained_now"] and info2["curve"] == info["curve"]
    for (k, a), b in zip(vit.state_dict().items(), again.state_dict().values()):
        assert torch.equal(a, b), k
    assert not torch.equal(vit.state_dict()["blocks.0.attn.qkv.weight"], fresh_vit())  # trained


def fresh_vit() -> torch.Tensor:
    with torch.random.fork_rng():
        torch.manual_seed(RECIPE.seed)
        return ceiling.VisionTransformer(TOY).state_dict()["blocks.0.attn.qkv.weight"]


def test_a_changed_set_or_architecture_trains_another_ceiling(toy_set):
    data = load_clevr_set(toy_set)
    key = ceiling_cache.fingerprint(data, TOY, RECIPE)
    other_arch = ViTConfig(size="tiny", img_size=24, patch_size=8)
    assert ceiling_cache.fingerprint(data, other_arch, RECIPE) != key
    assert ceiling_cache.fingerprint(data, TOY, CeilingRecipe(epochs=3)) != key
    same = CeilingRecipe(epochs=2.0, batch=8, precision="fp32", dense=1)  # 2 == 2.0 epochs
    assert ceiling_cache.fingerprint(data, TOY, same) == key
    assert ceiling_cache.fingerprint(load_clevr_set(toy_set, grid=2), TOY, RECIPE) != key
    labels = toy_set / "labels" / "clevr_00000.json"  # a fit video's labels change
    doc = json.loads(labels.read_text())
    doc["frames"][0]["objects"][0]["pixel"][0] += 3.0
    labels.write_text(json.dumps(doc))
    changed = load_clevr_set(toy_set)
    assert ceiling_cache.fingerprint(changed, TOY, RECIPE) != key
    test_labels = toy_set / "labels" / "clevr_00005.json"  # the test video is never read
    test_labels.write_text(test_labels.read_text().replace('"rubber"', '"metal"'))
    assert ceiling_cache.fingerprint(load_clevr_set(toy_set), TOY, RECIPE) == (
        ceiling_cache.fingerprint(changed, TOY, RECIPE)
    )


def test_a_cache_file_of_another_architecture_is_refused(toy_set, tmp_path):
    data = load_clevr_set(toy_set)
    _, info = ceiling_vit(data, TOY, tmp_path / "cache", RECIPE, progress=False)
    wide = ViTConfig(size="tiny", img_size=24, patch_size=8)
    wrong = ceiling_cache.cache_dir(
        tmp_path / "cache", wide, ceiling_cache.fingerprint(data, wide, RECIPE)
    )
    wrong.mkdir(parents=True)
    shutil.copy(info["path"], wrong / "ceiling.pt")
    with pytest.raises(CheckpointError, match=r"tiny ViT/8 at 16 px.*tiny/8@24.*Delete"):
        ceiling_vit(data, wide, tmp_path / "cache", RECIPE, progress=False)
    (wrong / "ceiling.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        ceiling_vit(data, wide, tmp_path / "cache", RECIPE, progress=False)


def test_an_interrupted_training_resumes_where_it_stopped(toy_set, tmp_path, monkeypatch):
    data = load_clevr_set(toy_set)
    torch.set_num_threads(1)
    whole, _ = ceiling_vit(data, TOY, tmp_path / "a", RECIPE, progress=False)
    real_save, saves = ceiling_cache.save_atomic, []

    def save_then_stop(obj, path):
        real_save(obj, path)
        saves.append(obj.get("state", {}).get("step"))
        if len(saves) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(ceiling_cache, "save_atomic", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        ceiling_vit(data, TOY, tmp_path / "b", RECIPE, progress=False, save_every_s=0)
    monkeypatch.setattr(ceiling_cache, "save_atomic", real_save)
    assert saves == [1, 2] and list((tmp_path / "b").glob("*/partial.pt"))
    resumed, info = ceiling_vit(data, TOY, tmp_path / "b", RECIPE, progress=False)
    assert info["trained_now"] and not list((tmp_path / "b").glob("*/partial.pt"))
    for (k, a), b in zip(whole.state_dict().items(), resumed.state_dict().values()):
        torch.testing.assert_close(a, b, msg=k)


def test_a_flipped_frame_gets_mirrored_labels():
    grid = 3
    x = torch.zeros(2, 3, 6, 6)
    x[:, :, 1, 0] = 1.0  # a bright pixel in column 0
    t = {
        "positions": torch.tensor([[-1.5, 0.5, 0.2, -0.3]] * 2),  # 2 slots: x, y
        "grid_colour": torch.arange(9).repeat(2, 1),
        "grid_shape": torch.arange(9).repeat(2, 1),
        "patch_colour": torch.arange(4).repeat(2, 1),  # a 2 x 2 patch grid
    }
    fx, ft = flip_batch(x, t, grid, torch.tensor([True, False]))
    assert fx[0, 0, 1, 5] == 1 and fx[0, 0, 1, 0] == 0 and torch.equal(fx[1], x[1])
    assert torch.equal(ft["positions"][0], torch.tensor([1.5, 0.5, -0.2, -0.3]))  # x mirrored
    assert ft["grid_colour"][0].tolist() == [2, 1, 0, 5, 4, 3, 8, 7, 6]
    assert torch.equal(ft["grid_shape"][1], t["grid_shape"][1])
    assert ft["patch_colour"][0].tolist() == [1, 0, 3, 2]
    back, bt = flip_batch(fx, ft, grid, torch.tensor([True, False]))
    assert torch.equal(back, x) and torch.equal(bt["positions"], t["positions"])


def test_frames_are_resized_whole():
    frame = np.zeros((1, 32, 32, 3), np.uint8)
    frame[:, :, :4] = 255  # the left edge: a centre crop would lose it
    small = resize_frames(frame, 16)
    assert small.shape == (1, 3, 16, 16) and small.dtype == torch.uint8
    assert small[0, :, :, 0].float().mean() > 200 and small[0, :, :, 8:].max() == 0


def test_ceiling_frames_are_the_pixels_the_probes_encoders_see():
    from PIL import Image

    from crobo.encoders import protocol_view

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (3, 48, 48, 3), dtype=np.uint8)
    got = resize_frames(frames, 32).permute(0, 2, 3, 1).numpy().astype(int)  # (T, 32, 32, 3)
    encoder = protocol_view(torch.from_numpy(frames), 32, 32).numpy().astype(int)
    pil = np.stack([np.asarray(Image.fromarray(f).resize((32, 32), Image.BICUBIC)) for f in frames])
    # measured here: 0 and 0 (Pillow's tolerance elsewhere: 1 grey level)
    assert np.abs(got - encoder).max() == 0 and np.abs(got - pil.astype(int)).max() <= 1


def test_each_patch_names_the_colour_centred_in_it():
    pixels = np.array([[[5.0, 5.0], [30.0, 2.0], [6.0, 6.0]]])  # 3 slots in a 32 x 32 frame
    valid = np.array([[True, True, True]])
    cells = centre_cells(pixels, valid, 2, 32, 32)  # 2 x 2 cells of 16 px
    assert cells.tolist() == [[1, 2, 0, 0]]  # slots 0 and 2 share cell 0: the lower slot names it
    assert centre_cells(pixels, ~valid, 2, 32, 32).tolist() == [[0, 0, 0, 0]]
