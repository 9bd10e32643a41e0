"""Composite mode on analytic scenes: a homogeneous volume has the exact answer
C = c (1 - exp(-sigma L)) + exp(-sigma L) background for the chord length L (computed here in float64).

Tolerances: the GPU works in float32; the transmittance is a product of ~30-200 factors each with a
relative error ~1e-7, so 1e-4 absolute bounds the arithmetic with a wide margin, and early termination
(T < 1e-4, see shaders/common/defines.glsl) adds at most 1e-4 where it fires. Near the silhouette the
chord length changes fast with the ray's position; there the answer must lie between the answers for the
box shrunk and grown by 2e-3 voxels (helpers.envelope).
"""

import numpy as np
import pytest

from tests.gl.helpers import assert_within, envelope, pixel_rays, render, scene, volume

N = 16
BG = [0.1, 0.2, 0.3]
C = np.array([0.9, 0.5, 0.2])


def constant(value=100.0, dtype=np.float32):
    return volume(np.full((N, N, N), value, dtype=dtype))


def composite_expected(alpha, unit, model, color=C, bg=BG):
    sigma = -np.log1p(-alpha) / unit
    bg = np.asarray(bg)

    def fn(t0, t1, hit):
        L = np.where(hit, t1 - t0, 0.0)
        T = np.exp(-sigma * L)[..., None]
        if model == "emission_absorption":
            rgb = color * (1 - T) + T * bg
        elif model == "emission":
            rgb = np.minimum(bg + color * sigma * L[..., None], 1.0)
        else:
            rgb = T * bg
        return np.concatenate([rgb, 1 - T], axis=-1)

    return fn


OUTSIDE = {"position": [40, -30, 25], "target": [7.5, 7.5, 7.5], "up": [0, 0, 1], "fov_deg": 40}


def tf(alpha, color=C, unit=1.0):
    return {"color": [[0, *color]], "opacity": [[0, alpha]], "unit_distance": unit}


@pytest.mark.parametrize("model", ["emission_absorption", "emission", "absorption"])
@pytest.mark.parametrize("sample_distance", [None, 0.7, 3.3])
def test_constant_volume_every_model(gl, renderer, model, sample_distance):
    # 0.7 and 3.3 do not divide the chords: the shorter last segment must be integrated with its length
    vol = constant()
    sc = scene(
        camera=OUTSIDE,
        transfer_function=tf(0.05, unit=0.8),
        volume_model=model,
        sample_distance=sample_distance,
        background=BG,
    )
    img = render(gl, renderer, vol, sc)
    lo, hi = envelope(composite_expected(0.05, 0.8, model), vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-4, model)
    assert (img[..., 3] > 0.1).sum() > 100 and (img[..., 3] == 0).sum() > 50  # hits and misses both


@pytest.mark.parametrize(
    "dtype, value",
    [(np.uint8, 200), (np.int8, -100), (np.uint16, 40000), (np.int16, -32768), (np.float32, 0.37)],
)
def test_every_dtype_decodes_to_data_values(gl, renderer, dtype, value):
    # colour ramps from 0 at value - 1 to 1 at value + 1: c(value) = 0.5 only if the texel decodes exactly
    vol = constant(value, dtype)
    tfn = {"color": [[value - 1, 0, 0, 0], [value + 1, 1, 1, 1]], "opacity": [[0, 1.0]]}
    sc = scene(camera=OUTSIDE, transfer_function=tfn, background=BG)
    img = render(gl, renderer, vol, sc)
    hit = img[..., 3] == 1.0  # alpha = 1 is opaque at once
    assert hit.sum() > 100
    np.testing.assert_allclose(img[hit][:, :3], 0.5, atol=1e-4)


def test_camera_inside_integrates_from_the_eye(gl, renderer):
    vol = constant()
    cam = {"position": [7.5, 6.0, 8.0], "target": [20, 10, 9], "up": [0, 0, 1], "fov_deg": 90}
    sc = scene(camera=cam, transfer_function=tf(0.1), background=BG)
    img = render(gl, renderer, vol, sc)
    lo, hi = envelope(composite_expected(0.1, 1.0, "emission_absorption"), vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-4, "inside")
    assert img[..., 3].min() > 0.3  # every ray starts inside


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_orthographic_rays_parallel_to_each_axis(gl, renderer, axis):
    vol = constant()
    pos = np.array([7.3, 7.6, 7.45])
    pos[axis] = 40.0
    target = pos.copy()
    target[axis] = -3.0
    up = [0, 0, 1] if axis != 2 else [0, 1, 0]
    cam = {
        "position": pos.tolist(),
        "target": target.tolist(),
        "up": up,
        "projection": "orthographic",
        "ortho_height": 20.0,
    }
    sc = scene(camera=cam, transfer_function=tf(0.08), background=BG, width=24, height=20)
    img = render(gl, renderer, vol, sc)
    lo, hi = envelope(composite_expected(0.08, 1.0, "emission_absorption"), vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-4, f"axis {axis}")
    # the inside rays cross the whole depth: alpha = 1 - 0.92^15
    np.testing.assert_allclose(img[10, 12, 3], 1 - 0.92**15, atol=1e-5)


def test_early_termination_error_bound(gl, renderer):
    vol = constant()
    sc = scene(camera=OUTSIDE, transfer_function=tf(0.9), background=[1, 1, 1], sample_distance=0.25)
    img = render(gl, renderer, vol, sc)
    lo, hi = envelope(composite_expected(0.9, 1.0, "emission_absorption", bg=[1, 1, 1]), vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-4 + 1e-5, "early termination")


def test_early_termination_of_an_interactive_frame_drops_at_most_1e_3(gl, renderer):
    # quality "interactive" stops at T < 1e-3 (plan.INTERACTIVE_TERMINATION); at full resolution and the
    # still frame's step it is the still frame but for what that drops
    vol = constant()
    body = dict(camera=OUTSIDE, transfer_function=tf(0.9), background=[1, 1, 1], sample_distance=0.25,
                resolution_scale=1.0)
    sc = scene(**body, quality="interactive")
    img = render(gl, renderer, vol, sc)
    lo, hi = envelope(composite_expected(0.9, 1.0, "emission_absorption", bg=[1, 1, 1]), vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-3 + 1e-5, "interactive early termination")
    still = render(gl, renderer, vol, scene(**body, quality="still"))
    assert 1e-4 < np.abs(img - still).max() <= 1e-3 + 1e-5  # it does stop earlier, by no more than that


def test_shading_of_a_constant_volume_uses_the_vanishing_gradient_rule(gl, renderer):
    vol = constant()
    shading = {"ambient": 0.3, "diffuse": 0.9, "specular": 0.5, "shininess": 10}
    sc = scene(camera=OUTSIDE, transfer_function=tf(0.2), shading=shading, background=BG)
    img = render(gl, renderer, vol, sc)
    flat = np.minimum(C * (0.3 + 0.9), 1.0)  # min(c (ambient + diffuse), 1): no NaN, no specular
    lo, hi = envelope(composite_expected(0.2, 1.0, "emission_absorption", color=flat), vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-4, "shaded constant")


def test_shading_of_a_linear_field_matches_the_formula(gl, renderer):
    a = np.array([0.3, -0.5, 0.8])  # world gradient; N = -a/|a|
    k, j, i = np.mgrid[0:N, 0:N, 0:N].astype(np.float64)
    vol = volume((a[0] * i + a[1] * j + a[2] * k + 20).astype(np.float32))
    shading = {"ambient": 0.1, "diffuse": 0.6, "specular": 0.4, "shininess": 5}
    sc = scene(camera=OUTSIDE, transfer_function=tf(0.2), shading=shading, background=BG)
    img = render(gl, renderer, vol, sc)
    fwd = np.array(OUTSIDE["target"]) - OUTSIDE["position"]
    nl = abs(np.dot(-a / np.linalg.norm(a), -fwd / np.linalg.norm(fwd)))
    lit = np.minimum(C * (0.1 + 0.6 * nl) + 0.4 * nl**5, 1.0)
    lo, hi = envelope(composite_expected(0.2, 1.0, "emission_absorption", color=lit), vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-4, "shaded linear")
