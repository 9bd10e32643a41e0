"""Sharp transfer functions (spikes and steps a few data units wide) at every data range, against exact
frames (issue 17's hard cases).

On a LINEAR field (samples v0 + g . (i, j, k)) the trilinear reconstruction is linear along every ray,
so the exact frame is known: server/core/reference_linear.py integrates each ray split at the TF's
points. That is the truth here, whatever the data range; elsewhere (curved fields) the truth is the
float64 reference renderer at a step that resolves the TF's features.

Targets (issue 17): at the default quality RMSE <= 2e-3 and max <= 2e-2 on every case; at a quarter-voxel
step RMSE <= 5e-4. The default must never be worse than plain sampling at the same step, and its error
must fall with the step down to the floor early ray termination sets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from server.core.reference import render_reference
from server.core.reference_linear import render_linear
from tests.gl.helpers import render, scene, volume
from tests.gl.test_vs_reference import BG, blob

# data ranges of issue 17: 8-bit, 12-bit CT, full 16-bit, and float data around zero
RANGES = {"uint8": ("uint8", 0, 255), "ct12": ("uint16", 0, 4095), "uint16": ("uint16", 0, 65535),
          "float": ("float32", -3e4, 3e4)}
DIMS = (18, 12, 10)  # (nx, ny, nz)
FRACTIONS = np.array([17, 3, 2]) / 22  # of the range per index step along i, j, k: v spans ~ the range


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def linear_volume(kind, spacing=(1, 1, 1), direction=None, origin=(0, 0, 0)):
    """(volume, v0, gradient): samples v0 + gradient . (i, j, k) exactly representable in the dtype,
    spanning nearly the whole range of `kind`."""
    dtype, lo, hi = RANGES[kind]
    steps = np.asarray(DIMS) - 1
    g = (hi - lo) * FRACTIONS / steps
    if dtype != "float32":
        g = np.floor(g)  # integer samples
    else:
        g = np.round(g * 8) / 8  # eighths: every sample (|v| < 2^15) is exact in float32
    i, j, k = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in DIMS), indexing="ij")
    v = lo + g[0] * i + g[1] * j + g[2] * k
    data = np.transpose(v, (2, 1, 0)).astype(dtype)  # (nz, ny, nx)
    assert np.array_equal(data.astype(np.float64), np.transpose(v, (2, 1, 0)))  # exact in the dtype
    return volume(data, spacing=spacing, direction=direction, origin=origin), float(lo), g


def spikes(kind, width, peak=0.9, plateau=False):
    """Three triangular opacity spikes `width` data units wide at non-integer values through the range
    (with `plateau`, each holds `peak` over its middle half), under a colour ramp; unit_distance chosen so
    a ray crossing one spike at this volume's gradient gets an optical depth of about 1."""
    dtype, lo, hi = RANGES[kind]
    centres = lo + (hi - lo) * np.array([0.31, 0.52, 0.71]) + 0.37
    opacity = []
    for c in centres:
        if plateau:
            opacity += [[c - width / 2, 0], [c - width / 4, peak], [c + width / 4, peak], [c + width / 2, 0]]
        else:
            opacity += [[c - width / 2, 0], [c, peak], [c + width / 2, 0]]
    grad = np.linalg.norm((hi - lo) * FRACTIONS / (np.asarray(DIMS) - 1))
    mean_sigma = 1 - (0 - (1 - peak) * math.log(1 - peak)) / peak if peak < 1 else 1.0
    return {"color": [[lo, 0.2, 0.4, 1.0], [hi, 1.0, 0.8, 0.2]], "opacity": opacity,
            "unit_distance": width * mean_sigma / grad}


# an oblique view: every pixel's ray crosses the box through a different range of values
CAM = {"position": [-14, -9, 22], "target": [8.5, 5.5, 4.5], "up": [0, 0, 1], "fov_deg": 28}


def errors(img, truth):
    e = np.abs(img - truth)
    return float(np.sqrt(np.mean(e**2))), float(e.max())


def check(gl, renderer, vol, v0, g, sc, rmse_max, max_max, what):
    img = render(gl, renderer, vol, sc)
    truth = render_linear(v0, g, vol.dims, vol.geometry, sc)
    assert truth[..., 3].max() > 0.5 and (truth[..., 3] > 0.05).mean() > 0.2, what  # not vacuous
    rmse, worst = errors(img, truth)
    assert rmse <= rmse_max and worst <= max_max, f"{what}: RMSE {rmse:.3g}, max {worst:.3g}"
    return rmse, worst


@pytest.mark.parametrize("kind", list(RANGES))
@pytest.mark.parametrize("width", [1, 2, 5])
def test_spikes_at_every_data_range_default_and_quarter_voxel(gl, renderer, kind, width):
    vol, v0, g = linear_volume(kind)
    tf = spikes(kind, width)
    base = {"width": 20, "height": 16, "camera": CAM, "transfer_function": tf, "background": BG}
    check(gl, renderer, vol, v0, g, scene(**base), 2e-3, 2e-2, f"{kind} width {width} default")
    check(gl, renderer, vol, v0, g, scene(**base, sample_distance=0.25), 5e-4, 2e-2,
          f"{kind} width {width} quarter voxel")


@pytest.mark.parametrize("kind", ["uint8", "uint16", "float"])
@pytest.mark.parametrize("plateau", [False, True])
def test_opacity_one_spikes(gl, renderer, kind, plateau):
    """Spikes rising to opacity 1: a triangle has a finite optical depth (-ln(1 - alpha) is integrable),
    a plateau at 1 is opaque at once and shows the colour at its face."""
    vol, v0, g = linear_volume(kind)
    tf = spikes(kind, 2, peak=1.0, plateau=plateau)
    sc = scene(width=20, height=16, camera=CAM, transfer_function=tf, background=BG)
    check(gl, renderer, vol, v0, g, sc, 2e-3, 2e-2, f"{kind} opacity-1 {'plateau' if plateau else 'spike'}")


@pytest.mark.parametrize("d", [0.37, 0.73, 1.61])
def test_steps_at_non_integer_values_and_non_integer_sample_distances(gl, renderer, d):
    """A colour and opacity step at 30517.37 (uint16), a spike beside it, sample distances that divide
    nothing: each segment crossing the step integrates both sides exactly."""
    vol, v0, g = linear_volume("uint16")
    s = 30517.37
    tf = {"color": [[0, 0, 0, 1], [s, 0, 0.5, 1], [s, 1, 0.6, 0.1], [65535, 1, 1, 0]],
          "opacity": [[s, 0.0], [s, 0.3], [s + 3000, 0.3], [s + 3000, 0], [47000.5, 0], [47001.5, 0.8],
                      [47002.5, 0]], "unit_distance": 0.2}
    sc = scene(width=20, height=16, camera=CAM, transfer_function=tf, background=BG, sample_distance=d)
    check(gl, renderer, vol, v0, g, sc, 2e-3, 2e-2, f"step, d = {d}")


@pytest.mark.parametrize("kind", ["uint8", "uint16", "float"])
def test_spikes_on_oblique_anisotropic_grids(gl, renderer, kind):
    d = rotation([1, 2, 3], 0.9)
    spacing = (0.7, 1.3, 2.1)
    vol, v0, g = linear_volume(kind, spacing=spacing, direction=d, origin=(5.0, -3.0, 2.0))
    centre = np.array([5.0, -3.0, 2.0]) + d @ ((np.asarray(DIMS) - 1) * spacing / 2)
    cam = {"position": (centre + [-20, -14, 26]).tolist(), "target": centre.tolist(), "up": [0, 0, 1],
           "fov_deg": 40}
    tf = spikes(kind, 2)
    tf["unit_distance"] *= 1.3  # the world gradient is smaller on the stretched grid
    for extra, rmse_max in (({}, 2e-3), ({"sample_distance": 0.25 * 0.7}, 5e-4)):
        sc = scene(width=20, height=16, camera=cam, transfer_function=tf, background=BG, **extra)
        check(gl, renderer, vol, v0, g, sc, rmse_max, 2e-2, f"{kind} oblique {extra}")


def sweep_errors(gl, renderer, vol, sc_kw, truth_of, distances):
    out = []
    for dv in distances:
        row = []
        for pre in (None, False):
            sc = scene(**sc_kw, sample_distance=dv, preintegration=pre)
            row.append(errors(render(gl, renderer, vol, sc), truth_of(sc)))
        out.append(row)
    return out


FLOOR = 3e-5  # early ray termination (T < 1e-4) and float32: below this RMSE the order may wobble


def assert_sweep(rows, distances, what):
    for (default, plain), dv in zip(rows, distances):
        assert default[0] <= plain[0] + 1e-6, f"{what}, d {dv}: default {default[0]:.3g} > {plain[0]:.3g}"
    rmse = [r[0][0] for r in rows]
    for a, b, dv in zip(rmse, rmse[1:], distances[1:]):
        assert b <= max(a, FLOOR), f"{what}: RMSE rose from {a:.3g} to {b:.3g} at d {dv} ({rmse})"


@pytest.mark.parametrize("kind", ["uint8", "uint16", "float"])
def test_step_sweep_on_a_linear_field_default_never_worse_than_plain_and_monotone(gl, renderer, kind):
    vol, v0, g = linear_volume(kind)
    kw = {"width": 16, "height": 12, "camera": CAM, "transfer_function": spikes(kind, 2), "background": BG}
    distances = [1.0, 0.5, 0.25, 0.125, 0.0625]
    rows = sweep_errors(gl, renderer, vol, kw, lambda sc: render_linear(v0, g, vol.dims, vol.geometry, sc),
                        distances)
    assert_sweep(rows, distances, kind)
    assert max(r[1][0] for r in rows) > 1e-2  # plain sampling misses the spikes: the check can fail


def test_step_sweep_on_a_curved_field_against_the_reference(gl, renderer):
    """The blob (curved: the value is not linear between samples) with three 20-unit spikes: here the
    error comes from the curvature and falls with the step; the reference resolves each spike with ~20
    steps."""
    vol = volume(blob())  # values 0 .. 1000, |grad| up to ~150 per voxel
    tf = {"color": [[0, 0.2, 0.4, 1], [1000, 1, 0.8, 0.2]],
          "opacity": [[230, 0], [240, 0.6], [250, 0], [470, 0], [480, 0.7], [490, 0], [700, 0], [710, 0.8],
                      [720, 0]], "unit_distance": 0.2}
    cam = {"position": [60, 50, 40], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 25}
    kw = {"width": 16, "height": 12, "camera": cam, "transfer_function": tf, "background": BG}
    distances = [1.0, 0.5, 0.25, 0.125]
    rows = sweep_errors(gl, renderer, vol, kw,
                        lambda sc: render_reference(vol.data, vol.geometry, sc, step=1 / 128), distances)
    assert_sweep(rows, distances, "blob")
    assert rows[0][0][0] > 4 * max(rows[-1][0][0], FLOOR)  # it does fall: the check can fail


NARROW_TFS = st.integers(1, 4).flatmap(lambda n: st.tuples(
    st.lists(st.floats(0.05, 0.95), min_size=n, max_size=n),  # feature positions (fraction of range)
    st.lists(st.floats(0.5, 20.0), min_size=n, max_size=n),  # widths in data units
    st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n),  # peak opacities
    st.lists(st.sampled_from(["spike", "step", "plateau"]), min_size=n, max_size=n),
    st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)), min_size=2, max_size=5),
))


def narrow_tf(kind, drawn):
    """A TF of narrow features from Hypothesis' draw, for data of `kind` (sorted, non-overlapping)."""
    positions, widths, peaks, shapes, colours = drawn
    dtype, lo, hi = RANGES[kind]
    opacity = []
    x = lo
    for f, w, a, shape in sorted(zip(positions, widths, peaks, shapes)):
        c = max(lo + f * (hi - lo), x + w)  # after the previous feature
        if c + w > hi:
            break
        if shape == "spike":
            opacity += [[c - w / 2, 0], [c, a], [c + w / 2, 0]]
        elif shape == "plateau":
            opacity += [[c - w / 2, 0], [c - w / 4, a], [c + w / 4, a], [c + w / 2, 0]]
        else:  # a step up and, w later, down
            opacity += [[c - w / 2, 0], [c - w / 2, a], [c + w / 2, a], [c + w / 2, 0]]
        x = c + w / 2
    opacity = opacity or [[lo, 0]]
    xs = np.linspace(lo, hi, len(colours))
    color = [[float(v), *c] for v, c in zip(xs, colours)]
    grad = np.linalg.norm((hi - lo) * FRACTIONS / (np.asarray(DIMS) - 1))
    return {"color": color, "opacity": opacity, "unit_distance": 2.0 / grad}


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(list(RANGES)), drawn=NARROW_TFS)
# found by Hypothesis: an opacity-1 plateau 0.5 units wide on a field of 2727 units per voxel, which one
# ray crosses in 2e-5 of its length (the exact frame took it as empty: reference_linear's step ends)
@example(kind="float", drawn=([0.5, 0.5, 0.5], [1.0, 1.0, 0.5], [1.0, 1.0, 1.0], ["spike", "spike", "step"],
                              [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]))
def test_hypothesis_narrow_tfs_against_the_exact_frame(gl, renderer, kind, drawn):
    vol, v0, g = linear_volume(kind)
    tf = narrow_tf(kind, drawn)
    sc = scene(width=12, height=10, camera=CAM, transfer_function=tf, background=BG)
    img = render(gl, renderer, vol, sc)
    truth = render_linear(v0, g, vol.dims, vol.geometry, sc)
    rmse, worst = errors(img, truth)
    assert rmse <= 2e-3 and worst <= 2e-2, f"{kind} {tf}: RMSE {rmse:.3g}, max {worst:.3g}"
