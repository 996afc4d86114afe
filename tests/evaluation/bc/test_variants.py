"""--variants narrows a task's variants (the kitchen cameras) and refuses one that no chosen task
has."""

import pytest

from crobo.errors import ConfigError
from crobo.evaluation.bc.command import choose_suites, chosen_variants, parse_args


def _chosen(tmp_path, *extra):
    args = parse_args(["--encoders", "state", "--out", str(tmp_path), *extra])
    return args, choose_suites(args)


def test_one_camera_of_a_kitchen_task(tmp_path):
    args, chosen = _chosen(tmp_path, "--suite", "all", "--tasks", "sdoor_open", "reacher/easy",
                           "--variants", "left_cap2")  # fmt: skip
    kitchen, _ = chosen["kitchen"]
    dmc, _ = chosen["dmc"]
    assert chosen_variants(kitchen, "sdoor_open", args.variants) == ["left_cap2"]
    assert chosen_variants(dmc, "reacher/easy", args.variants) == [""]  # no cameras to pick
    assert chosen_variants(kitchen, "sdoor_open", None) == ["left_cap2", "right_cap2"]


def test_an_unknown_variant_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="--variants top_cam.*left_cap2, right_cap2"):
        _chosen(tmp_path, "--suite", "kitchen", "--tasks", "sdoor_open", "--variants", "top_cam")
