import pytest
import torch

from crobo.errors import CheckpointError
from crobo.runs import (
    load_pretrain_checkpoint,
    make_pretrain_checkpoint,
    read_checkpoint,
    save_atomic,
)


def test_round_trip_weights_only(tmp_path):
    ckpt = make_pretrain_checkpoint(
        {"encoder.w": torch.ones(2)},
        {"state": {}, "param_groups": []},
        7,
        {"method": "crobo", "views": {"ratio": [0.75, 1.33]}},
    )
    path = save_atomic(ckpt, tmp_path / "c" / "last.pt")
    raw = torch.load(path, weights_only=True)
    assert raw["step"] == 7 and torch.equal(raw["model"]["encoder.w"], torch.ones(2))
    assert load_pretrain_checkpoint(path)["config"]["method"] == "crobo"
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]  # no temporary left behind


def test_clear_errors(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        read_checkpoint(tmp_path / "nope.pt")
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        read_checkpoint(tmp_path / "empty.pt")
    (tmp_path / "text.pt").write_text("hello, not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        read_checkpoint(tmp_path / "text.pt")
    good = save_atomic(make_pretrain_checkpoint({}, {}, 1, {}), tmp_path / "good.pt")
    (tmp_path / "cut.pt").write_bytes(good.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="cut.pt"):
        read_checkpoint(tmp_path / "cut.pt")
    torch.save({"weights": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a crobo pre-training checkpoint"):
        load_pretrain_checkpoint(tmp_path / "other.pt")


class Evil:
    pass


def test_pickled_objects_are_refused(tmp_path):
    torch.save({"format": "crobo.pretrain", "obj": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError) as err:
        read_checkpoint(tmp_path / "evil.pt")
    message = str(err.value)
    assert "crobo will not load" in message and "test_runs.Evil" in message
    assert "can run arbitrary code" in message
    assert "weights_only=False" not in message  # torch's advice to load it anyway is not passed on


def test_a_run_folder_resolves_to_its_last_checkpoint(tmp_path):
    from crobo.runs import load_pretrain, resolve_run

    with pytest.raises(CheckpointError, match="without checkpoints/last.pt"):
        resolve_run(tmp_path)
    with pytest.raises(CheckpointError, match="does not exist"):
        resolve_run(tmp_path / "nope")
    from evaluation.analysis_inputs import write_tiny_run

    run = write_tiny_run(tmp_path / "run")
    assert resolve_run(run) == run / "checkpoints" / "last.pt"
    assert resolve_run(run / "checkpoints" / "last.pt") == run / "checkpoints" / "last.pt"
    model, cfg, ckpt = load_pretrain(run)
    assert not model.training and cfg.model.img_size == 32 and ckpt["step"] == 0


def test_version_1_runs_read_as_the_same_run(tmp_path):
    """Version 1 counted the batch in view pairs and built the self_cross block; its config is
    read in version-2 terms that describe the same schedule and weights."""
    from crobo.config import PretrainConfig, build, load_config, to_dict
    from crobo.models.pretrain import PretrainModel

    cfg = to_dict(load_config("tiny_test", ["model.context=patches", "views.target=crop"]))
    for key in ("mask_count", "decoder_block", "decoder_hidden", "decoder_dropout"):
        del cfg["model"][key]
    cfg["optim"].update(global_batch=8, micro_batch=4)  # pairs, with data.repeats 2
    v1_model = {**cfg["model"], "decoder_block": "self_cross", "mask_count": "masked_floor"}
    old = build(PretrainConfig, {**cfg, "model": v1_model})
    state = PretrainModel(old.model).state_dict()
    ckpt = make_pretrain_checkpoint(state, {}, 3, cfg)
    ckpt["version"] = 1
    save_atomic(ckpt, tmp_path / "v1.pt")
    got = build(PretrainConfig, load_pretrain_checkpoint(tmp_path / "v1.pt")["config"])
    assert (got.optim.global_batch, got.optim.micro_batch) == (4, 2)  # clips
    assert (got.model.decoder_block, got.model.mask_count) == ("self_cross", "masked_floor")
    PretrainModel(got.model).load_state_dict(state)  # the same weights fit


def test_version_2_runs_keep_their_own_view_and_mask_rules(tmp_path):
    """Runs saved before crobo followed the official code (version 2) keep resuming as they ran:
    box_filter pixels, and masked_floor / frame wherever their config does not name a rule."""
    from crobo.config import PretrainConfig, build, load_config, to_dict

    cfg = to_dict(
        load_config("tiny_test", ["model.mask_ratio=0.75", "model.mask_count=visible_int"])
    )
    del cfg["views"]["resize_mode"]  # version 2 had no such key
    named = {**cfg, "model": {**cfg["model"], "mask_count": "masked_floor"}}
    for name, config, version in (("v2", named, 2), ("v3", cfg, 3)):
        ckpt = make_pretrain_checkpoint({}, {}, 3, config)
        ckpt["version"] = version
        save_atomic(ckpt, tmp_path / f"{name}.pt")
    old = build(PretrainConfig, load_pretrain_checkpoint(tmp_path / "v2.pt")["config"])
    assert (old.views.resize_mode, old.model.mask_count) == ("box_filter", "masked_floor")
    assert old.views.local_from == "global_view"  # named in its config, so kept
    bare = {**cfg, "model": {k: v for k, v in cfg["model"].items() if k != "mask_count"}}
    bare["views"] = {k: v for k, v in cfg["views"].items() if k != "local_from"}
    ckpt = make_pretrain_checkpoint({}, {}, 3, bare)
    ckpt["version"] = 2
    save_atomic(ckpt, tmp_path / "bare.pt")
    got = build(PretrainConfig, load_pretrain_checkpoint(tmp_path / "bare.pt")["config"])
    assert (got.model.mask_count, got.views.local_from) == ("masked_floor", "frame")
    new = build(PretrainConfig, load_pretrain_checkpoint(tmp_path / "v3.pt")["config"])
    assert (new.views.resize_mode, new.model.mask_count) == ("crop_first", "visible_int")
