import pytest
import torch

from crobo.errors import CheckpointError
from crobo.training.checkpoint import (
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
    with pytest.raises(CheckpointError, match="weights_only"):
        read_checkpoint(tmp_path / "evil.pt")
