"""The reference renderer against scenes whose pixels are known in closed form (no GL).

Expected values are derived here by hand from docs/api.md (chord lengths from the ray's
parameters, integrals in closed form), not by calling the code under test another way.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.api.schemas import Scene as SceneBody
from server.core.reference import render_reference
from server.core.reference_rays import subpixel_offsets
from server.core.reference_tf import PiecewiseLinear
from server.core.scene import Scene
from server.volumes.model import Geometry

BG = (0.2, 0.3, 0.4)


def scene(**kw) -> Scene:
    base = {
        "width": 1, "height": 1,
        "camera": {"position": [0, 0, -10], "target": [0, 0, 0], "up": [0, 1, 0]},
        "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.1]]},
        "background": BG,
    }
    base.update(kw)
    return SceneBody.model_validate(base).to_core()


def ramp_x(n=11, shape=(11, 11), offset=0.0, dtype=np.float64) -> np.ndarray:
    """v = i + offset on an (nz, ny, nx) = (shape[0], shape[1], n) grid."""
    i = np.arange(n, dtype=np.float64)
    return np.broadcast_to(i + offset, shape + (n,)).astype(dtype)


# The oblique ray used by several tests: from (-10, 2, 3) along (1, 0.3, 0.2) through the box [0, 10]^3
# (unit spacing, 11^3 samples). It meets x = 0 at t' = 10, point (0, 5, 5), and x = 10 at t' = 20, point
# (10, 8, 7), both inside the y and z ranges, so the chord runs from x = 0 to x = 10: L = 10 |(1, .3, .2)|.
OBL_POS = np.array([-10.0, 2.0, 3.0])
OBL_DIR = np.array([1.0, 0.3, 0.2])
OBL_L = 10.0 * float(np.linalg.norm(OBL_DIR))


def oblique_camera(projection="perspective"):
    cam = {"position": OBL_POS.tolist(), "target": (OBL_POS + OBL_DIR).tolist(), "up": [0, 0, 1],
           "projection": projection}
    if projection == "orthographic":
        cam["ortho_height"] = 1.0
    return cam


def test_constant_volume_oblique_perspective_ray_matches_beer_lambert():
    data = np.ones((11, 11, 11), np.float32)
    alpha, c = 0.3, (0.9, 0.5, 0.1)
    sc = scene(camera=oblique_camera(), transfer_function={
        "color": [[0, *c]], "opacity": [[0, alpha]], "unit_distance": 2.0})
    sigma = -math.log(1 - alpha) / 2.0
    t = math.exp(-sigma * OBL_L)
    want = np.array(c) * (1 - t) + t * np.array(BG)
    for step in (0.37, 1.0, 3.0):  # midpoint compositing is exact for homogeneous material at any step
        img = render_reference(data, Geometry(), sc, step=step)
        np.testing.assert_allclose(img[0, 0, :3], want, rtol=0, atol=1e-12)
        assert img[0, 0, 3] == pytest.approx(1 - t, abs=1e-12)


def test_pixel_rays_follow_the_contract_formula_and_miss_gives_background_alpha_0():
    # Orthographic 3x2 image of the face z = 0 from below: pixel (row, col) sees world point
    # position + (h/2)(x right + y up) with x = (2(col + .5)/3 - 1) * 3/2, y = 1 - 2(row + .5)/2.
    data = np.ones((5, 5, 5), np.float32)
    sc = scene(width=3, height=2, camera={"position": [1, 1, -5], "target": [1, 1, 0], "up": [0, 1, 0],
                                          "projection": "orthographic", "ortho_height": 10.0})
    img = render_reference(data, Geometry(), sc, step=0.5)
    # forward = +z, right = forward x up = z x y = -x, true_up = +y
    seen = set()
    for row in range(2):
        for col in range(3):
            x = (2 * (col + 0.5) / 3 - 1) * 1.5
            y = 1 - 2 * (row + 0.5) / 2
            px, py = 1 - 5 * x, 1 + 5 * y  # world x, y of the ray
            inside = 0 <= px <= 4 and 0 <= py <= 4
            seen.add(inside)
            if inside:
                t = math.exp(4 * math.log(0.9))
                assert img[row, col, 3] == pytest.approx(1 - t, abs=1e-12)
            else:
                assert img[row, col].tolist() == [*BG, 0.0]
    assert seen == {True, False}


def test_camera_inside_integrates_from_the_eye_and_face_rays_count():
    data = np.ones((11, 11, 11), np.float32)
    sigma = -math.log(0.9)
    # eye at (5, 5, 2) looking +z: chord 8
    sc = scene(camera={"position": [5, 5, 2], "target": [5, 5, 9], "up": [0, 1, 0]})
    img = render_reference(data, Geometry(), sc, step=0.3)
    assert img[0, 0, 3] == pytest.approx(1 - math.exp(-8 * sigma), abs=1e-12)
    # a ray lying in the face y = 0 (closed box: inside), and one along the edge y = 0, z = 0
    for pos, tgt in (([-3, 0, 4], [0, 0, 4]), ([-3, 0, 0], [0, 0, 0])):
        sc = scene(camera={"position": pos, "target": tgt, "up": [0, 1, 1]})
        img = render_reference(data, Geometry(), sc, step=0.3)
        assert img[0, 0, 3] == pytest.approx(1 - math.exp(-10 * sigma), abs=1e-12)


@pytest.mark.parametrize("model", ["emission", "absorption"])
def test_emission_only_and_absorption_only(model):
    data = np.ones((11, 11, 11), np.float32)
    c, alpha = np.array([0.02, 0.05, 0.1]), 0.1
    sc = scene(camera=oblique_camera(), volume_model=model,
               transfer_function={"color": [[0, *c]], "opacity": [[0, alpha]]})
    img = render_reference(data, Geometry(), sc, step=0.5)[0, 0]
    tau = -math.log(1 - alpha) * OBL_L
    want = np.minimum(np.array(BG) + c * tau, 1) if model == "emission" else math.exp(-tau) * np.array(BG)
    np.testing.assert_allclose(img[:3], want, atol=1e-12)
    assert img[3] == pytest.approx(1 - math.exp(-tau), abs=1e-12)


def test_linear_ramp_mip_minip_average():
    data = ramp_x()  # v = world x; the oblique chord runs from v = 0 to v = 10
    tf = {"color": [[0, 0, 0, 0], [10, 1, 0.5, 0.25]], "opacity": [[0, 0], [10, 1]]}
    for mode, m in (("mip", 10.0), ("minip", 0.0), ("average", 5.0)):
        sc = scene(camera=oblique_camera(), mode=mode, transfer_function=tf)
        img = render_reference(data, Geometry(), sc, step=0.7)[0, 0]
        a = m / 10
        want = a * np.array([1, 0.5, 0.25]) * a + (1 - a) * np.array(BG)
        np.testing.assert_allclose(img[:3], want, atol=1e-12, err_msg=mode)
        assert img[3] == pytest.approx(a, abs=1e-12)


def test_mip_finds_an_interior_maximum_between_samples():
    # v = i * j is reproduced exactly by trilinear interpolation. The ray x = 2 + t, y = 8 - t (z = 3) has
    # v = (2 + t)(8 - t), maximal at t = 3 with v = 25, inside a cell and between coarse samples.
    i = np.arange(11.0)
    data = np.broadcast_to(i[None, :, None] * i[None, None, :], (11, 11, 11)).copy()
    tf = {"color": [[0, 0, 0, 0], [50, 1, 1, 1]], "opacity": [[0, 0], [50, 1]]}
    sc = scene(camera={"position": [2, 8, 3], "target": [3, 7, 3], "up": [0, 0, 1],
                       "projection": "orthographic", "ortho_height": 1.0}, mode="mip", transfer_function=tf)
    img = render_reference(data, Geometry(), sc, step=1.3 * math.sqrt(2))[0, 0]
    assert img[3] == pytest.approx(25 / 50, abs=1e-12)


def test_nearest_rounds_half_up():
    rng = np.random.default_rng(3)
    data = rng.uniform(0, 100, (4, 4, 9))
    tf = {"color": [[0, 0, 0, 0], [100, 1, 1, 1]], "opacity": [[0, 0], [100, 1]]}
    # ray along x at j = 0.5, k = 1.2: nearest takes row j = 1 (floor(1.0)), slice k = 1
    sc = scene(camera={"position": [-2, 0.5, 1.2], "target": [0, 0.5, 1.2], "up": [0, 0, 1],
                       "projection": "orthographic", "ortho_height": 1.0},
               mode="mip", interpolation="nearest", transfer_function=tf)
    img = render_reference(data, Geometry(), sc, step=0.05)[0, 0]
    assert img[3] == pytest.approx(data[1, 1, :].max() / 100, abs=1e-12)


def shaded(c, cos, a=0.2, d=0.7, s=0.2, p=20.0):
    return np.minimum(np.asarray(c) * (a + d * cos) + s * cos**p, 1)


def test_isosurface_plane_of_a_linear_field_is_shaded_by_the_formula():
    # v = world x with spacing (0.5, 1, 2): the grid holds v = 0.5 i; iso 3.3 is the plane x = 3.3
    g = Geometry(spacing=(0.5, 1.0, 2.0))
    data = 0.5 * ramp_x(n=13, shape=(6, 11))
    cam = {"position": [-4, 1, 2], "target": [3, 5, 6], "up": [0, 0, 1], "fov_deg": 40}
    tf = {"color": [[0, 0, 0, 0], [6, 0.6, 1, 0.3]], "opacity": [[0, 1]]}
    shading = {"ambient": 0.1, "diffuse": 0.6, "specular": 0.3, "shininess": 8}
    sc = scene(width=9, height=7, camera=cam, mode="isosurface", iso_value=3.3, transfer_function=tf,
               shading=shading)
    img = render_reference(data, g, sc, step=0.4)
    fwd = np.array([7.0, 4, 4]) / np.linalg.norm([7.0, 4, 4])
    c_iso = np.array([0.6, 1, 0.3]) * 3.3 / 6
    want = shaded(c_iso, abs(fwd[0]), 0.1, 0.6, 0.3, 8)  # N = -x, L = -forward
    hit = img[..., 3] == 1
    assert hit.sum() > 20 and np.all(img[~hit, 3] == 0)
    np.testing.assert_allclose(img[hit][:, :3], np.broadcast_to(want, (hit.sum(), 3)), atol=1e-12)
    np.testing.assert_allclose(img[~hit][:, :3], np.broadcast_to(BG, ((~hit).sum(), 3)), atol=0)


def test_isosurface_hit_point_is_refined_and_entry_above_hits_at_entry():
    # v = i * j + off (exact under trilinear); a ray along +x at y = j0 meets v = iso at x = (iso - off) / j0;
    # the normal there is -grad/|grad| with grad = (j0, x), so |N.L| = j0 / |(j0, x)| for L = -x.
    i = np.arange(11.0)
    prod = np.broadcast_to(i[None, :, None] * i[None, None, :], (3, 11, 11))
    tf = {"color": [[0, 1, 1, 1]], "opacity": [[0, 1]]}
    for j0, iso, off, x_hit in ((2.5, 13.0, 0.0, 5.2), (7.3, 3.0, 10.0, 0.0)):  # the second enters above
        sc = scene(camera={"position": [-5, j0, 1], "target": [0, j0, 1], "up": [0, 0, 1],
                           "projection": "orthographic", "ortho_height": 1.0},
                   mode="isosurface", iso_value=iso, transfer_function=tf, shading={})
        img = render_reference(prod + off, Geometry(), sc, step=0.9)[0, 0]
        assert img[:3] == pytest.approx(shaded([1, 1, 1], j0 / math.hypot(j0, x_hit)), abs=1e-12)
        assert img[3] == 1.0


def test_all_zero_tf_gives_the_background_exactly():
    rng = np.random.default_rng(1)
    data = rng.normal(0, 1000, (6, 7, 8)).astype(np.float32)
    tf = {"color": [[-1000, 1, 0.5, 0], [1000, 0, 1, 1]], "opacity": [[-500, 0], [500, 0]]}
    for mode in ("composite", "mip", "minip", "average"):
        for model in ("emission_absorption", "emission", "absorption"):
            sc = scene(width=5, height=4, camera={"position": [-9, 20, -7], "target": [3.5, 3, 2.5],
                                                 "up": [0, 0, 1]}, transfer_function=tf, mode=mode,
                       volume_model=model, shading={} if mode == "composite" else None)
            img = render_reference(data, Geometry(), sc, step=0.3)
            assert np.all(img[..., :3] == np.array(BG)), (mode, model)
            assert np.all(img[..., 3] == 0.0)


def test_opacity_one_is_opaque_at_once_without_nan():
    data = ramp_x()
    tf = {"color": [[0, 0.3, 0, 1]], "opacity": [[0, 1]]}
    for model, want in (("emission_absorption", [0.3, 0, 1]), ("emission", [1, BG[1], 1]),
                        ("absorption", [0, 0, 0])):
        sc = scene(camera=oblique_camera(), transfer_function=tf, volume_model=model)
        img = render_reference(data, Geometry(), sc, step=0.5)[0, 0]
        assert img.tolist() == [*want, 1.0], model


def test_tf_step_at_one_value():
    f = PiecewiseLinear([[0, 0], [5, 1], [5, 3], [5, 7], [10, 9]])
    assert f(np.array([5.0]))[0, 0] == 7.0  # at the value: the last point
    assert f(np.array([5 - 1e-9]))[0, 0] == pytest.approx(1.0, abs=1e-9)  # limit from below: the first
    assert f(np.array([5 + 1e-9]))[0, 0] == pytest.approx(7.0, abs=1e-8)
    assert f(np.array([-1e30, 2.5, 7.5, 1e30]))[:, 0].tolist() == [0, 0.5, 8, 9]
    # the step seen by a render: red below 5, blue from 5 on, constant opacity
    red, blue = [5, 1, 0, 0], [5, 0, 0, 1]
    tf = {"color": [red, blue], "opacity": [[0, 0.2]]}
    data = ramp_x()  # v = x along the oblique chord: L1 = L2 = L/2 on either side of the step
    sc = scene(camera=oblique_camera(), transfer_function=tf)
    img = render_reference(data, Geometry(), sc, step=OBL_L / 64)[0, 0]  # segment ends fall on x = 5
    s = -math.log(0.8)
    t1 = math.exp(-s * OBL_L / 2)
    want = np.array([1 - t1, 0, t1 * (1 - t1)]) + t1 * t1 * np.array(BG)
    np.testing.assert_allclose(img[:3], want, atol=1e-12)
    # mip over v in [0, 5]: m = 5 exactly, where the colour is the last point's (blue)
    sc = scene(camera={"position": [-5, 5, 5], "target": [0, 5, 5], "up": [0, 0, 1]}, mode="mip",
               transfer_function={"color": [red, blue], "opacity": [[0, 1]]})
    img = render_reference(ramp_x(n=6), Geometry(), sc, step=0.3)[0, 0]
    assert img.tolist() == [0, 0, 1, 1]


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def test_oblique_direction_and_anisotropic_spacing_equal_the_axis_aligned_setup():
    rng = np.random.default_rng(7)
    data = rng.uniform(0, 100, (5, 6, 7))
    spacing = (0.7, 1.3, 2.1)
    rot = _rotation([1, 2, 3], 0.9)
    origin = np.array([10.0, -4.0, 3.0])
    aligned = Geometry(spacing=spacing)
    oblique = Geometry(spacing=spacing, origin=tuple(origin), direction=tuple(map(tuple, rot)))
    cam = {"position": [-6.0, 14.0, -5.0], "target": [2.0, 3.0, 4.0], "up": [0.0, 0.3, 1.0]}
    moved = {k: (rot @ np.asarray(v) + (origin if k != "up" else 0)).tolist() for k, v in cam.items()}
    tf = {"color": [[0, 0, 0, 1], [50, 1, 0, 0], [100, 1, 1, 1]], "opacity": [[0, 0], [100, 0.4]]}
    for extra in ({"shading": {}}, {"mode": "mip"}, {"mode": "isosurface", "iso_value": 60, "shading": {}}):
        a = render_reference(data, aligned,
                             scene(width=6, height=5, camera=cam, transfer_function=tf, **extra), step=0.25)
        b = render_reference(data, oblique, scene(width=6, height=5, camera=moved, transfer_function=tf,
                                                  **extra), step=0.25)
        assert a[..., 3].max() > 0.1
        np.testing.assert_allclose(b, a, atol=1e-9, err_msg=str(extra))


def test_flipped_direction_equals_flipped_data():
    rng = np.random.default_rng(8)
    data = rng.uniform(0, 100, (5, 6, 7))
    sx = 0.8
    flipped = Geometry(spacing=(sx, 1, 1), origin=(3.0, 0, 0), direction=((-1, 0, 0), (0, 1, 0), (0, 0, 1)))
    # sample i sits at x = 3 - 0.8 i: the same world picture, axis-aligned, is data[..., ::-1] from x = -1.8
    aligned = Geometry(spacing=(sx, 1, 1), origin=(3.0 - 6 * sx, 0, 0))
    cam = {"position": [-8.0, 9.0, -4.0], "target": [0.5, 2.5, 2.0], "up": [0, 0, 1]}
    tf = {"color": [[0, 0, 0, 1], [100, 1, 1, 0]], "opacity": [[0, 0], [100, 0.5]]}
    for extra in ({"shading": {}}, {"mode": "isosurface", "iso_value": 40, "shading": {}}):
        a = render_reference(data[..., ::-1], aligned, scene(width=5, height=4, camera=cam,
                                                             transfer_function=tf, **extra), step=0.2)
        b = render_reference(data, flipped,
                             scene(width=5, height=4, camera=cam, transfer_function=tf, **extra), step=0.2)
        np.testing.assert_allclose(b, a, atol=1e-9)


def test_shading_in_composite_is_per_sample_and_vanishing_gradient_is_flat():
    c, alpha = np.array([0.8, 0.4, 0.2]), 0.15
    tf = {"color": [[-100, *c], [100, *c]], "opacity": [[0, alpha]]}
    sc = scene(camera=oblique_camera(), transfer_function=tf, shading={})
    tau = -math.log(1 - alpha) * OBL_L
    fwd = OBL_DIR / np.linalg.norm(OBL_DIR)
    for data, cos in ((ramp_x(), abs(fwd[0])), (np.full((11, 11, 11), 5.0), None)):
        img = render_reference(data, Geometry(), sc, step=0.5)[0, 0]
        col = shaded(c, cos) if cos is not None else np.minimum(c * 0.9, 1)
        want = col * (1 - math.exp(-tau)) + math.exp(-tau) * np.array(BG)
        np.testing.assert_allclose(img[:3], want, atol=1e-12)


def test_samples_per_pixel_average_over_the_documented_pattern():
    # A 1x1 orthographic pixel spanning world x in [-1, 1] (right = -x here); the box starts at x = 0,
    # so the rays with world x >= 0, i.e. dx <= 0.5, are inside: count them from the pattern.
    data = np.ones((3, 3, 3))
    tf = {"color": [[0, 1, 0, 0]], "opacity": [[0, 1]]}
    for n in (1, 2, 4, 5, 9):
        sc = scene(samples_per_pixel=n, transfer_function=tf,
                   camera={"position": [0, 1, -5], "target": [0, 1, 0], "up": [0, 1, 0],
                           "projection": "orthographic", "ortho_height": 2.0})
        frac = np.mean(subpixel_offsets(n)[:, 0] <= 0.5)
        img = render_reference(data, Geometry(), sc, step=0.5)[0, 0]
        assert img[3] == pytest.approx(frac, abs=1e-15)
        assert img[0] == pytest.approx(frac + (1 - frac) * BG[0], abs=1e-15)


def test_subpixel_pattern_is_stratified_and_matches_the_gl_renderers_definition():
    from server.core.camera import subpixel_offsets as gl_offsets  # cross-check only; not used to render

    for n in range(1, 65):
        p = subpixel_offsets(n)
        assert p.shape == (n, 2) and np.all((p > 0) & (p < 1))
        for axis in (0, 1):
            assert sorted(np.floor(p[:, axis] * n).astype(int).tolist()) == list(range(n))
        np.testing.assert_array_equal(p, gl_offsets(n))


def _convergence_slope(render, exact, steps):
    errs = np.array([np.max(np.abs(render(h) - exact)) for h in steps])
    assert np.all(errs > 0)
    return float(np.polyfit(np.log(steps), np.log(errs), 1)[0]), errs


def test_composite_converges_at_second_order():
    data = ramp_x()  # v = 0 .. 10 linearly along the oblique chord of length L
    bg = np.array(BG)
    steps = OBL_L / np.array([6.0, 12, 24, 48])

    # (a) opacity ramp alpha = k v, constant colour: tau = (1/k)(F(1 - 10k) - F(1)) L / 10, F(u) = u ln u - u
    k, c = 0.09, np.array([0.9, 0.6, 0.3])
    tf = {"color": [[0, *c]], "opacity": [[0, 0], [10, 10 * k]]}
    u = 1 - 10 * k
    tau = (u * math.log(u) - u + 1) / k * OBL_L / 10
    exact = np.array([*(c * (1 - math.exp(-tau)) + math.exp(-tau) * bg), 1 - math.exp(-tau)])
    sc = scene(camera=oblique_camera(), transfer_function=tf)
    slope, errs = _convergence_slope(lambda h: render_reference(data, Geometry(), sc, step=h)[0, 0],
                                     exact, steps)
    assert slope > 1.9 and errs[-1] < 1e-4, (slope, errs)

    # (b) constant sigma, colour ramp c(s) = s / L: C = (1 - e^{-sL}(1 + sL)) / (sL)
    alpha = 0.2
    tf = {"color": [[0, 0, 0, 0], [10, 1, 1, 1]], "opacity": [[0, alpha]]}
    s = -math.log(1 - alpha)
    t = math.exp(-s * OBL_L)
    cc = (1 - t * (1 + s * OBL_L)) / (s * OBL_L)
    exact = np.array([*(cc + t * bg), 1 - t])
    sc = scene(camera=oblique_camera(), transfer_function=tf)
    slope, errs = _convergence_slope(lambda h: render_reference(data, Geometry(), sc, step=h)[0, 0],
                                     exact, steps)
    assert slope > 1.9 and errs[-1] < 1e-4, (slope, errs)


def test_shaded_composite_converges_at_second_order_across_cell_faces():
    """The trilinear gradient (the contract's normal) jumps at every cell face: integrated in parts split
    there, the shaded composite (and gradient opacity) keeps the midpoint rule's second order. Without the
    split this blob's largest change per halving was 1.3e-2, 9e-3, 4.5e-3: first order."""
    k, j, i = np.mgrid[0:12, 0:12, 0:12].astype(np.float64)
    data = 1000 * np.exp(-((i - 5.3) ** 2 + (j - 5.6) ** 2 + (k - 6.2) ** 2) / 6.0)
    cam = {"position": [30, -20, 25], "target": [5.5, 5.5, 5.5], "up": [0, 0, 1], "fov_deg": 35}
    tf = {"color": [[0, 1, 0.7, 0.4], [1000, 1, 1, 1]], "opacity": [[0, 0], [1000, 0.5]]}
    for extra in ({"shading": {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 8}},
                  {"gradient_opacity": [[0, 0], [200, 1]]}):
        sc = scene(width=12, height=12, camera=cam, transfer_function=tf, **extra)
        imgs = [render_reference(data, Geometry(), sc, step=h) for h in (0.2, 0.1, 0.05, 0.025)]
        diffs = [np.abs(a - b).max() for a, b in zip(imgs, imgs[1:])]
        assert diffs[0] > 1e-5, (extra, diffs)
        assert diffs[1] < diffs[0] / 3 and diffs[2] < diffs[1] / 3, (extra, diffs)  # ~4x per halving


@pytest.mark.parametrize("mode", ["composite", "mip", "minip", "average", "isosurface"])
def test_rays_of_different_lengths_in_one_chunk_give_what_each_ray_gives_alone(mode):
    # Blocks are rectangular over rays of different lengths: the padding beyond a short ray's end must not
    # leak into it (it once did for mip: clamped points off the ray raised m).
    x = np.linspace(-1, 1, 9)
    zz, yy, xx = np.meshgrid(x, x, x, indexing="ij")
    data = 100 * np.exp(-3 * (xx**2 + yy**2 + zz**2))
    sc = scene(width=7, height=6, mode=mode, iso_value=40.0, shading={},
               camera={"position": [20, 15, 12], "target": [4, 4, 4], "up": [0, 0, 1], "fov_deg": 40},
               transfer_function={"color": [[0, 0, 0, 1], [100, 1, 1, 0]], "opacity": [[0, 0], [100, 0.3]]})
    together = render_reference(data, Geometry(), sc, step=0.3)
    alone = render_reference(data, Geometry(), sc, step=0.3, chunk=1)
    assert together[..., 3].max() > 1e-3  # not vacuous: some rays see material
    np.testing.assert_allclose(together, alone, rtol=0, atol=1e-12)
