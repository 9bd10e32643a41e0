"""MIP, MinIP, average and isosurface on analytic scenes, nearest vs linear, samples_per_pixel, TF steps.

A field linear in the indices is reproduced exactly by trilinear reconstruction and is linear along every
ray, so: max / min over the chord are at its end points, the length-weighted mean is their average, and
the first point with v >= iso has a closed form. Tolerances: positions carry float32 rounding (~1e-5
voxels, times |grad| <= 1 here), and the TF table is exact on a single linear piece, so 1e-4 on pixel
values is ~10x the arithmetic error. Near the silhouette helpers.envelope brackets the answer.
"""

import numpy as np
import pytest

from server.core.transfer import evaluate
from tests.gl.helpers import assert_within, chord, envelope, pixel_rays, render, scene, to_index, volume

N = 16
BG = np.array([0.2, 0.1, 0.4])
A = np.array([0.6, -0.3, 0.45])  # index-space gradient of the ramp
B = 10.0


def ramp(a=A, b=B, dtype=np.float32):
    k, j, i = np.mgrid[0:N, 0:N, 0:N].astype(np.float64)
    return volume((a[0] * i + a[1] * j + a[2] * k + b).astype(dtype))


def ramp_tf(vol):
    lo, hi = vol.value_range
    return {"color": [[lo, 0.0, 0.2, 1.0], [hi, 1.0, 0.7, 0.0]], "opacity": [[lo, 0.1], [hi, 0.9]]}


CAM = {"position": [35, -25, 30], "target": [7.5, 7.5, 7.5], "up": [0, 0, 1], "fov_deg": 45}
# looking from the low corner of the ramp: rays enter low and cross upwards, some enter above iso = 13
CAM_LOW = {"position": [-20, 40, -15], "target": [7.5, 7.5, 7.5], "up": [0, 0, 1], "fov_deg": 45}


def mapped(tfn, m, bg=BG):
    rgba = evaluate(tfn["color"], tfn["opacity"], m)
    return np.concatenate([rgba[..., 3:] * rgba[..., :3] + (1 - rgba[..., 3:]) * bg, rgba[..., 3:]], axis=-1)


def endpoint_values(vol, sc, a=A, b=B):
    o, d = to_index(vol, *pixel_rays(sc))

    def at(t0, t1, hit):
        v0 = (o + t0[..., None] * d) @ a + b
        v1 = (o + t1[..., None] * d) @ a + b
        return v0, v1, hit

    return at


@pytest.mark.parametrize("mode", ["mip", "minip", "average"])
@pytest.mark.parametrize("sample_distance", [None, 1.7])
def test_projection_modes_on_a_ramp(gl, renderer, mode, sample_distance):
    vol = ramp()
    tfn = ramp_tf(vol)
    sc = scene(
        camera=CAM, transfer_function=tfn, mode=mode, sample_distance=sample_distance, background=BG.tolist()
    )
    img = render(gl, renderer, vol, sc)
    at = endpoint_values(vol, sc)

    def expected(t0, t1, hit):
        v0, v1, hit = at(t0, t1, hit)
        m = {"mip": np.maximum, "minip": np.minimum}.get(mode, lambda x, y: 0.5 * (x + y))(v0, v1)
        out = mapped(tfn, m)
        return np.where(
            hit[..., None],
            out,
            np.concatenate([np.broadcast_to(BG, m.shape + (3,)), np.zeros(m.shape + (1,))], axis=-1),
        )

    lo, hi = envelope(expected, vol, *pixel_rays(sc))
    assert_within(img, lo, hi, 1e-4, mode)
    assert (img[..., 3] > 0).sum() > 100


def test_nearest_is_floor_x_plus_half_and_linear_is_exact(gl, renderer):
    vol = ramp(a=np.array([1.0, 0.0, 0.0]), b=0.0)  # v = i
    tfn = {"color": [[0, 0, 0, 0], [15, 1, 1, 1]], "opacity": [[0, 1.0]]}
    cam = {
        "position": [7.5, 7.5, 30],
        "target": [7.5, 7.5, 0],
        "up": [0, 1, 0],
        "projection": "orthographic",
        "ortho_height": 2.8,
    }  # x = 7.5 +- 7 across the 40 columns
    x = pixel_rays(scene(camera=cam, transfer_function=tfn, width=40, height=8))[0][..., 0]
    safe = np.abs((x % 1.0) - 0.5) > 0.01  # stay off the half-way points where nearest switches
    for interp, want in [("linear", x), ("nearest", np.floor(x + 0.5))]:
        sc = scene(camera=cam, transfer_function=tfn, mode="mip", interpolation=interp, width=40, height=8)
        img = render(gl, renderer, vol, sc)
        np.testing.assert_allclose(img[..., 0][safe], (want / 15)[safe], atol=1e-5, err_msg=interp)
    assert len(np.unique(np.floor(x + 0.5))) > 8


def test_tf_step_is_honoured(gl, renderer):
    vol = ramp(a=np.array([1.0, 0.0, 0.0]), b=0.0)  # v = i
    tfn = {"color": [[0, 1, 1, 1]], "opacity": [[7, 0.2], [7, 0.8]]}
    cam = {
        "position": [7.5, 7.5, 30],
        "target": [7.5, 7.5, 0],
        "up": [0, 1, 0],
        "projection": "orthographic",
        "ortho_height": 1.2,
    }  # x = 7.5 +- 6
    sc = scene(camera=cam, transfer_function=tfn, mode="mip", width=20, height=2)
    x = pixel_rays(sc)[0][..., 0]
    img = render(gl, renderer, vol, sc)
    far = np.abs(x - 7.0) > 0.01  # the table turns the step into a ramp of width 7/4093 (transfer.py)
    np.testing.assert_allclose(img[..., 3][far], np.where(x < 7, 0.2, 0.8)[far], atol=1e-5)


@pytest.mark.parametrize("shaded", [False, True])
def test_isosurface_plane_of_a_linear_field(gl, renderer, shaded):
    vol = ramp()
    iso = 13.0  # cuts the domain: some rays enter above it (hit at entry), some cross it, some miss it
    tfn = ramp_tf(vol)
    shading = {"ambient": 0.15, "diffuse": 0.6, "specular": 0.5, "shininess": 8} if shaded else None
    sc = scene(
        camera=CAM_LOW,
        transfer_function=tfn,
        mode="isosurface",
        iso_value=iso,
        shading=shading,
        background=BG.tolist(),
    )
    img = render(gl, renderer, vol, sc)
    c = evaluate(tfn["color"], tfn["opacity"], [iso])[0, :3]
    if shaded:
        fwd = np.array(CAM_LOW["target"]) - CAM_LOW["position"]
        nl = abs(np.dot(-A / np.linalg.norm(A), -fwd / np.linalg.norm(fwd)))  # identity geometry
        c = np.minimum(c * (0.15 + 0.6 * nl) + 0.5 * nl**8, 1.0)
    at = endpoint_values(vol, sc)
    outs = []
    for grow in (-2e-3, 0.0, 2e-3):
        for diso in (-1e-4, 1e-4):
            v0, v1, hit = at(*chord(vol, *pixel_rays(sc), grow))
            h = hit & (np.maximum(v0, v1) >= iso + diso)
            outs.append(np.where(h[..., None], np.append(c, 1.0), np.append(BG, 0.0)))
    assert_within(img, np.minimum.reduce(outs), np.maximum.reduce(outs), 1e-4, "iso")
    entered_above = (img[..., 3] == 1) & (at(*chord(vol, *pixel_rays(sc)))[0] > iso + 0.1)
    crossed = (img[..., 3] == 1) & (at(*chord(vol, *pixel_rays(sc)))[0] < iso - 0.1)
    assert entered_above.sum() > 20 and crossed.sum() > 20 and (img[..., 3] == 0).sum() > 20


def test_isosurface_refinement_leaves_no_terraces(gl, renderer):
    """v = i + q j k (multilinear, so the trilinear reconstruction is the field itself and its gradient
    (1, q k, q j) is exact), oblique rays: the shaded colour depends on where along the ray the hit is,
    so a hit placed at a sample (a terrace) shows. Expected: the first crossing, found here by dense search
    + bisection in float64, and the contract's shading with that gradient."""
    q, iso = 0.06, 9.0
    k, j, i = np.mgrid[0:N, 0:N, 0:N].astype(np.float64)
    vol = volume((i + q * j * k).astype(np.float32))
    tfn = {"color": [[0, 0.8, 0.6, 0.4]], "opacity": [[0, 1.0]]}
    shading = {"ambient": 0.1, "diffuse": 0.8, "specular": 0.3, "shininess": 4}
    fwd = np.array([1.0, 0.35, 0.15])
    eye = np.array([-15.0, 3.5, 4.5])
    cam = {
        "position": eye.tolist(),
        "target": (eye + fwd).tolist(),
        "up": [0, 0, 1],
        "projection": "orthographic",
        "ortho_height": 8.0,
    }
    sc = scene(
        camera=cam,
        transfer_function=tfn,
        mode="isosurface",
        iso_value=iso,
        shading=shading,
        sample_distance=1.0,
        width=24,
        height=24,
    )
    img = render(gl, renderer, vol, sc)

    o, d = to_index(vol, *pixel_rays(sc))
    t0, t1, hit = chord(vol, *pixel_rays(sc))

    def f(t):
        p = o + t[..., None] * d
        return p[..., 0] + q * p[..., 1] * p[..., 2] - iso

    ts = t0[..., None] + np.linspace(0, 1, 4001) * (t1 - t0)[..., None]
    fs = f(np.moveaxis(ts, -1, 0))
    first = np.argmax(fs >= 0, axis=0)
    crossing = hit & (fs >= 0).any(axis=0) & (first > 0)
    ta = np.take_along_axis(ts, np.maximum(first - 1, 0)[..., None], -1)[..., 0]
    tb = np.take_along_axis(ts, first[..., None], -1)[..., 0]
    for _ in range(60):
        tm = 0.5 * (ta + tb)
        up = f(tm) >= 0
        ta, tb = np.where(up, ta, tm), np.where(up, tm, tb)
    p = o + tb[..., None] * d
    g = np.stack([np.ones_like(p[..., 1]), q * p[..., 2], q * p[..., 1]], -1)
    ln = np.abs(g @ (-fwd / np.linalg.norm(fwd))) / np.linalg.norm(g, axis=-1)
    want = np.minimum(np.array([0.8, 0.6, 0.4]) * (0.1 + 0.8 * ln)[..., None] + 0.3 * ln[..., None] ** 4, 1)
    inner = crossing & (tb - t0 > 0.05)
    assert inner.sum() > 200
    assert np.all(img[..., 3][inner] == 1.0)
    err = np.abs(img[..., :3][inner] - want[inner]).max()
    # the colour changes by ~0.01-0.02 per voxel along the ray; a hit left at a sample (1.0 apart) is off
    # by up to that; refined hits agree to float32 precision
    assert err < 2e-4, err


@pytest.mark.parametrize("spp", [2, 5, 16])
def test_samples_per_pixel_is_the_mean_of_the_documented_pattern(gl, renderer, spp):
    from server.core.camera import subpixel_offsets
    from tests.gl.test_composite import composite_expected, constant, tf

    vol = constant()
    cam = {
        "position": [7.5, 7.5, 30],
        "target": [7.5, 7.5, 0],
        "up": [0, 1, 0],
        "projection": "orthographic",
        "ortho_height": 21.0,
    }  # pixel = 1.3125 voxels: the box edges cut through pixels
    sc = scene(
        camera=cam,
        transfer_function=tf(0.3),
        samples_per_pixel=spp,
        width=16,
        height=16,
        background=BG.tolist(),
    )
    img = render(gl, renderer, vol, sc)
    fn = composite_expected(0.3, 1.0, "emission_absorption", bg=BG)
    lo = hi = 0.0
    for off in subpixel_offsets(spp):
        a, b = envelope(fn, vol, *pixel_rays(sc, off))
        lo, hi = lo + a / spp, hi + b / spp
    assert_within(img, lo, hi, 1e-4, f"spp={spp}")
    partial = (img[..., 3] > 0.01) & (img[..., 3] < (1 - 0.7**15) - 0.01)
    assert partial.sum() >= 4  # pixels on the edges are partly covered


def test_oblique_direction_and_anisotropic_spacing(gl, renderer):
    from tests.gl.test_composite import composite_expected, tf

    ax = np.array([1.0, 2.0, 3.0]) / np.sqrt(14)
    th = np.radians(35)
    K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    D = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    spacing, origin = (0.7, 1.3, 2.0), (-5.0, 3.0, 10.0)
    shape = (10, 14, 18)  # (nz, ny, nx)
    centre = np.array(origin) + D @ (np.array(spacing) * (np.array(shape[::-1]) - 1) / 2)
    cam = {
        "position": (centre + [30, -22, 18]).tolist(),
        "target": centre.tolist(),
        "up": [0, 0, 1],
        "fov_deg": 50,
    }

    # homogeneous material: the chord is measured in WORLD units through the rotated, stretched box
    vol = volume(np.full(shape, 3.0, np.float32), spacing, origin, D)
    sc = scene(camera=cam, transfer_function=tf(0.15, unit=2.0), background=BG.tolist())
    lo, hi = envelope(composite_expected(0.15, 2.0, "emission_absorption", bg=BG), vol, *pixel_rays(sc))
    assert_within(render(gl, renderer, vol, sc), lo, hi, 1e-4, "oblique composite")

    # an isosurface of a WORLD-linear field, shaded: tests the index -> world gradient transform
    a_world = np.array([0.2, -0.7, 0.4])
    k, j, i = np.mgrid[0 : shape[0], 0 : shape[1], 0 : shape[2]].astype(np.float64)
    pts = vol.geometry.index_to_world(np.stack([i, j, k], -1))
    field = volume((pts @ a_world).astype(np.float32), spacing, origin, D)
    iso = float(centre @ a_world)
    tfn = {"color": [[iso - 1, 0, 0, 0], [iso + 1, 1, 0.8, 0.6]], "opacity": [[0, 1]]}
    shading = {"ambient": 0.2, "diffuse": 0.7, "specular": 0.2, "shininess": 20}
    sc = scene(camera=cam, transfer_function=tfn, mode="isosurface", iso_value=iso, shading=shading)
    img = render(gl, renderer, field, sc)
    fwd = centre - np.array(cam["position"])
    nl = abs(np.dot(-a_world / np.linalg.norm(a_world), -fwd / np.linalg.norm(fwd)))
    want = np.minimum(np.array([0.5, 0.4, 0.3]) * (0.2 + 0.7 * nl) + 0.2 * nl**20, 1.0)
    hit = img[..., 3] == 1.0
    assert hit.sum() > 50
    np.testing.assert_allclose(img[hit][:, :3], np.broadcast_to(want, (hit.sum(), 3)), atol=1e-4)


def test_same_scene_same_pixels(gl, renderer):
    vol = ramp()
    sc = scene(camera=CAM, transfer_function=ramp_tf(vol), shading={}, samples_per_pixel=3)
    a, b = render(gl, renderer, vol, sc), render(gl, renderer, vol, sc)
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_extremum_between_samples_is_found(gl, renderer, mode):
    # v = 10 -+ |i - 7|: the trilinear field peaks at the vertex i = 7, which samples 1.7 apart from the
    # entry (0, 1.7, ..., 6.8, 8.5) miss by 0.2 in value; the golden-section refinement (d/400) finds it
    i = np.mgrid[0:N, 0:N, 0:N][2].astype(np.float64)
    sign = -1.0 if mode == "mip" else 1.0
    vol = volume((10 + sign * np.abs(i - 7)).astype(np.float32))
    lo, hi = vol.value_range
    tfn = {"color": [[lo, 0, 0, 0], [hi, 1, 1, 1]], "opacity": [[0, 1.0]]}
    cam = {
        "position": [-5, 7.3, 7.6],
        "target": [0, 7.3, 7.6],
        "up": [0, 0, 1],
        "projection": "orthographic",
        "ortho_height": 4.0,
    }
    sc = scene(camera=cam, transfer_function=tfn, mode=mode, sample_distance=1.7, width=4, height=4)
    img = render(gl, renderer, vol, sc)
    want = (10 - lo) / (hi - lo)
    np.testing.assert_allclose(img[..., 0], want, atol=2 * 1.7 * 0.618**14 / (hi - lo) + 1e-5)
