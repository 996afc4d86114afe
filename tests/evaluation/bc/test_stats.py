import pytest

from crobo.evaluation.bc.stats import mean_ci, peak, wilson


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


def test_wilson_interval_on_known_numbers():
    """k = 0 and k = n have closed forms (z^2 / (n + z^2) and n / (n + z^2)); 25 of 50 is the
    textbook [0.3664, 0.6336]."""
    z2 = 1.959964**2
    assert wilson(0, 50) == pytest.approx((0.0, z2 / (50 + z2)))
    assert wilson(5, 5) == pytest.approx((5 / (5 + z2), 1.0))
    assert wilson(25, 50) == pytest.approx((0.3664, 0.6336), abs=1e-4)
    for bad in ((1, 0), (-1, 5), (6, 5)):
        with pytest.raises(ValueError, match="0 <= k <= n"):
            wilson(*bad)
