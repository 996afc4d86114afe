"""Hub folders in timm's layout: `crobo export --hub`, `load_encoder("local-dir:" / "hf-hub:")`
from a pre-filled huggingface_hub cache (offline), timm-made folders, the errors; and, marked
slow, real timm building the exported folder in .venv-timm (scripts/setup_timm_env.sh)."""

import hashlib
import json
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from evaluation.analysis_inputs import write_tiny_run
from safetensors import safe_open
from safetensors.torch import save_file

from crobo.command import export_main
from crobo.encoders import load_encoder
from crobo.errors import CheckpointError, CroboError
from crobo.models.vit import VisionTransformer, ViTConfig

REPO = Path(__file__).resolve().parents[1]
TIMM_PY = REPO / ".venv-timm" / "bin" / "python"
# the fields of timm 1.0.31's PretrainedCfg: timm builds one from pretrained_cfg, any other key
# is a TypeError there
TIMM_PRETRAINED_FIELDS = {
    "url", "file", "state_dict", "hf_hub_id", "hf_hub_filename", "source", "architecture", "tag",
    "custom_load", "input_size", "test_input_size", "min_input_size", "fixed_input_size",
    "interpolation", "crop_pct", "test_crop_pct", "crop_mode", "mean", "std", "num_classes",
    "label_offset", "label_names", "label_descriptions", "pool_size", "test_pool_size",
    "first_conv", "classifier", "license", "description", "origin_url", "paper_name", "paper_ids",
    "notes",
}  # fmt: skip
SMALL = ("model.img_size=64", "model.patch_size=8")  # the demo's ViT-Ti/8 at 64 px


def images(n: int = 2) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (n, 90, 120, 3), dtype=np.uint8)


def export_hub_folder(tmp_path: Path, overrides: tuple[str, ...] = (), name: str = "hub"):
    run = write_tiny_run(tmp_path / f"run_{name}", overrides)
    out = tmp_path / name
    assert export_main([str(run), "--hub", str(out), "--hub-id", f"crobo-test/{name}"]) == 0
    return run, out


def fill_hf_cache(cache: Path, repo_id: str, folder: Path, commit: str = "a" * 40) -> Path:
    """huggingface_hub's cache layout for one repo at `commit`, as a download leaves it:
    blobs/<sha256>, snapshots/<commit>/<file> -> ../../blobs/<sha256>, refs/main."""
    repo = cache / f"models--{repo_id.replace('/', '--')}"
    snap = repo / "snapshots" / commit
    (repo / "blobs").mkdir(parents=True)
    snap.mkdir(parents=True)
    for name in ("config.json", "model.safetensors", "README.md"):
        data = (folder / name).read_bytes()
        blob = repo / "blobs" / hashlib.sha256(data).hexdigest()
        blob.write_bytes(data)
        (snap / name).symlink_to(os.path.relpath(blob, snap))
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(commit)
    return snap


@pytest.fixture
def offline_cache(tmp_path, monkeypatch):
    """An empty huggingface_hub cache with HF_HUB_OFFLINE on (the module reads both at import,
    so the running process is patched; test_hf_hub_honours_the_environment sets the variables)."""
    from huggingface_hub import constants

    cache = tmp_path / "hf" / "hub"
    cache.mkdir(parents=True)
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(cache))
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    return cache


def test_export_hub_writes_timm_layout(tmp_path):
    run, out = export_hub_folder(tmp_path, SMALL)
    assert sorted(p.name for p in out.iterdir()) == [
        "README.md",
        "config.json",
        "model.safetensors",
    ]
    cfg = json.loads((out / "config.json").read_text())
    # vit_tiny_patch8_64 is not a timm name: the size's patch16_224 entry, overridden
    assert cfg["architecture"] == "vit_tiny_patch16_224"
    assert (cfg["num_classes"], cfg["num_features"], cfg["global_pool"]) == (0, 192, "token")
    args = cfg["model_args"]
    assert {k: args[k] for k in ("img_size", "patch_size", "embed_dim", "depth", "num_heads")} == {
        "img_size": 64, "patch_size": 8, "embed_dim": 192, "depth": 12, "num_heads": 3,
    }  # fmt: skip
    assert args["class_token"] and args["final_norm"] and args["qkv_bias"]
    assert (args["reg_tokens"], args["no_embed_class"], args["pre_norm"], args["fc_norm"]) == (
        0, False, False, False,
    )  # fmt: skip
    assert (args["num_classes"], args["global_pool"]) == (0, "token") and args["dynamic_img_size"]
    pre = cfg["pretrained_cfg"]
    assert set(pre) <= TIMM_PRETRAINED_FIELDS
    assert pre["input_size"] == [3, 64, 64] and pre["interpolation"] == "bicubic"
    assert pre["crop_pct"] == 0.875 and pre["num_classes"] == 0
    assert pre["mean"] == [0.485, 0.456, 0.406] and pre["std"] == [0.229, 0.224, 0.225]
    assert pre["license"] == "apache-2.0" and pre["tag"] == "crobo_step0"
    assert cfg["crobo"]["source"] == "crobo" and cfg["crobo"]["run"]["model"]["img_size"] == 64
    with safe_open(str(out / "model.safetensors"), "pt") as f:
        keys = set(f.keys())
        assert f.get_tensor("pos_embed").shape == (1, 1 + 8 * 8, 192)  # [CLS] slot + 8 x 8 grid
    own = VisionTransformer(ViTConfig(size="tiny", img_size=64, patch_size=8)).state_dict()
    assert keys == set(own)  # timm's names: no encoder. prefix, no decoder
    card = (out / "README.md").read_text()
    front = card.split("---\n")[1]
    assert "library_name: timm" in front and "license: apache-2.0" in front and "- crobo" in front
    assert "method: crobo" in card and "trained at 64 px" in card
    assert 'crobo.load_encoder("hf-hub:crobo-test/hub")' in card and "timm.create_model" in card
    with pytest.raises(CroboError, match="--force"):
        export_main([str(run), "--hub", str(out)])
    assert export_main([str(run), "--hub", str(out), "--force"]) == 0
    with pytest.raises(CroboError, match="--out FILE.safetensors, --hub DIR"):
        export_main([str(run)])


@pytest.mark.parametrize(
    "overrides, side",
    [((), 32), (SMALL, 64), (("model.img_size=256", "model.patch_size=32"), 224)],
    ids=["tiny16@32", "tiny8@64", "tiny32@256"],
)
def test_local_dir_gives_the_runs_features_exactly(tmp_path, overrides, side):
    run, out = export_hub_folder(tmp_path, overrides)
    ref, hub = load_encoder(run), load_encoder(f"local-dir:{out}")
    assert (hub.resolution, hub.resize) == (ref.resolution, ref.resize) and hub.resolution == side
    assert hub.load_info["crobo_made"] and hub.name == ref.name == "crobo@0"
    x = images()
    assert torch.equal(hub(x), ref(x))  # max abs difference 0
    # a run above 224 px is evaluated at 224: the folder's table is the one crobo uses there
    assert json.loads((out / "config.json").read_text())["model_args"]["img_size"] == side


def test_hf_hub_from_a_prefilled_cache_offline(tmp_path, offline_cache):
    run, out = export_hub_folder(tmp_path, SMALL)
    fill_hf_cache(offline_cache, "crobo-test/tiny8", out, commit="b" * 40)
    ref, x = load_encoder(run), images()
    for spec in ("hf-hub:crobo-test/tiny8", f"hf-hub:crobo-test/tiny8@{'b' * 40}"):
        enc = load_encoder(spec)
        assert enc.resolution == 64 and torch.equal(enc(x), ref(x))
        assert Path(enc.load_info["folder"]).is_relative_to(offline_cache)
    where = re.escape(str(offline_cache))
    with pytest.raises(CheckpointError, match=rf"crobo-test/absent .*{where}.*HF_HUB_OFFLINE"):
        load_encoder("hf-hub:crobo-test/absent")


def test_hf_hub_honours_the_environment(tmp_path):
    """HF_HOME and HF_HUB_OFFLINE as a user sets them, in a fresh process."""
    run, out = export_hub_folder(tmp_path)
    fill_hf_cache(tmp_path / "home" / "hub", "crobo-test/tiny", out)
    code = (
        "import json, sys, numpy as np, crobo\n"
        "x = np.random.default_rng(0).integers(0, 256, (2, 90, 120, 3), dtype=np.uint8)\n"
        "f = crobo.load_encoder('hf-hub:crobo-test/tiny')(x)\n"
        "try:\n"
        "    crobo.load_encoder('hf-hub:crobo-test/absent')\n"
        "except crobo.errors.CheckpointError as err:\n"
        "    print(json.dumps({'f': f.tolist(), 'err': str(err)}))\n"
    )
    env = {**os.environ, "HF_HOME": str(tmp_path / "home"), "HF_HUB_OFFLINE": "1"}
    env.pop("HF_HUB_CACHE", None)
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    # another process may run another thread count, so matmuls may sum in another order
    torch.testing.assert_close(
        torch.tensor(got["f"]), load_encoder(run)(images()), rtol=0, atol=1e-5
    )
    assert str(tmp_path / "home" / "hub") in got["err"] and "crobo-test/absent" in got["err"]


def timm_style_folder(root: Path, config: dict, state: dict) -> Path:
    root.mkdir(parents=True)
    (root / "config.json").write_text(json.dumps(config))
    save_file({k: v.contiguous() for k, v in state.items()}, str(root / "model.safetensors"))
    return root


# config.json as timm's save_for_hf writes it for a plain ViT (no model_args: the registered
# architecture sets them), here with a 10-class head and Inception mean/std
TIMM_CONFIG = {
    "architecture": "vit_tiny_patch16_224",
    "num_classes": 10,
    "num_features": 192,
    "global_pool": "token",
    "pretrained_cfg": {
        "tag": "augreg_in21k", "custom_load": False, "input_size": [3, 224, 224],
        "fixed_input_size": True, "interpolation": "bicubic", "crop_pct": 0.9,
        "crop_mode": "center", "mean": [0.5, 0.5, 0.5], "std": [0.5, 0.5, 0.5],
        "num_classes": 10, "pool_size": None, "first_conv": "patch_embed.proj",
        "classifier": "head",
    },
}  # fmt: skip


def test_timm_folder_of_a_plain_vit_loads_with_timms_position_resampling(tmp_path, caplog):
    torch.manual_seed(0)
    vit = VisionTransformer(ViTConfig(size="tiny", img_size=32, pos_embed="learned"))
    with torch.no_grad():
        vit.pos_embed.normal_(std=0.02)  # learned, not sine-cosine
    state = {**vit.state_dict(), "head.weight": torch.randn(10, 192), "head.bias": torch.zeros(10)}
    folder = timm_style_folder(tmp_path / "timm_vit", TIMM_CONFIG, state)
    enc = load_encoder(f"local-dir:{folder}")
    assert not enc.load_info["crobo_made"] and enc.resolution == 224  # external: the protocols'
    assert enc.load_info["ignored"] == ["head.weight", "head.bias"]
    assert "mean [0.5, 0.5, 0.5]" in caplog.text  # said, not applied: crobo's protocol is ImageNet
    # timm's resample_abs_pos_embed: the 2 x 2 grid to 14 x 14 at the exact size, antialiased
    grid = vit.pos_embed[:, 1:].reshape(1, 2, 2, 192).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, size=(14, 14), mode="bicubic", antialias=True)
    table = torch.cat([vit.pos_embed[:, :1], grid.permute(0, 2, 3, 1).reshape(1, 196, 192)], 1)
    ref = VisionTransformer(ViTConfig(size="tiny", img_size=224, pos_embed="learned"))
    ref.load_state_dict({**vit.state_dict(), "pos_embed": table})
    x = enc.preprocess(images())
    torch.testing.assert_close(enc.vit(x), ref.eval()(x), rtol=0, atol=1e-5)


def test_errors_name_the_problem(tmp_path, offline_cache):
    with pytest.raises(CheckpointError, match="is not a folder"):
        load_encoder(f"local-dir:{tmp_path / 'missing'}")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="no config.json"):
        load_encoder(f"local-dir:{tmp_path / 'empty'}")
    vit = VisionTransformer(ViTConfig(size="tiny", img_size=32))
    sd = vit.state_dict()
    resnet = timm_style_folder(tmp_path / "resnet", {**TIMM_CONFIG, "architecture": "resnet50"}, sd)
    with pytest.raises(CheckpointError, match="'resnet50'.*VisionTransformer only"):
        load_encoder(f"local-dir:{resnet}")
    gap = timm_style_folder(tmp_path / "gap", {**TIMM_CONFIG, "global_pool": "avg"}, sd)
    with pytest.raises(CheckpointError, match="global_pool='avg'"):
        load_encoder(f"local-dir:{gap}")
    regs = timm_style_folder(tmp_path / "reg", {**TIMM_CONFIG, "model_args": {"reg_tokens": 4}}, sd)
    with pytest.raises(CheckpointError, match="reg_tokens"):
        load_encoder(f"local-dir:{regs}")
    clip = timm_style_folder(  # pre-norm, as timm's CLIP ViTs: not in the config, in the weights
        tmp_path / "clip", TIMM_CONFIG, {**sd, "norm_pre.weight": torch.ones(192)}
    )
    with pytest.raises(CheckpointError, match="norm_pre.weight"):
        load_encoder(f"local-dir:{clip}")
    (resnet / "model.safetensors").unlink()
    (resnet / "pytorch_model.bin").write_bytes(b"")
    (resnet / "config.json").write_text(json.dumps(TIMM_CONFIG))
    with pytest.raises(CheckpointError, match="no model.safetensors.*pytorch_model.bin"):
        load_encoder(f"local-dir:{resnet}")
    with pytest.raises(
        CheckpointError, match=rf"crobo-test/nowhere .*{re.escape(str(offline_cache))}"
    ):
        load_encoder("hf-hub:crobo-test/nowhere")


def test_card_carries_the_probe_figures_of_the_run(tmp_path):
    run = write_tiny_run(tmp_path / "runs" / "demo" / "pretrain")
    row = {"role": "encoder", "positions_r2": 0.128, "positions_r2_ci95": [0.081, 0.175],
           "grid_colour_acc": 0.5, "grid_shape_acc": 0.25, "count_acc": 0.75, "motion_r2": None,
           "feature_rank": 44.0}  # fmt: skip
    probe = {
        "analysis": "probe", "data": "runs/demo/probe_data", "probes": ["ridge"],
        "encoders": {"crobo@0": {"name": "crobo@0", "spec": "runs/demo/pretrain"},
                     "random-tiny": {"name": "random-tiny", "spec": "random:tiny"}},
        "results": {"crobo@0": row, "random-tiny": {**row, "positions_r2": 0.026}},
    }  # fmt: skip
    (tmp_path / "runs" / "demo" / "probe").mkdir()
    (tmp_path / "runs" / "demo" / "probe" / "results.json").write_text(json.dumps(probe))
    other = {**probe, "encoders": {"crobo@0": {"name": "x", "spec": "runs/other/pretrain"}}}
    (tmp_path / "runs" / "demo" / "elsewhere").mkdir()
    (tmp_path / "runs" / "demo" / "elsewhere" / "results.json").write_text(json.dumps(other))
    assert export_main([str(run), "--hub", str(tmp_path / "hub")]) == 0
    card = (tmp_path / "hub" / "README.md").read_text()
    assert "| **crobo@0 (this encoder)** | encoder | 0.128 [0.081, 0.175] | 50.0% |" in card
    assert "| random-tiny | encoder | 0.026 [0.081, 0.175]" in card and "elsewhere" not in card
    probes = json.loads((tmp_path / "hub" / "config.json").read_text())["crobo"]["probes"]
    assert [Path(p["file"]).parent.name for p in probes] == ["probe"]


@pytest.mark.slow
@pytest.mark.skipif(not TIMM_PY.exists(), reason="no .venv-timm (bash scripts/setup_timm_env.sh)")
def test_timm_builds_the_exported_folder(tmp_path, offline_cache):
    """Real timm (its own torch, in .venv-timm) on crobo's folder, from local-dir: and from the
    hf-hub cache, against crobo's [CLS] on the same input; and crobo on a folder timm wrote."""
    run, out = export_hub_folder(tmp_path, SMALL)
    fill_hf_cache(offline_cache, "crobo-test/tiny8", out)
    enc = load_encoder(run)
    x = enc.preprocess(images(4))  # (4, 3, 64, 64)
    torch.save({"x": x, "f": enc.vit(x)}, tmp_path / "io.pt")
    code = f"""
import json, torch, timm
from timm.models import save_for_hf
io = torch.load({str(tmp_path / "io.pt")!r})
out = {{"timm": timm.__version__, "torch": torch.__version__}}
for spec in ("local-dir:{out}", "hf-hub:crobo-test/tiny8"):
    m = timm.create_model(spec, pretrained=True).eval()
    with torch.no_grad():
        f = m.forward_head(m.forward_features(io["x"]), pre_logits=True)
    out[spec] = {{"max_abs_diff": (f - io["f"]).abs().max().item(),
                  "data_config": timm.data.resolve_data_config({{}}, model=m)}}
torch.manual_seed(0)
m = timm.create_model("vit_tiny_patch16_224", pretrained=False, num_classes=10).eval()
save_for_hf(m, {str(tmp_path / "from_timm")!r}, safe_serialization=True)
x = torch.rand(2, 3, 224, 224)
with torch.no_grad():
    torch.save({{"x": x, "f": m.forward_head(m.forward_features(x), pre_logits=True)}},
               {str(tmp_path / "timm_io.pt")!r})
print(json.dumps(out))
"""
    env = {**os.environ, "HF_HUB_CACHE": str(offline_cache), "HF_HUB_OFFLINE": "1"}
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(
        [str(TIMM_PY), "-c", code], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    print({k: v["max_abs_diff"] if isinstance(v, dict) else v for k, v in got.items()})
    for spec in (f"local-dir:{out}", "hf-hub:crobo-test/tiny8"):
        assert got[spec]["max_abs_diff"] < 1e-5, got
        cfg = got[spec]["data_config"]
        assert cfg["input_size"] == [3, 64, 64] and cfg["crop_pct"] == 0.875
    theirs = torch.load(tmp_path / "timm_io.pt")
    mine = load_encoder(f"local-dir:{tmp_path / 'from_timm'}").vit(theirs["x"])
    print("crobo on timm's folder: max abs diff", (mine - theirs["f"]).abs().max().item())
    assert (mine - theirs["f"]).abs().max().item() < 1e-5


def test_a_config_that_disagrees_with_the_weights_is_refused_naming_both(tmp_path):
    """model_args (or the architecture's name) against what model.safetensors holds: timm would
    fail on the folder or resample the weights into another ViT, so crobo refuses it."""
    _, out = export_hub_folder(tmp_path, SMALL)  # ViT-Ti/8 at 64 px: 192 wide, 12 deep
    good = json.loads((out / "config.json").read_text())
    spec = f"local-dir:{out}"

    def refused(cfg: dict) -> str:
        (out / "config.json").write_text(json.dumps(cfg))
        with pytest.raises(CheckpointError) as info:
            load_encoder(spec)
        message = str(info.value)
        assert message.startswith(f"{spec}: config.json and model.safetensors describe different")
        return message

    for key, value, says in [
        ("embed_dim", 384, "embed_dim=384 (model_args) but 192 in model.safetensors"),
        ("depth", 6, "depth=6 (model_args) but 12 in model.safetensors (the blocks.N count)"),
        ("patch_size", 16, "patch_size=16 (model_args) but 8 in model.safetensors"),
        ("img_size", 224, "img_size=224 (model_args) but 64 in model.safetensors (pos_embed's"),
        ("mlp_ratio", 2.0, "mlp_ratio=2.0 (model_args) but 4.0 in model.safetensors"),
        ("num_heads", 6, "num_heads=6 (model_args) but 3 in model.safetensors"),
        ("init_values", 1e-5, "init_values=1e-05 (model_args) but False in model.safetensors"),
    ]:
        assert says in refused({**good, "model_args": {**good["model_args"], key: value}}), key
    both = refused({**good, "model_args": {**good["model_args"], "embed_dim": 768, "depth": 24}})
    assert "embed_dim=768" in both and "depth=24" in both
    # without model_args, the architecture's name says the size and patch
    bare = {k: v for k, v in good.items() if k != "model_args"}
    named = refused({**bare, "architecture": "vit_small_patch8_224"})
    assert "embed_dim=384 (vit_small_patch8_224) but 192" in named
    assert "patch_size=16 (vit_tiny_patch16_224) but 8" in refused(bare)
    # timm's (H, W) form of a side agrees; so does a name whose side differs (timm resamples)
    (out / "config.json").write_text(
        json.dumps({**good, "model_args": {**good["model_args"], "img_size": [64, 64]}})
    )
    assert load_encoder(spec).resolution == 64
    (out / "config.json").write_text(json.dumps({**bare, "architecture": "vit_tiny_patch8_224"}))
    assert load_encoder(spec).load_info["config"]["patch_size"] == 8


def test_a_shallower_encoder_round_trips(tmp_path):
    """model.depth (fewer blocks than the size's 12) travels through the run folder, the hub
    folder's model_args and back; the matching random floor is random:tiny-2/8@64."""
    run, out = export_hub_folder(tmp_path, (*SMALL, "model.depth=2"), "shallow")
    config = json.loads((out / "config.json").read_text())
    assert config["model_args"]["depth"] == 2
    from_run, from_hub = load_encoder(str(run)), load_encoder(f"local-dir:{out}")
    assert len(from_run.vit.blocks) == len(from_hub.vit.blocks) == 2
    torch.testing.assert_close(from_hub(images()), from_run(images()))
    floor = load_encoder("random:tiny-2/8@64")
    assert (len(floor.vit.blocks), floor.name) == (2, "random-tiny-2-8@64")
    assert floor.vit.cfg == replace(from_run.vit.cfg, pos_embed=floor.vit.cfg.pos_embed)
    with pytest.raises(CheckpointError, match="at least 1 block"):
        load_encoder("random:tiny-0/8@64")
