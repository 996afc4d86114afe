import pytest

from crobo.evaluation.bc.stats import mean_ci, peak


def test_peak_is_the_best_evaluation():
    assert peak([10.0, 55.5, 30.0]) == 55.5
    with pytest.raises(ValueError):
        peak([])


def test_t_interval_on_known_numbers():
    ci = mean_ci([1.0, 2.0, 3.0])  # sd 1, sem 1/sqrt(3), t(0.975, 2) = 4.302653
    assert ci.mean == pytest.approx(2.0)
    assert ci.half_width == pytest.approx(4.302653 / 3**0.5, rel=1e-5)
    ci10 = mean_ci([float(v) for v in range(10)])  # sd 3.02765, t(0.975, 9) = 2.262157
    assert ci10.half_width == pytest.approx(2.262157 * 3.0276504 / 10**0.5, rel=1e-5)
    assert str(mean_ci([5.0])) == "5.0" and mean_ci([5.0]).half_width == 0.0
