"""The error estimate's arithmetic (server/core/error_estimate.py): Richardson on frames whose error is an
exact power of the step."""

import numpy as np
import pytest

from server.core.error_estimate import ErrorEstimate, error_model, estimate, richardson_factor


@pytest.mark.parametrize("order", [1.0, 2.0])
@pytest.mark.parametrize("ratio", [2.0, 0.5])
def test_richardson_recovers_a_power_law_error_exactly(order, ratio):
    rng = np.random.default_rng(0)
    exact = rng.uniform(0, 1, (6, 5, 4))
    k = rng.normal(0, 1, exact.shape)
    d = 0.3
    frame = exact + k * d**order
    companion = exact + k * (d / ratio) ** order  # ratio 0.5: the companion has twice the step
    got = estimate(frame, companion, ratio, order)
    true = np.abs(frame - exact)
    assert got.rmse == pytest.approx(np.sqrt(np.mean(true**2)), rel=1e-9)
    assert got.max == pytest.approx(true.max(), rel=1e-9)


def test_factors_and_orders():
    assert richardson_factor(2.0, 2.0) == pytest.approx(4 / 3)
    assert richardson_factor(2.0, 1.0) == pytest.approx(2.0)
    assert richardson_factor(2.0, 1.0, smooth=False) == pytest.approx(1 / np.sqrt(1.25))
    assert richardson_factor(0.5, 1.0, smooth=False) == pytest.approx(1 / np.sqrt(5))
    assert error_model("composite", shaded=False) == (2.0, True)
    assert error_model("composite", shaded=True) == (1.0, False)
    assert error_model("mip", shaded=False) == (2.0, False)
    assert error_model("isosurface", shaded=False) == (1.0, False)


def test_noise_like_errors_uncorrelated_between_the_steps():
    """An error that is noise in the sample phase (independent at d and d / 2, rms K d^p at each):
    the estimate's RMSE is the true one to a few per cent."""
    rng = np.random.default_rng(1)
    exact = rng.uniform(0, 1, (200, 200, 4))
    d = 0.5
    frame = exact + rng.normal(0, d, exact.shape)
    companion = exact + rng.normal(0, d / 2, exact.shape)
    got = estimate(frame, companion, 2.0, 1.0, smooth=False)
    assert got.rmse == pytest.approx(np.sqrt(np.mean((frame - exact) ** 2)), rel=0.02)


def test_header_format():
    assert ErrorEstimate(1.234567e-4, 0.02).header() == "rmse=0.0001235; max=0.02"
