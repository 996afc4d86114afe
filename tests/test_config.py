import re
from dataclasses import asdict

import pytest
import yaml

from crobo.config import PretrainConfig, build, dump_yaml, load_config, preset_names
from crobo.errors import ConfigError


def test_every_preset_builds():
    names = preset_names()
    for required in [
        "crobo_vits16",
        "crobo_vitb16",
        "crobo_vitl16",
        "tobo_vits16",
        "cropmae_vits16",
        "siammae_vits16",
        "mae_vits16",
        "timecrop_vits16",
        "crobo_vits16_mask75",
        "crobo_vits16_mask90",
        "crobo_vits16_mask95",
        "crobo_demo",
        "crobo_cpu",
        "crobo_cpu96",
    ]:
        assert required in names
    for name in names:
        assert isinstance(load_config(name), PretrainConfig)


def test_the_family_is_data():
    table = {
        n: load_config(n)
        for n in [
            "mae_vits16",
            "siammae_vits16",
            "cropmae_vits16",
            "tobo_vits16",
            "crobo_vits16",
            "timecrop_vits16",
        ]
    }
    got = {n: (c.views.target, c.model.context) for n, c in table.items()}
    assert got == {
        "mae_vits16": ("frame", "none"),
        "siammae_vits16": ("later_frame", "patches"),
        "cropmae_vits16": ("crop", "patches"),
        "tobo_vits16": ("later_frame", "cls"),
        "crobo_vits16": ("crop", "cls"),
        "timecrop_vits16": ("later_crop", "cls"),
    }


def test_every_value_error_names_its_dotted_key():
    # validation inside a nested dataclass reaches the user with the section named
    with pytest.raises(ConfigError, match=r"model\.mask_ratio 0\.995 leaves no visible patch"):
        load_config("crobo_demo", ["model.mask_ratio=0.995", "model.mask_count=visible_int"])


def test_paper_recipe():
    c = load_config("crobo_vits16")
    assert (c.model.size, c.model.patch_size, c.model.mask_ratio) == ("small", 16, 0.9)
    assert (c.optim.global_batch, c.optim.epochs, c.optim.warmup_epochs, c.data.repeats) == (
        1536,
        400,
        40,
        2,
    )
    assert c.optim.peak_lr == pytest.approx(1.5e-4 * 1536 / 256)
    assert c.optim.betas == (0.9, 0.95) and c.optim.weight_decay == 0.05
    assert load_config("crobo_vits16_mask95").model.mask_ratio == 0.95


def test_overrides_and_types():
    c = load_config(
        "crobo_vits16",
        ["optim.global_batch=256", "views.local_scale=[0.2,0.5]", "run.compile=true"],
    )
    assert (
        c.optim.global_batch == 256 and c.views.local_scale == (0.2, 0.5) and c.run.compile is True
    )
    assert c.optim.peak_lr == pytest.approx(1.5e-4)


def test_the_96_px_cpu_recipe_changes_only_the_side():
    """docs/LEARNING.md compares crobo_cpu96 with crobo_cpu as one lever: nothing else differs."""
    a, b = asdict(load_config("crobo_cpu")), asdict(load_config("crobo_cpu96"))
    assert (a["model"].pop("img_size"), b["model"].pop("img_size")) == (64, 96)
    assert (a["run"].pop("out_dir"), b["run"].pop("out_dir")) == (
        "runs/crobo_cpu",
        "runs/crobo_cpu96",
    )
    assert a == b


def test_exponent_notation_is_a_number(tmp_path):
    # PyYAML follows YAML 1.1, which reads 5e-4 (no dot, unsigned exponent) as a string
    c = load_config("crobo_cpu", ["optim.lr=5e-4", "optim.weight_decay=1E-2", "optim.min_lr=0"])
    assert c.optim.lr == 5e-4 and c.optim.weight_decay == 0.01 and c.optim.min_lr == 0.0
    f = tmp_path / "mine.yaml"
    f.write_text("extends: crobo_cpu\noptim: {lr: 3e-4, betas: [9e-1, .95]}\n")
    c = load_config(str(f))
    assert c.optim.lr == 3e-4 and c.optim.betas == (0.9, 0.95)
    with pytest.raises(ConfigError, match="optim.lr must be a number, got '5e-4x'"):
        load_config("crobo_cpu", ["optim.lr=5e-4x"])


@pytest.mark.parametrize(
    "override,msg",
    [
        ("optim.global_bach=256", "unknown config key 'optim.global_bach'"),
        ("modle.size=tiny", "unknown config key 'modle'"),
        ("optim.global_batch=lots", "optim.global_batch must be an integer"),
        ("run.compile=1", "run.compile must be true or false"),
        ("views.local_scale=0.3", "views.local_scale must be a list of 2"),
        ("views.target=video", "views.target 'video' is not one of"),
        ("model.size=huge", "model.size 'huge' is not one of tiny, small"),
        ("model.img_size=33", "model.img_size 33 must be a positive multiple of model.patch"),
        ("model.decoder_block=fancy", "model.decoder_block 'fancy' is not one of cross_self"),
        ("model.mask_count=round", "model.mask_count 'round' is not one of masked_floor"),
        ("views.local_from=video", "views.local_from 'video' is not one of frame"),
        ("data.max_bad_fraction=2", "data.max_bad_fraction must lie in [0, 1], got 2"),
        ("data.source=youtube", "data.source 'youtube' is not one of video_folder"),
        ("run.threads=-1", "run.threads must be >= 0"),
        (
            "run.keep_every=-5",
            "run.keep_every must be >= 0 (0 = none), got -5",
        ),
        ("optim.epochs=0", "optim.epochs must be > 0, got 0"),
        ("optim.global_batch", "not of the form key=value"),
    ],
)
def test_errors_name_the_key(override, msg):
    with pytest.raises(ConfigError, match=re.escape(msg)):
        load_config("crobo_vits16", [override])


def test_unknown_preset_lists_presets(tmp_path):
    with pytest.raises(ConfigError, match="crobo_vits16"):
        load_config("crobo_vit_s16")
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(str(bad))


def test_yaml_file_with_extends_and_round_trip(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("extends: tobo_vits16\nmodel: {mask_ratio: 0.95}\n")
    c = load_config(str(f))
    assert c.method == "tobo" and c.model.mask_ratio == 0.95 and c.model.aux_patches_loss
    again = build(PretrainConfig, yaml.safe_load(dump_yaml(c)))
    assert again == c


def test_inconsistent_method_is_refused():
    with pytest.raises(ConfigError, match="views.target to 'frame'"):
        load_config("crobo_vits16", ["model.context=none"])
