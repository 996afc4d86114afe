"""Demo pickles are read without running their code."""

import collections
import pickle

import numpy as np
import pytest

from crobo.errors import DataError
from crobo.evaluation.bc.dmc_demos import read_pickle
from crobo.evaluation.bc.kitchen_files import read_r3m_pickle
from crobo.evaluation.bc.pickles import load_pickle


class _RunsCode:
    """Unpickling this calls `open(marker, "w")`: what a hostile demo file could do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_arrays_lists_dicts_and_scalars_load(tmp_path):
    data = [
        collections.OrderedDict(
            images=np.zeros((2, 4, 4, 3), np.uint8),
            actions=np.ones((2, 9), np.float32),
            env_infos={"internal_state": np.arange(6.0).reshape(2, 3)},
            reward=np.float64(1.5),
            name="path",
            done=(False, True),
        )
    ]
    path = tmp_path / "ok.pickle"
    path.write_bytes(pickle.dumps(data, protocol=4))
    got = load_pickle(path, "test pickle")
    np.testing.assert_array_equal(got[0]["actions"], data[0]["actions"])
    assert got[0]["reward"] == 1.5 and got[0]["done"] == (False, True)


@pytest.mark.parametrize("reader", [read_r3m_pickle, read_pickle])
def test_a_pickle_that_would_run_code_is_refused(tmp_path, reader):
    marker = tmp_path / "ran"
    path = tmp_path / "kitchen_ldoor_open-v3.pickle"
    path.write_bytes(pickle.dumps([{"images": _RunsCode(marker), "actions": np.zeros((1, 9))}]))
    with pytest.raises(DataError, match=r"io\.open, which crobo does not load") as err:
        reader(path)
    assert str(path) in str(err.value)
    assert not marker.exists()  # refused before anything was called


def test_missing_and_truncated_pickles_are_clear_errors(tmp_path):
    with pytest.raises(DataError, match="missing"):
        load_pickle(tmp_path / "none.pickle", "R3M demonstration pickle")
    cut = tmp_path / "cut.pickle"
    cut.write_bytes(pickle.dumps([{"a": np.zeros(100)}])[:40])
    with pytest.raises(DataError, match="cannot read"):
        load_pickle(cut, "R3M demonstration pickle")
