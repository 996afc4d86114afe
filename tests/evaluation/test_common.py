import json

import numpy as np
import pytest

from crobo.evaluation.common import mean_ci, prepare_out, write_json


def test_mean_ci_is_a_t_interval_and_one_value_has_none():
    ci = mean_ci([1.0, 2.0, 3.0])  # sd 1, sem 1/sqrt(3), t(0.975, 2) = 4.302653
    assert ci.mean == 2.0 and ci.n == 3 and ci.std == pytest.approx(1.0)
    assert ci.half_width == pytest.approx(4.302653 / 3**0.5, rel=1e-5)
    assert ci.as_dict() == {"mean": 2.0, "ci95": ci.half_width, "std": ci.std, "n": 3}
    one = mean_ci([5.0])
    assert (one.half_width, one.n, str(one)) == (0.0, 1, "5.0")
    assert one.as_dict()["ci95"] is None
    with pytest.raises(ValueError, match="no values"):
        mean_ci([])


def test_results_are_strict_json_and_not_replaced_without_force(tmp_path):
    out = prepare_out(tmp_path / "out", force=False)
    assert not out.exists()  # created by what writes into it
    write_json(out / "results.json", {"a": float("nan"), "b": [1.0, float("inf")]})
    assert json.loads((out / "results.json").read_text()) == {"a": None, "b": [1.0, None]}
    with pytest.raises(Exception, match="--force"):
        prepare_out(out, force=False)
    assert prepare_out(out, force=True) == out
    assert np.isfinite(mean_ci([1.0, 2.0]).half_width)
