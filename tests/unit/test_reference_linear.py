"""The exact frames of linear fields (server/core/reference_linear.py): closed forms of single rays."""

import numpy as np
import pytest

from server.core.reference_linear import composite_linear

BLACK = [[-3e4, 0, 0, 0], [3e4, 0, 0, 0]]


# a ray of tests/gl/test_sharp_tf.py's float volume (found by Hypothesis), forwards and backwards
@pytest.mark.parametrize("v_enter, v_exit", [(-14367.0655789891, 11406.184245043929),
                                             (11406.184245043929, -14367.0655789891)])
def test_an_opaque_plateau_a_hair_of_the_ray_long_is_opaque(v_enter, v_exit):
    """A step up to opacity 1 at -0.25 and down at 0.25 on a ray whose value runs over 25,773 units: the
    part inside is 2e-5 of the ray, and its ends round onto the TF's points in float64, where the
    contract's value is the one above the step (opacity 1 at -0.25, 0 at 0.25). The part's own side
    counts: the ray is opaque, whichever way it runs."""
    opacity = [[-0.25, 0], [-0.25, 1.0], [0.25, 1.0], [0.25, 0]]
    rgba = composite_linear(BLACK, opacity, 0.0007, np.array([v_enter]), np.array([v_exit]),
                            np.array([13.535325063719164]))
    assert rgba[0, 3] == 1.0


def test_a_triangle_spike_has_its_closed_form_depth():
    """Opacity a triangle of peak p over [c - w/2, c + w/2], constant colour: the depth is l_spike /
    unit_distance times the mean of -ln(1 - alpha) over it, 1 - (1 - p) ln(1 - p) / p... for both halves
    (H(a) = (1 - a) ln(1 - a) + a), so alpha = 1 - exp(-tau) and C = c alpha."""
    p, w, u, length, span = 0.9, 2.0, 0.002, 10.0, 1000.0
    opacity = [[499.0, 0.0], [500.0, p], [501.0, 0.0]]
    colour = [[0, 0.5, 0.25, 1.0], [1000, 0.5, 0.25, 1.0]]
    rgba = composite_linear(colour, opacity, u, np.array([0.0]), np.array([span]), np.array([length]))
    mean = ((1 - p) * np.log1p(-p) + p) / p
    tau = length * w / span * mean / u
    alpha = -np.expm1(-tau)
    assert rgba[0, 3] == pytest.approx(alpha, rel=1e-12)
    assert rgba[0, :3] == pytest.approx(np.array([0.5, 0.25, 1.0]) * alpha, rel=1e-9)
