"""Shared fixtures of the DMC BC tests (a helper module, not a conftest, so other suites' tests
in this folder keep their own). Import the fixture into a test module to use it."""

from pathlib import Path

import pytest

_RECORDED: dict[str, Path] = {}


@pytest.fixture
def reacher_demos(tmp_path_factory) -> Path:
    """3 short scripted reacher/easy demos at 32 px (30 steps each), recorded once per session."""
    if "reacher" not in _RECORDED:
        from crobo.evaluation.bc.dmc_demos import record

        out = tmp_path_factory.mktemp("demos") / "reacher_easy"
        record("reacher/easy", 3, out, size=32, max_steps=30)
        _RECORDED["reacher"] = out
    return _RECORDED["reacher"]
