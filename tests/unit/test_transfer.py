"""Transfer-function evaluation (steps, ends), the lookup table's documented error, opacity correction."""

import numpy as np
import pytest

from server.core.transfer import build_table, evaluate, extinction, opacity_correct, piecewise


def test_piecewise_linear_and_constant_beyond_ends():
    pts = [[10, 0.0], [20, 1.0]]
    np.testing.assert_allclose(piecewise(pts, [0, 10, 12.5, 20, 99]), [0, 0, 0.25, 1, 1])


def test_step_limits_and_value_at_the_step():
    pts = [[0, 0.0], [5, 0.5], [5, 0.9], [10, 1.0]]
    below, at, above = piecewise(pts, [5 - 1e-9, 5, 5 + 1e-9])
    assert below == pytest.approx(0.5, abs=1e-9)  # first point = limit from below
    assert at == 0.9  # the last point's value at exactly the step
    assert above == pytest.approx(0.9, abs=1e-9)


def test_single_point_is_constant():
    np.testing.assert_allclose(piecewise([[3, 0.7]], [-1, 3, 100]), 0.7)


def test_evaluate_rgba_channels():
    rgba = evaluate([[0, 0, 0.5, 1], [1, 1, 0.5, 0]], [[0, 0.2]], [0.25])
    np.testing.assert_allclose(rgba, [[0.25, 0.5, 0.75, 0.2]])


@pytest.mark.parametrize("integer", [True, False])
def test_table_matches_tf_within_documented_error(integer):
    color = [[20, 0, 0, 0], [100, 1, 0.5, 0], [180, 0, 1, 1]]
    opacity = [[50, 0], [50, 0.6], [200, 1]]  # a step at 50
    t = build_table(color, opacity, (0, 255), integer)
    assert 20 - 0.1 < t.lo < 20 and 200 < t.hi < 200 + 0.1  # the TF span, one cell of margin
    x = np.linspace(0, 255, 20001)
    err = np.abs(t.lookup(x) - evaluate(color, opacity, x))
    near_step = np.abs(x - 50) < t.resolution
    # kinks: |slope change| * h / 4, slopes here are at most 1/80 per unit; float32 entries add ~6e-8
    assert err[~near_step].max() <= (2 / 80) * t.resolution / 4 + 1e-6
    assert err[near_step].max() <= 0.6 + 1e-6  # the step becomes a ramp of width h
    assert t.resolution <= 1 / 32
    assert t.size <= 16384


def test_table_narrows_to_the_tf_span_and_sizes_for_uint16():
    t = build_table([[1000, 1, 1, 1]], [[1000, 0], [1100, 1]], (0, 65535), integer_data=True)
    assert 1000 - 0.1 < t.lo < 1000 and 1100 < t.hi < 1100 + 0.1  # only [1000, 1100] varies
    t = build_table([[0, 1, 1, 1]], [[0, 0], [65535, 1]], (0, 65535), integer_data=True)
    assert t.size == 16382 and t.resolution == pytest.approx(65535 / 16379)
    np.testing.assert_array_equal(t.rgba[[1, -2], 3], [0, 1])  # both ends are entries
    t = build_table([[0, 1, 1, 1]], [[0, 0], [4096, 1]], (0, 4096), integer_data=True)
    assert t.size <= 16384 and t.resolution == 0.5


@pytest.mark.parametrize(
    "integer, rng",
    [
        (True, (0, 500)),
        (True, (-1024, 3071)),
        (True, (-32768, 32767)),
        (False, (0.0, 1.0)),
        (False, (-0.3, 0.7)),
    ],
)
def test_steps_at_grid_points_are_exact_entries(integer, rng):
    s = rng[1] if integer else 0.25  # a step at the data max (integer) / at a dyadic value (float)
    s = rng[1] if rng == (-0.3, 0.7) else s  # uniform grid: only the ends are sure to be entries
    t = build_table([[rng[0], 0, 0, 1], [s, 0, 0, 1], [s, 1, 0, 0]], [[rng[0], 1]], rng, integer)
    e = (s - t.lo) / t.resolution
    assert abs(e - round(e)) < 1e-9  # the step value is an entry...
    np.testing.assert_array_equal(t.rgba[round(e)], [1, 0, 0, 1])  # ... holding the last point
    np.testing.assert_array_equal(t.lookup([s])[0], [1, 0, 0, 1])


def test_table_of_a_constant_volume():
    t = build_table([[0, 0, 0, 0], [10, 1, 1, 1]], [[0, 0], [10, 1]], (4, 4), integer_data=False)
    np.testing.assert_allclose(t.lookup([4.0])[0], [0.4, 0.4, 0.4, 0.4], atol=1e-6)


def test_coord_affine_hits_texel_centres():
    t = build_table([[0, 0, 0, 0]], [[0, 0], [1, 1]], (0, 1), integer_data=False)
    a, b = t.coord_affine()
    n = t.size
    assert a * t.lo + b == pytest.approx(0.5 / n)
    assert a * t.hi + b == pytest.approx((n - 0.5) / n)


def test_opacity_correction_exact_and_composes():
    a = np.array([0.0, 0.3, 0.99, 1.0])
    np.testing.assert_allclose(opacity_correct(a, 1.0, 1.0), a)
    np.testing.assert_allclose(opacity_correct(0.3, 2.0, 1.0), 1 - 0.7**2)
    # two half steps give the opacity of one full step
    h = opacity_correct(0.3, 0.25, 0.5)
    assert 1 - (1 - h) ** 2 == pytest.approx(0.3)
    assert opacity_correct(1.0, 1e-9, 1.0) == 1.0  # alpha 1 is opaque at once
    np.testing.assert_allclose(extinction([0.0, 0.5], 2.0), [0.0, np.log(2) / 2])
    assert np.isinf(extinction(1.0, 1.0))


@pytest.mark.parametrize("integer", [True, False])
def test_constant_ends_bound_the_values_whose_lookup_is_an_end_entry(integer):
    # a window: black and transparent up to -200, a ramp to 300, white and opaque above (a MIP window)
    tf_c, tf_o = [[-200, 0, 0, 0], [300, 1, 1, 1]], [[-200, 0], [300, 1]]
    t = build_table(tf_c, tf_o, (-1000.0, 1500.0), integer)
    lo, hi = t.constant_ends
    assert -200 - 2 * t.resolution <= lo <= -200 and 300 <= hi <= 300 + 2 * t.resolution
    x = np.concatenate([np.linspace(hi, 1500.0, 4001), [hi, np.nextafter(hi, np.inf)]])
    assert np.array_equal(t.lookup(x), np.broadcast_to(t.rgba[-1], (x.size, 4)).astype(np.float64))
    x = np.linspace(-1000.0, lo, 4001)
    assert np.array_equal(t.lookup(x), np.broadcast_to(t.rgba[0], (x.size, 4)).astype(np.float64))
    # inside the ramp the lookup is not an end's
    assert not np.array_equal(t.lookup([hi - 3 * t.resolution])[0], t.rgba[-1])
    assert not np.array_equal(t.lookup([lo + 3 * t.resolution])[0], t.rgba[0])


def test_constant_ends_of_a_ramp_over_the_data_and_of_a_constant_tf():
    t = build_table([[0, 0, 0, 0], [255, 1, 1, 1]], [[0, 0], [255, 1]], (0.0, 255.0), True)
    lo, hi = t.constant_ends
    assert lo < 0 and hi > 255  # never constant inside the data: MIP / MinIP keep the data's own bounds
    t = build_table([[0, 0.5, 0.5, 0.5]], [[0, 0.7]], (0.0, 255.0), True)
    lo, hi = t.constant_ends
    assert hi < 0 + 2 * t.resolution and lo > 255 - 2 * t.resolution  # constant: every extreme is the same
