"""bench/adaptive.py's comparison at equal error: interpolation along the present settings' front."""

from __future__ import annotations

import pytest

from bench.adaptive import at_equal_error, compare


def test_the_time_at_equal_error_is_interpolated_log_log_along_the_front():
    front = [(1e-4, 100.0), (1e-3, 10.0), (5e-4, 200.0)]  # the last point is dominated: off the front
    assert at_equal_error(front, 1e-4) == pytest.approx(100.0)
    assert at_equal_error(front, 10 ** -3.5) == pytest.approx(10**1.5)  # half way in log-log
    assert at_equal_error(front, 2e-3) == pytest.approx(10.0)  # beyond the coarsest: that point's time
    assert at_equal_error(front, 1e-5) is None  # more accurate than anything present: no comparison


def test_refined_rows_compare_with_uniform_reduced_resolution_too():
    rows = [{"kind": "fixed", "rmse": 1e-3, "cpu_median": 100.0},
            {"kind": "reduced 0.5", "rmse": 1e-2, "cpu_median": 10.0},
            {"kind": "adaptive", "x": 3e-3, "rmse": 1e-3, "cpu_median": 50.0},
            {"kind": "refined 0.5", "x": 1e-2, "rmse": 10 ** -2.5, "cpu_median": 20.0}]
    compare(rows)
    assert rows[2]["ratio"] == pytest.approx(2.0)  # against the fixed step alone
    assert rows[3]["fixed_cpu_at_equal_error"] == pytest.approx(10 ** 1.5)
    assert "ratio" not in rows[0] and "ratio" not in rows[1]
    # the cheapest present frame meeting the target: the fixed step (3e-3), the reduced frame (1e-2)
    assert rows[2]["cheapest_under_target"] == 100.0 and rows[3]["cheapest_under_target"] == 10.0
