"""Hard cases for the GL renderer, each checked against the float64 reference renderer or a closed form.

Tolerances follow tests/gl/test_vs_reference.py (its docstring says why); where a case needs another,
the test says why. A case that fails here is a GL renderer bug to fix, not a tolerance to widen.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.core.reference import render_reference
from tests.gl.helpers import render, scene, volume
from tests.gl.test_vs_reference import BG, TF, blob, compare, compare_iso, multilinear

C = [0.9, 0.5, 0.2]


def constant_tf(alpha, color=C):
    return {"color": [[0, *color]], "opacity": [[0, alpha]]}


def test_rays_parallel_to_an_axis_in_faces_and_along_edges_exact_positions(gl, renderer):
    # 4x4 orthographic pixels 2 world units apart, all positions exact in float32: rays at y, z in
    # {0, 2, 4, 6} through the box [0, 4]^3, so rays at 0 and 4 lie IN a face (both: along an edge). The
    # contract's domain is the closed box: those rays integrate the full chord L = 4 like the inner ones.
    vol = volume(np.full((5, 5, 5), 100.0, np.float32))
    sc = scene(width=4, height=4, transfer_function=constant_tf(0.2), background=BG, sample_distance=0.25,
               camera={"position": [-3, 3, 3], "target": [0, 3, 3], "up": [0, 0, 1],
                       "projection": "orthographic", "ortho_height": 8.0})
    img = render(gl, renderer, vol, sc)
    t = 0.8**4
    want_in = np.array([*(np.array(C) * (1 - t) + t * np.array(BG)), 1 - t])
    # forward +x, right = x X z = -y, true_up = +z; col 0 -> y = 3 + 3 = 6, row 0 -> z = 6
    ys = 3 - 4 * ((np.arange(4) + 0.5) / 2 - 1)
    zs = 3 + 4 * (1 - (np.arange(4) + 0.5) / 2)
    for row, z in enumerate(zs):
        for col, y in enumerate(ys):
            inside = 0 <= y <= 4 and 0 <= z <= 4
            want = want_in if inside else np.array([*BG, 0.0])
            np.testing.assert_allclose(img[row, col], want, atol=2e-6, err_msg=f"ray y={y} z={z}")
    np.testing.assert_allclose(img, render_reference(vol.data, vol.geometry, sc), atol=2e-6)


def test_rays_in_faces_when_pixel_positions_round(gl, renderer):
    # Pixel centres (2(col + .5)/9 - 1) * 4.5 are the integers -4..4 in exact arithmetic, but in float32
    # they round towards 0 (e.g. 0.99999994). With the image centre outside the box (y = z = -1), the rays
    # meant to lie in the faces y = 0 and z = 0 (offset +1) land ~6e-8 voxel OUTSIDE them. The contract's
    # rays lie exactly in the faces (closed box): the reference allows 1e-9 voxel of slack on an axis the
    # ray is parallel to; a float32 renderer needs ~1e-5.
    vol = volume(np.full((5, 5, 5), 100.0, np.float32))
    sc = scene(width=9, height=9, transfer_function=constant_tf(0.2), background=BG, sample_distance=0.25,
               camera={"position": [-3, -1, -1], "target": [0, -1, -1], "up": [0, 0, 1],
                       "projection": "orthographic", "ortho_height": 9.0})
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc)
    assert (ref[..., 3] > 0).sum() == 16  # y, z in {0, 1, 2, 3}
    bad = np.argwhere(np.abs(img - ref).max(axis=-1) > 2e-6)
    assert not len(bad), f"pixels (row, col) {bad.tolist()} differ: rays in a face are missed"


def test_rays_in_a_face_of_a_rotated_volume(gl, renderer):
    # The same face rays through a volume whose direction matrix turns it 30 degrees about z. In index
    # space the rays' j component is ~1e-17 in float64 but ~1e-8 after a float32 matrix product, and
    # their j coordinate ~1e-7 off the face: a slab test that treats that as a real crossing cuts the
    # chord at t = -o/d, anywhere along the ray.
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    d = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    vol = volume(np.full((5, 5, 5), 100.0, np.float32), direction=d)
    fwd = d[:, 0]
    centre = d @ np.array([-3.0, -1.0, -1.0])  # index (-3, -1, -1): outside, in line with j = k = -1
    sc = scene(width=9, height=9, transfer_function=constant_tf(0.2), background=BG, sample_distance=0.25,
               camera={"position": centre.tolist(), "target": (centre + fwd).tolist(), "up": [0, 0, 1],
                       "projection": "orthographic", "ortho_height": 9.0})
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc)
    assert (ref[..., 3] > 0).sum() == 16
    bad = np.argwhere(np.abs(img - ref).max(axis=-1) > 2e-5)
    assert not len(bad), (f"pixels (row, col) {bad.tolist()} differ, e.g. GL {img[tuple(bad[0])]} vs "
                          f"reference {ref[tuple(bad[0])]}" if len(bad) else "")


@pytest.mark.parametrize("where", ["on_face", "inside"])
def test_camera_on_a_face_and_inside_the_volume(gl, renderer, where):
    vol = volume(blob(), spacing=(1.0, 1.5, 0.8))
    pos = [0.0, 14.0, 7.0] if where == "on_face" else [8.0, 15.0, 6.0]
    sc = scene(width=20, height=16, transfer_function=TF, background=BG, sample_distance=0.1,
               camera={"position": pos, "target": [19, 12, 8], "up": [0, 0, 1], "fov_deg": 90})
    img, _ = compare(gl, renderer, vol, sc, 5e-4, what=where)
    assert img[..., 3].min() > 0  # every ray starts inside


@pytest.mark.parametrize("fov", [1e-3, 179.0])
def test_extreme_fields_of_view(gl, renderer, fov):
    vol = volume(blob(), spacing=(1.0, 1.5, 0.8))
    pos = [60, 50, 40] if fov < 1 else [4.0, 10.0, 2.0]  # 179 degrees: from inside, or it sees nothing
    sc = scene(width=16, height=12, transfer_function=TF, background=BG, sample_distance=0.1,
               camera={"position": pos, "target": [9.5, 14.25, 7.6], "up": [0, 0, 1], "fov_deg": fov})
    img, _ = compare(gl, renderer, vol, sc, 5e-4, what=f"fov {fov}")
    assert img[..., 3].max() > 0.1


@pytest.mark.parametrize("size", [(1, 1), (1, 7), (7, 1)])
def test_one_pixel_images(gl, renderer, size):
    w, h = size
    vol = volume(blob(), spacing=(1.0, 1.5, 0.8))
    sc = scene(width=w, height=h, transfer_function=TF, background=BG, sample_distance=0.1,
               camera={"position": [60, 50, 40], "target": [9.5, 14.25, 7.6], "up": [0, 0, 1],
                       "fov_deg": 10}, samples_per_pixel=4)
    img, _ = compare(gl, renderer, vol, sc, 5e-4, what=str(size))
    assert img[..., 3].max() > 0.1


def test_strongly_anisotropic_spacing(gl, renderer):
    # 0.2 x 0.2 x 5 mm: 20 x 20 x 8 samples span 3.8 x 3.8 x 35 mm
    data = blob()[::3][:8]  # nz = 7 -> pad to 8 below
    data = np.concatenate([data, data[-1:]], axis=0)
    vol = volume(data, spacing=(0.2, 0.2, 5.0))
    sc = scene(width=20, height=24, transfer_function={**TF, "unit_distance": 0.2}, background=BG,
               sample_distance=0.05, camera={"position": [14, 9, 30], "target": [1.9, 1.9, 17.5],
                                             "up": [0, 0, 1], "fov_deg": 60})
    img, _ = compare(gl, renderer, vol, sc, 5e-4, what="composite")
    assert img[..., 3].max() > 0.3
    ml = volume(multilinear(8)[:, :, :], spacing=(0.2, 0.2, 5.0))
    sc = scene(width=20, height=24, background=BG, sample_distance=0.05, mode="isosurface", iso_value=230.0,
               shading={}, transfer_function={"color": [[0, 1, 1, 1]], "opacity": [[0, 1]]},
               camera={"position": [6, -4, 30], "target": [0.7, 0.7, 17.5], "up": [0, 0, 1], "fov_deg": 60})
    compare_iso(gl, renderer, ml, sc)


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


@pytest.mark.parametrize("kind", ["oblique", "flipped"])
def test_oblique_and_flipped_direction_matrices(gl, renderer, kind):
    flip = np.diag([1.0, -1.0, -1.0]) @ _rotation([0, 0, 1], 0.3)
    d = _rotation([1, 2, 3], 0.9) if kind == "oblique" else flip
    origin = (10.0, -4.0, 3.0)
    centre = np.asarray(origin) + d @ (np.array([19, 19, 19]) * np.array([1.0, 1.25, 0.9]) / 2)
    cam = {"position": (centre + [45, -30, 35]).tolist(), "target": centre.tolist(), "up": [0, 0, 1],
           "fov_deg": 35}
    vol = volume(blob(), spacing=(1.0, 1.25, 0.9), origin=origin, direction=d)
    sc = scene(width=20, height=16, transfer_function=TF, background=BG, sample_distance=0.1, camera=cam)
    compare(gl, renderer, vol, sc, 5e-4, what=kind)
    ml = volume(multilinear(), spacing=(1.0, 1.25, 0.9), origin=origin, direction=d)
    sc = scene(width=20, height=16, background=BG, sample_distance=0.1, camera=cam, mode="isosurface",
               iso_value=900.0, shading={"specular": 0.6, "shininess": 10},
               transfer_function={"color": [[0, 1, 0.7, 0.4]], "opacity": [[0, 1]]})
    compare_iso(gl, renderer, ml, sc)


def test_opacity_one_is_opaque_at_once(gl, renderer):
    vol = volume(np.full((6, 6, 6), 7.0, np.float32))
    for model, want in (("emission_absorption", C), ("emission", [1, 1, 1]), ("absorption", [0, 0, 0])):
        sc = scene(width=6, height=5, transfer_function=constant_tf(1.0), background=BG, sample_distance=0.3,
                   volume_model=model, camera={"position": [2.5, 2.5, -1], "target": [2.5, 2.5, 2.5],
                                               "up": [0, 1, 0], "fov_deg": 30})
        img = render(gl, renderer, vol, sc)
        np.testing.assert_allclose(img[..., :3], np.broadcast_to(want, img[..., :3].shape), atol=1e-6,
                                   err_msg=model)
        assert np.all(img[..., 3] == 1.0), model
    # an opaque core inside a translucent blob. At the opaque boundary both are first order in d: the GL
    # takes the colour of the first sample past the crossing, the reference the midpoint of its segment;
    # |dc/dv| (2e-3 per unit) * |dv/ds| (~150 per voxel) * d (0.1) = 3e-2
    tf = {"color": TF["color"], "opacity": [[0, 0], [300, 0.05], [700, 0.3], [700, 1.0]]}
    sc = scene(width=20, height=16, transfer_function=tf, background=BG, sample_distance=0.1,
               camera={"position": [60, 50, 40], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 25})
    compare(gl, renderer, volume(blob()), sc, 3e-2, what="opaque core")


@pytest.mark.parametrize("mode", ["composite", "mip", "minip", "average"])
def test_all_zero_opacity_gives_the_background_exactly(gl, renderer, mode):
    vol = volume(blob())
    tf = {"color": [[0, 1, 0, 0], [1000, 0, 1, 1]], "opacity": [[0, 0], [1000, 0]]}
    for bg, model in (([0.25, 0.5, 0.75], "emission_absorption"), ([0.1, 0.2, 0.3], "emission"),
                      ([0.3, 0.7, 0.9], "absorption")):
        sc = scene(width=12, height=10, transfer_function=tf, background=bg, sample_distance=0.2, mode=mode,
                   volume_model=model, shading={} if mode == "composite" else None,
                   camera={"position": [40, 30, 25], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1]})
        img = render(gl, renderer, vol, sc)
        assert np.all(img[..., :3] == np.float32(bg)), (mode, model)
        assert np.all(img[..., 3] == 0.0)


def test_steps_in_the_transfer_function(gl, renderer):
    # colour and opacity jump at v = 500 inside a smooth blob: the integrand is discontinuous there, so
    # both schemes are first order in d; the segment straddling the jump is off by up to
    # (d/2) * jump of (c sigma) = 0.05 * 0.22 = 1.1e-2
    tf = {"color": [[0, 0, 0, 1], [500, 0, 0, 1], [500, 1, 0.6, 0], [1000, 1, 1, 1]],
          "opacity": [[0, 0], [500, 0.02], [500, 0.2], [1000, 0.3]]}
    sc = scene(width=20, height=16, transfer_function=tf, background=BG, sample_distance=0.1,
               camera={"position": [60, 50, 40], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 25})
    compare(gl, renderer, volume(blob()), sc, 1.5e-2, what="TF step")


def test_tf_step_at_the_exact_data_maximum_takes_the_last_point(gl, renderer):
    # uint16 data whose max is exactly 500; the colour steps at 500, so MIP shows the LAST point's colour.
    # Allowed: 1e-3 of the jump (float32 texture-coordinate rounding blends neighbouring table entries).
    rng = np.random.default_rng(5)
    data = rng.integers(0, 400, (8, 8, 8)).astype(np.uint16)
    data[3:5, 3:5, 3:5] = 500
    tf = {"color": [[0, 0, 0, 0], [500, 0, 0, 1], [500, 1, 0, 0]], "opacity": [[0, 1]]}
    sc = scene(width=5, height=5, transfer_function=tf, background=BG, sample_distance=0.1, mode="mip",
               camera={"position": [3.5, 3.5, -30], "target": [3.5, 3.5, 3.5], "up": [0, 1, 0], "fov_deg": 1})
    img = render(gl, renderer, volume(data), sc)
    np.testing.assert_allclose(img[2, 2], [1, 0, 0, 1], atol=1e-3)


def test_values_near_the_float32_limits(gl, renderer):
    big = 3.0e38
    data = (blob() / 1000 * 2 - 1) * big  # -3e38 .. ~3e38
    vol = volume(data.astype(np.float32))
    cam = {"position": [60, 50, 40], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 25}
    tf = {"color": [[-big, 0, 0, 1], [big, 1, 1, 0]], "opacity": [[-big, 0], [big, 0.2]]}
    for extra, tol in (({}, 5e-4), ({"mode": "mip"}, 2e-3)):
        sc = scene(width=16, height=12, transfer_function=tf, background=BG, sample_distance=0.1, camera=cam,
                   **extra)
        img, _ = compare(gl, renderer, vol, sc, tol, what=str(extra))
        assert img[..., 3].max() > 0.05
    sc = scene(width=16, height=12, transfer_function=tf, background=BG, sample_distance=0.1, camera=cam,
               mode="isosurface", iso_value=-0.6 * big, shading={})  # the blob's 200 level
    compare_iso(gl, renderer, vol, sc)


@pytest.mark.parametrize("dtype", ["int16", "uint16"])
def test_int16_negative_and_full_range_uint16(gl, renderer, dtype):
    info = np.iinfo(dtype)
    b = blob().astype(np.float64) / 1000
    data = np.round(info.min + b * (info.max - info.min)).astype(dtype)
    data[0, 0, 0], data[-1, -1, -1] = info.min, info.max  # the extremes of the type are present
    vol = volume(data)
    lo, hi = float(info.min), float(info.max)
    tf = {"color": [[lo, 0, 0, 1], [hi, 1, 1, 0]], "opacity": [[lo, 0], [lo + 0.3 * (hi - lo), 0.01],
                                                              [hi, 0.3]]}
    cam = {"position": [60, 50, 40], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 25}
    for extra, tol in (({}, 5e-4), ({"mode": "mip"}, 2e-3), ({"mode": "minip"}, 2e-3)):
        sc = scene(width=16, height=12, transfer_function=tf, background=BG, sample_distance=0.1, camera=cam,
                   **extra)
        compare(gl, renderer, vol, sc, tol, what=f"{dtype} {extra}")
    # the most negative / largest value survives upload: a 1x1 minip / mip right through that corner sample
    for mode, corner, value in (("minip", [0, 0, 0], lo), ("mip", [19, 19, 19], hi)):
        sc = scene(width=1, height=1, transfer_function=tf, background=BG, sample_distance=0.01, mode=mode,
                   camera={"position": [corner[0] - 1 if corner[0] == 0 else corner[0] + 1, *corner[1:]],
                           "target": corner, "up": [0, 0, 1], "projection": "orthographic",
                           "ortho_height": 1})
        img = render(gl, renderer, vol, sc)
        a = 0.0 if value == lo else 0.3
        c = np.array([0, 0, 1] if value == lo else [1, 1, 0])
        want = np.array([*(a * c + (1 - a) * np.array(BG)), a])
        np.testing.assert_allclose(img[0, 0], want, atol=1e-6, err_msg=mode)


def test_isosurface_hits_on_a_face_of_the_box(gl, renderer):
    # the multilinear field is >= 48 everywhere (its minimum, at i = 0, j = k = 19): with iso 40 every ray
    # that enters hits at its entry point, on a face, shaded with the one-sided gradient there
    vol = volume(multilinear(), spacing=(1.0, 1.25, 0.9))
    assert vol.data.min() == 48
    for shading in (None, {"ambient": 0.1, "diffuse": 0.8, "specular": 0.5, "shininess": 30}):
        sc = scene(width=20, height=16, background=BG, sample_distance=0.1, mode="isosurface",
                   iso_value=40.0,
                   shading=shading, transfer_function={"color": [[0, 0.2, 0.4, 0.8], [2000, 1, 1, 1]],
                                                       "opacity": [[0, 1]]},
                   camera={"position": [50, -30, 40], "target": [9.5, 11.9, 8.6], "up": [0, 0, 1],
                           "fov_deg": 40})
        compare_iso(gl, renderer, vol, sc, tol=1e-4)


def test_thousands_of_tiny_alpha_samples_stay_accurate_in_float32(gl, renderer):
    # ~20000 segments of optical depth 5e-6 each (alpha 1e-4 per unit length): float32 accumulation
    # must stay within 1e-4 of 1 - exp(-0.1) and of C = c (1 - T) + T bg
    n = 1000
    vol = volume(np.full((2, 2, n), 3.0, np.float32))
    sc = scene(width=1, height=1, transfer_function=constant_tf(1e-4), background=BG, sample_distance=0.05,
               camera={"position": [-10, 0.5, 0.5], "target": [0, 0.5, 0.5], "up": [0, 0, 1],
                       "projection": "orthographic", "ortho_height": 0.5})
    img = render(gl, renderer, vol, sc)[0, 0]
    tau = -math.log1p(-1e-4) * (n - 1)
    t = math.exp(-tau)
    want = np.array([*(np.array(C) * (1 - t) + t * np.array(BG)), 1 - t])
    np.testing.assert_allclose(img, want, atol=1e-4)
    np.testing.assert_allclose(img, render_reference(vol.data, vol.geometry, sc, step=1.0)[0, 0], atol=1e-4)
