"""Pre-integrated composite (modes/composite.glsl, server/core/preintegration.py) on analytic scenes.

The scenes are ramps v = G x along the viewing axis (orthographic rays along +x, so the trilinear field
is exactly linear along every ray and the pre-integrated segment is exact), and the oblique linear
field of test_sharp_tf.py. Expected pixels are closed forms integrated in float64 with 1e6 steps, the
float64 reference renderer, and the exact frames of linear fields (server/core/reference_linear.py).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from server.core.reference import render_reference
from server.core.reference_linear import render_linear
from server.core.transfer import evaluate
from tests.gl.helpers import render, scene, volume
from tests.gl.test_sharp_tf import CAM as SHARP_CAM
from tests.gl.test_sharp_tf import linear_volume

BG = [0.1, 0.2, 0.3]
C = [0.9, 0.5, 0.2]
ALONG_X = {"position": [-5, 12, 12], "target": [0, 12, 12], "up": [0, 0, 1], "projection": "orthographic",
           "ortho_height": 16.0}


def ramp(gradient=10.0, n=25, dtype=np.uint8):
    """v = gradient * i on a (n, 6, n) grid... (nz, ny, nx) = (n, n, n) kept small."""
    i = np.arange(n, dtype=np.float64)
    data = np.broadcast_to(gradient * i, (n, n, n))
    return volume(np.ascontiguousarray(data.astype(dtype)))


def expected_along(tf, gradient, length, bg=BG, n=1_000_000):
    """(rgb, alpha) of a ray through v = gradient * x for x in [0, length] (midpoint rule, exact exp)."""
    x = (np.arange(n) + 0.5) * (length / n)
    rgba = evaluate(tf["color"], tf["opacity"], gradient * x)
    with np.errstate(divide="ignore"):
        dtau = -np.log1p(-rgba[:, 3]) / tf.get("unit_distance", 1.0) * (length / n)
    before = np.concatenate([[0.0], np.cumsum(dtau)[:-1]])
    col = (rgba[:, :3] * (np.exp(-before) * -np.expm1(-dtau))[:, None]).sum(axis=0)
    t = np.exp(-dtau.sum())
    return np.append(col + t * np.asarray(bg), 1 - t)


SPIKE = {"color": [[0, *C]], "opacity": [[170, 0.0], [170.125, 0.9], [170.25, 0.0]], "unit_distance": 0.05}


def test_a_thin_spike_shows_as_a_layer_with_the_right_opacity(gl, renderer):
    """A TF spike 0.25 units wide, steps changing the value by 5 units: point samples miss it (or catch
    it on some pixels: stripes); the segments integrated over the TF's pieces keep its whole optical
    depth on every ray."""
    vol = ramp()
    want = expected_along(SPIKE, 10.0, 24.0)
    assert want[3] > 0.25  # a clearly visible layer
    sc = scene(width=8, height=8, camera=ALONG_X, transfer_function=SPIKE, background=BG,
               sample_distance=0.5, preintegration=True)
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.002)  # resolves the spike (0.025 voxel)
    np.testing.assert_allclose(ref, np.broadcast_to(want, ref.shape), atol=2e-3)
    err = np.abs(img - want).max()
    assert err < 2e-3, f"pre-integrated spike layer off by {err:.3g}"
    point = render(gl, renderer, vol, replace(sc, preintegration=False))
    assert np.abs(point - want).max() > 0.1  # the point-sampled TF loses the layer: the test can fail


@pytest.mark.parametrize("d", [0.7, 0.9, 1.1, 2.3])
def test_last_shorter_segment_uses_its_true_length(gl, renderer, d):
    """Rays of length 24 with d not dividing it: the last segment (24 mod d = 0.2, 0.6, 0.9, 1.0) is
    integrated with its true length (the trapezoid on the same rays is off by 7e-5 and 6e-3)."""
    tf = {"color": [[0, 0, 0, 1], [240, 1, 0.5, 0]], "opacity": [[0, 0.0], [240, 0.2]]}
    vol = ramp()
    sc = scene(width=4, height=4, camera=ALONG_X, transfer_function=tf, background=BG, sample_distance=d,
               preintegration=True, jitter=False)
    img = render(gl, renderer, vol, sc)
    want = expected_along(tf, 10.0, 24.0)
    assert np.abs(img[..., 3] - want[3]).max() < 2e-5
    assert np.abs(img - want).max() < 2e-4


def test_step_on_integer_data_is_exact_at_and_beside_it(gl, renderer):
    """Homogeneous material at the step value (the last point's opacity), one below (the ramp's
    limit) and one above is exactly the corrected opacity."""
    values = [0, 99, 100, 101, 255]
    data = np.zeros((6, 2, 5), np.uint8)
    data[:] = np.array(values, np.uint8)  # column i (x = i) holds values[i]
    vol = volume(data)
    tf = {"color": [[0, *C]], "opacity": [[0, 0], [100, 0.05], [100, 0.6], [255, 0.6]]}
    sc = scene(width=5, height=1, transfer_function=tf, background=BG, sample_distance=0.3,
               preintegration=True,
               camera={"position": [2, 0.5, -3], "target": [2, 0.5, 0], "up": [0, 1, 0],
                       "projection": "orthographic", "ortho_height": 1.0})
    img = render(gl, renderer, vol, sc)
    alpha_tf = evaluate(tf["color"], tf["opacity"], values)[:, 3]
    want_a = 1 - (1 - alpha_tf) ** 5.0
    # right = forward x up = z x y = -x: column 0 sees x = 4
    got = img[0, ::-1]
    np.testing.assert_allclose(got[:, 3], want_a, atol=2e-6)
    np.testing.assert_allclose(got[:, :3], np.outer(want_a, C) + np.outer(1 - want_a, BG), atol=2e-6)


def test_step_crossed_on_wide_range_data_matches_the_reference(gl, renderer):
    """int16 data over [-1000, 1400]: rays crossing the step at 300 at every phase between samples
    (the point-sampled trapezoid is off by 6.4e-3; the 256-node table that came before by 2.1e-4)."""
    n = 25
    i = np.arange(n, dtype=np.float64)
    # v = -1000 + 100 x + (y - 12) * 0.37: each row of pixels crosses 300 at another phase
    data = (-1000 + 100 * i[None, None, :] + 0.37 * (i[None, :, None] - 12)) * np.ones((n, 1, 1))
    vol = volume(np.round(data).astype(np.int16))
    tf = {"color": [[-1000, 0.2, 0.2, 1], [1400, 1, 0.8, 0.4]], "opacity": [[300, 0.0], [300, 0.3]],
          "unit_distance": 2.0}
    sc = scene(width=16, height=16, camera=ALONG_X, transfer_function=tf, background=BG,
               sample_distance=0.5, preintegration=True)
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.01)
    err = np.abs(img - ref).max()
    assert err < 1e-3, f"step crossing off by {err:.3g}"
    assert ref[..., 3].min() > 0.5


def sawtooth_colour(period: float, top: float) -> list:
    """Red ramping 0 -> 1 (green 1 -> 0) over every `period` data units, then stepping back: every part of
    a segment sees its colour change by up to 1, always the same way (errors in the colour weight add up
    along a ray instead of cancelling)."""
    points = []
    for v in np.arange(0.0, top, period):
        points += [[v, 0.0, 1.0, 0.5], [v + period, 1.0, 0.0, 0.5]]
    return points


@pytest.mark.parametrize("opacity, what", [
    ([[0, 1e-4]], "constant opacity 1e-4: part depths ~3e-5"),
    ([[0, 1e-2]], "constant opacity 1e-2: part depths ~3e-3, where 1 - e^-x cancels"),
    ([[0, 0.0], [260, 3e-4]], "opacity ramp 0 -> 3e-4: the halves' depths differ"),
])
def test_colour_rule_at_small_optical_depth_under_a_steep_colour_ramp(gl, renderer, opacity, what):
    """The colour rule's small-depth series (composite.glsl: w0's below depth 0.5, expm1_small's below
    1e-3) are what keeps it exact in float32: the direct forms, 1/x - e^-x / (1 - e^-x) and e^x - 1,
    lose ~1e-7 / x of the colour change to rounding at depth x. On a linear field (exact frame:
    reference_linear) under a sawtooth colour (a full 0 -> 1 change about every segment) at tiny
    opacity, a pixel's colour error over its alpha is the colour weight's error in units of the colour
    change, so the bounds (median 1e-5, max 1e-4) catch an error of 1e-4 of the change in every part.
    Measured (llvmpipe, 20 x 16 pixels, d = 0.5), today: median 2.9e-7 / 2.3e-6 / 3.5e-7, max 2.3e-5 /
    2.9e-5 / 2.3e-5 (the largest on rays grazing the box's edges); w0 without its series: median
    7.3e-4 / 5.1e-4 / 4.4e-4, max 1.5e-3 / 5.3e-3 / 2.0e-3; e^x - 1 without its series (only the ramp
    has halves of unequal depth): median 8.4e-5, max 6.4e-4; one_minus without its series (below 1e-3):
    median 7.7e-4 / - / 5.9e-4."""
    vol, v0, g = linear_volume("uint8")
    tf = {"color": sawtooth_colour(6.0, 260.0), "opacity": opacity}
    sc = scene(width=20, height=16, camera=SHARP_CAM, transfer_function=tf, background=[0, 0, 0],
               sample_distance=0.5, preintegration=True, jitter=False)
    img = render(gl, renderer, vol, sc)
    truth = render_linear(v0, g, vol.dims, vol.geometry, sc)
    hit = truth[..., 3] > 0
    assert hit.mean() > 0.6 and truth[..., 3].max() < 0.2, what  # not vacuous; thin all along
    err = np.abs(img[..., :3] - truth[..., :3]).max(axis=-1)[hit] / truth[..., 3][hit]
    assert np.median(err) < 1e-5 and err.max() < 1e-4, (
        f"{what}: colour error / alpha median {np.median(err):.3g}, max {err.max():.3g}")
