"""The standard error of a cell's returns: population variance (ddof = 0), by hand."""
import math

import pytest

from airec_jax import stats
from airec_jax.bench import peer_cpp


def test_mean_se_uses_the_population_variance():
    # x = 2, 4, 4, 4, 5, 5, 7, 9: mean 40 / 8 = 5; squared deviations 9, 1, 1, 1, 0, 0,
    # 4, 16 sum to 32; population variance 32 / 8 = 4; SE = sqrt(4 / 8) = sqrt(0.5).
    # (The sample variance, ddof = 1, would give 32 / 7 and SE = sqrt(4 / 7) = 0.756.)
    m, se = stats.mean_se([2, 4, 4, 4, 5, 5, 7, 9])
    assert m == 5.0
    assert se == pytest.approx(math.sqrt(0.5), rel=1e-12)
    # One episode: variance 0, SE 0 (ddof = 1 would divide 0 by 0).
    assert stats.mean_se([3.0]) == (3.0, 0.0)
    # Two episodes -1, 3: mean 1, deviations +-2, variance 4, SE = sqrt(4 / 2) = sqrt(2).
    assert stats.mean_se([-1.0, 3.0]) == pytest.approx((1.0, math.sqrt(2.0)), rel=1e-12)


def test_peer_cpp_uses_the_one_mean_se(monkeypatch):
    # The C++ peer's results are summarised by stats.mean_se itself (no copy of the rule).
    text = ("Discounted return = -1, average = -1\nUndiscounted return = -2, average = -2\n"
            "Discounted return = 3, average = 1\nUndiscounted return = 4, average = 1\n"
            "Runs = 2\n")
    out = peer_cpp.parse_cpp_output(text, episodes=2)
    assert (out["discounted_return_mean"], out["discounted_return_se"]) == \
        pytest.approx((1.0, math.sqrt(2.0)), rel=1e-12)     # as by hand above
    # -2, 4: mean 1, deviations +-3, variance 9, SE = sqrt(9 / 2).
    assert (out["undiscounted_return_mean"], out["undiscounted_return_se"]) == \
        pytest.approx((1.0, math.sqrt(4.5)), rel=1e-12)
    monkeypatch.setattr(stats, "mean_se", lambda xs: (len(xs), -1.0))
    out = peer_cpp.parse_cpp_output(text, episodes=2)
    assert out["discounted_return_se"] == -1.0 and out["undiscounted_return_se"] == -1.0
