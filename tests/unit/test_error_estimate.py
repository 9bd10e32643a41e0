"""The error estimate's arithmetic (server/core/error_estimate.py): Richardson on frames whose error is an
exact power of the step, noise-like errors, and whole pixels missed at the coarser step (isosurfaces)."""

import numpy as np
import pytest

from server.core.error_estimate import (
    ISO_STEP_RATIO,
    ErrorEstimate,
    ErrorModel,
    error_model,
    estimate,
    richardson_factor,
)


@pytest.mark.parametrize("order", [1.0, 2.0])
@pytest.mark.parametrize("ratio", [2.0, 0.5, 8.0])
def test_richardson_recovers_a_power_law_error_exactly(order, ratio):
    rng = np.random.default_rng(0)
    exact = rng.uniform(0, 1, (6, 5, 4))
    k = rng.normal(0, 1, exact.shape)
    d = 0.3
    frame = exact + k * d**order
    companion = exact + k * (d / ratio) ** order  # ratio 0.5: the companion has twice the step
    got = estimate(frame, companion, ratio, ErrorModel(order, "smooth"))
    true = np.abs(frame - exact)
    assert got.rmse == pytest.approx(np.sqrt(np.mean(true**2)), rel=1e-9)
    assert got.max == pytest.approx(true.max(), rel=1e-9)


def test_factors_and_orders():
    assert richardson_factor(2.0, 2.0) == pytest.approx(4 / 3)
    assert richardson_factor(2.0, 1.0) == pytest.approx(2.0)
    assert richardson_factor(2.0, 1.0, "noise") == pytest.approx(1 / np.sqrt(1.25))
    assert richardson_factor(0.5, 1.0, "noise") == pytest.approx(1 / np.sqrt(5))
    assert richardson_factor(8.0, 0.5, "nested") == pytest.approx(1 / np.sqrt(1 - 1 / 8))
    assert richardson_factor(0.5, 0.5, "nested") == pytest.approx(1.0)
    with pytest.raises(ValueError, match="kind"):
        richardson_factor(2.0, 1.0, "other")
    assert error_model("composite", shaded=False) == ErrorModel(2.0, "smooth", 2.0)
    assert error_model("composite", shaded=True) == ErrorModel(1.0, "noise", 2.0)
    assert error_model("mip", shaded=False) == ErrorModel(2.0, "noise", 2.0)
    assert error_model("isosurface", shaded=True) == ErrorModel(0.5, "nested", ISO_STEP_RATIO)
    assert error_model("isosurface", shaded=True).ratios() == (8.0, 4.0, 2.0, 0.5)
    assert error_model("mip", shaded=False).ratios() == (2.0, 0.5)


def test_noise_like_errors_uncorrelated_between_the_steps():
    """An error that is noise in the sample phase (independent at d and d / 2, rms K d^p at each):
    the estimate's RMSE is the true one to a few per cent."""
    rng = np.random.default_rng(1)
    exact = rng.uniform(0, 1, (200, 200, 4))
    d = 0.5
    frame = exact + rng.normal(0, d, exact.shape)
    companion = exact + rng.normal(0, d / 2, exact.shape)
    got = estimate(frame, companion, 2.0, ErrorModel(1.0, "noise"))
    assert got.rmse == pytest.approx(np.sqrt(np.mean((frame - exact) ** 2)), rel=0.02)


@pytest.mark.parametrize("ratio", [8.0, 2.0, 0.5])
def test_thin_surface_missed_by_the_coarser_grid(ratio):
    """The isosurface's model: a pixel whose ray crosses a chord [x, x + c] of surface is wrong (by 1 in
    every channel) when no sample k s of its grid lies on the chord. The two steps' grids are nested (the
    coarser one's samples are among the finer one's), so a chord the finer grid misses the coarser one
    misses too. Chords uniform in [0, 4 d] at a uniform phase: the estimate's RMSE is the true one to a
    few per cent, companion finer (8, 2) or coarser (0.5)."""
    rng = np.random.default_rng(2)
    d, n = 0.5, 400_000
    coarse = max(d, d / ratio)
    x = rng.uniform(0, coarse, n)
    c = rng.uniform(0, 4 * d, n)

    def missed(s):
        return np.ceil(x / s) * s > x + c

    exact = np.ones((n, 1, 4))
    frame = np.where(missed(d)[:, None, None], 0.0, exact)
    companion = np.where(missed(d / ratio)[:, None, None], 0.0, exact)
    got = estimate(frame, companion, ratio, ErrorModel(0.5, "nested"))
    assert got.rmse == pytest.approx(np.sqrt(np.mean((frame - exact) ** 2)), rel=0.03)
    assert got.rmse != pytest.approx(estimate(frame, companion, ratio, ErrorModel(0.5, "noise")).rmse,
                                     rel=0.03)


def test_header_format():
    assert ErrorEstimate(1.234567e-4, 0.02).header() == "rmse=0.0001235; max=0.02"
