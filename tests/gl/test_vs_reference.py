"""The GL renderer against the float64 reference renderer (server/core/reference.py), every mode.

Scenes are small (about 24 x 20 pixels, 20^3 float32 voxels: R32F filters exactly on llvmpipe, see
tests/gl/test_texture_filter.py) and the data vanish towards the box faces, so the silhouette
of the box (where a float32 ray set-up may legitimately differ from float64) carries no signal. The
reference integrates with a quarter of the GL sample distance d, so its own error (second order) is
~1/16 of the GL's.

Tolerances (max abs over RGB and alpha) and why:
- composite, all volume models: 5e-4. Both schemes are second order; the GL trapezoid's error at d = 0.1
  voxel is ~1e-5 here, float32 arithmetic over ~200 segments ~1e-5, the TF table (4096 entries over the
  data range) < 1e-5, early termination (T < 1e-4) at most 1e-4.
- mip / minip: 2e-3. The GL takes the extreme of the samples; the trilinear field's extreme along a ray
  is often at a cell face (a kink), so the sampled extreme is off by up to (d/2) |dv/ds| ~ 5 data units
  here, times |d(alpha c)/dv| <= 4e-4 per unit.
- average: 1e-4 (trapezoid vs Simpson; both exact for a field linear along the ray).
- isosurface: the hit mask must agree except on at most 1 % of the pixels (a ray that grazes the
  surface tangentially may hit in one and miss in the other); where both hit, 2e-3 (the GL refines the
  crossing to ~d/16, and the shading of a multilinear field is exact in both).
- shading (composite and isosurface) is compared on a MULTILINEAR field (span of 1, x, y, z, xy, yz, zx,
  xyz), whose trilinear interpolant is the field itself, and on the curved blob, where the contract's
  gradient (that of the trilinear reconstruction) differs from e.g. central differences by up to 6e-2 in
  the shaded colour (the GL used those until abc1147). That gradient jumps at cell faces, so a shaded
  composite integrand is discontinuous there and both schemes are first order: 3e-3 on the blob.
"""

from __future__ import annotations

import numpy as np
import pytest

from server.core.reference import render_reference
from tests.gl.helpers import render, scene, volume

D = 0.1  # GL sample distance (world; spacing >= 0.8 below, so <= 1/8 voxel)
BG = [0.1, 0.2, 0.3]
TF = {"color": [[0, 0, 0, 1], [500, 1, 0.5, 0], [1000, 1, 1, 1]],
      "opacity": [[0, 0], [300, 0.05], [1000, 0.3]]}
CAM = {"position": [60, 50, 40], "target": [9.5, 14.25, 7.6], "up": [0, 0, 1], "fov_deg": 35}
NEAR_CAM = {**CAM, "fov_deg": 20}  # the blob's isosurfaces fill a good part of the image


def blob(n=20) -> np.ndarray:
    x = np.linspace(-1, 1, n)
    zz, yy, xx = np.meshgrid(x, x, x, indexing="ij")
    return (1000 * np.exp(-3 * ((xx - 0.1) ** 2 + yy**2 + (zz + 0.05) ** 2))).astype(np.float32)


def multilinear(n=20) -> np.ndarray:
    """v = 200 + 40 x + 30 y - 2 y z + 0.4 x y z on index coordinates: trilinear reproduces it exactly."""
    i = np.arange(n, dtype=np.float64)
    zz, yy, xx = np.meshgrid(i, i, i, indexing="ij")
    return (200 + 40 * xx + 30 * yy - 2 * yy * zz + 0.4 * xx * yy * zz).astype(np.float32)


def blob_volume():
    return volume(blob(), spacing=(1.0, 1.5, 0.8))


def compare(gl, renderer, vol, sc, tol, step_ref=None, what=""):
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=step_ref or sc.sample_distance / 4)
    err = np.abs(img - ref)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= tol, (
        f"{what}: max |GL - reference| = {err.max():.3g} > {tol} at {worst}: GL {img[worst[:2]]}, "
        f"reference {ref[worst[:2]]}; RMSE {np.sqrt(np.mean(err**2)):.3g}"
    )
    return img, ref


@pytest.mark.parametrize("model", ["emission_absorption", "emission", "absorption"])
def test_composite_unshaded(gl, renderer, model):
    vol = blob_volume()
    sc = scene(width=24, height=20, camera=CAM, transfer_function=TF, sample_distance=D, background=BG,
               volume_model=model)
    img, _ = compare(gl, renderer, vol, sc, 5e-4, what=model)
    assert img[..., 3].max() > 0.3  # not vacuous


def test_composite_perspective_and_orthographic_with_spp(gl, renderer):
    vol = blob_volume()
    for cam in (CAM, {**CAM, "projection": "orthographic", "ortho_height": 30.0}):
        sc = scene(width=16, height=12, camera=cam, transfer_function=TF, sample_distance=D, background=BG,
                   samples_per_pixel=5)
        compare(gl, renderer, vol, sc, 5e-4, what=cam.get("projection", "perspective"))


@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_extremum(gl, renderer, mode):
    vol = blob_volume()
    tf = {"color": [[0, 0, 0, 1], [1000, 1, 1, 0]], "opacity": [[0, 0.02], [1000, 0.9]]}
    sc = scene(width=24, height=20, camera=CAM, transfer_function=tf, sample_distance=D, background=BG,
               mode=mode)
    img, _ = compare(gl, renderer, vol, sc, 2e-3, what=mode)
    assert np.ptp(img[..., 3][img[..., 3] > 0]) > (0.05 if mode == "mip" else 0.01)  # not vacuous


def test_average(gl, renderer):
    vol = blob_volume()
    tf = {"color": [[0, 0, 0, 1], [400, 1, 1, 0]], "opacity": [[0, 0], [400, 0.9]]}
    sc = scene(width=24, height=20, camera=CAM, transfer_function=tf, sample_distance=D, background=BG,
               mode="average")
    img, _ = compare(gl, renderer, vol, sc, 1e-4, what="average")
    assert img[..., 3].max() > 0.2


def multilinear_volume():
    return volume(multilinear(), spacing=(1.0, 1.25, 0.9), origin=(-3, 2, 1))


ML_CAM = {"position": [55, -30, 45], "target": [6.5, 13.9, 9.5], "up": [0, 0, 1], "fov_deg": 40}


@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_composite_shaded_on_a_multilinear_field(gl, renderer, interpolation):
    vol = multilinear_volume()
    tf = {"color": [[0, 0.2, 0.2, 1], [800, 1, 0.6, 0.2], [2500, 1, 1, 1]],
          "opacity": [[0, 0], [300, 0.01], [2500, 0.05]]}
    sc = scene(width=24, height=20, camera=ML_CAM, transfer_function=tf, sample_distance=D, background=BG,
               shading={"ambient": 0.15, "diffuse": 0.6, "specular": 0.4, "shininess": 12},
               interpolation=interpolation)
    # nearest: the field is piecewise constant, the GL's samples and the reference's midpoints see
    # different pieces near cell boundaries: first order in d, so a looser bound
    compare(gl, renderer, vol, sc, 5e-4 if interpolation == "linear" else 1e-2, what=interpolation)


def compare_iso(gl, renderer, vol, sc, tol=2e-3):
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=sc.sample_distance / 4)
    hit_gl, hit_ref = img[..., 3] == 1, ref[..., 3] == 1
    assert np.all((img[..., 3] == 0) | hit_gl)
    assert hit_ref.sum() > 0.1 * hit_ref.size and (~hit_ref).sum() > 0  # not vacuous
    assert np.mean(hit_gl != hit_ref) <= 0.01, f"hit masks differ on {(hit_gl != hit_ref).sum()} pixels"
    both = hit_gl & hit_ref
    err = np.abs(img[both] - ref[both]).max()
    assert err <= tol, f"isosurface colour differs by {err:.3g} > {tol}"
    miss = ~hit_gl & ~hit_ref
    bg = np.broadcast_to(np.float32(sc.background), (miss.sum(), 3))
    np.testing.assert_array_equal(img[miss][:, :3], bg)
    return img, ref


@pytest.mark.parametrize("shading", [None, {"ambient": 0.1, "diffuse": 0.8, "specular": 0.5,
                                             "shininess": 30}])
def test_isosurface_on_a_multilinear_field(gl, renderer, shading):
    vol = multilinear_volume()
    tf = {"color": [[0, 0, 0, 1], [2000, 1, 0.8, 0.3]], "opacity": [[0, 1]]}
    sc = scene(width=24, height=20, camera=ML_CAM, transfer_function=tf, sample_distance=D, background=BG,
               mode="isosurface", iso_value=900.0, shading=shading)
    compare_iso(gl, renderer, vol, sc)


def test_isosurface_of_a_curved_field_hits_the_same_pixels(gl, renderer):
    vol = blob_volume()
    sc = scene(width=24, height=20, camera=NEAR_CAM, transfer_function=TF, sample_distance=D, background=BG,
               mode="isosurface", iso_value=400.0)
    compare_iso(gl, renderer, vol, sc, tol=1e-6)  # unshaded: c(iso) everywhere it hits


def test_shading_uses_the_gradient_of_the_trilinear_reconstruction(gl, renderer):
    """The contract: N = -grad v / |grad v| with grad the gradient of the TRILINEAR reconstruction.

    On a smooth curved field (a Gaussian blob) that gradient and central differences one voxel apart
    differ by O(voxel * curvature): here up to ~6e-2 in the shaded colour. The reference takes the
    analytic gradient of the trilinear interpolant in the cell floor(x) (one-sided on the faces).
    Tolerance 1e-4: what the refinement of the crossing and float32 leave (measured 3e-7).
    """
    vol = blob_volume()
    sc = scene(width=24, height=20, camera=NEAR_CAM, transfer_function=TF, sample_distance=D, background=BG,
               mode="isosurface", iso_value=400.0, shading={})
    compare_iso(gl, renderer, vol, sc, tol=1e-4)


def test_composite_shaded_on_a_curved_field(gl, renderer):
    vol = blob_volume()
    sc = scene(width=24, height=20, camera=CAM, transfer_function=TF, sample_distance=D, background=BG,
               shading={"ambient": 0.1, "diffuse": 0.7, "specular": 0.5, "shininess": 16})
    compare(gl, renderer, vol, sc, 3e-3, what="shaded blob")


def test_both_integrators_converge_to_the_same_integral_and_the_default_takes_the_better_on_a_smooth_tf(
        gl, renderer):
    """The pre-integrated segments and the point-sampled trapezoid model the same integral (the
    contract's sigma = -ln(1 - alpha) / unit_distance, colour weighted by sigma): on the curved blob under
    the smooth TF both fall ~4x per halving of d towards the reference and towards each other. On such a
    TF the trapezoid is the more accurate (pre-integration takes the value linear between samples, and
    that chord error does not cancel along the ray; the trapezoid's does: docs/accuracy.md,
    "Pre-integration on a smooth TF"), which is why `"preintegration": null` picks it there."""
    vol = blob_volume()
    kw = {"width": 24, "height": 20, "camera": CAM, "transfer_function": TF, "background": BG,
          "jitter": False}
    ref = render_reference(vol.data, vol.geometry, scene(**kw), step=0.8 / 64)
    errors, gaps = [], []
    for d in (1.6, 0.8, 0.4):  # 2, 1, 1/2 of the smallest spacing (finer, float32 rounding shows)
        trap, pre, default = (render(gl, renderer, vol, scene(**kw, sample_distance=d, preintegration=p))
                              for p in (False, True, None))
        np.testing.assert_array_equal(default, trap)
        e_trap, e_pre = (float(np.sqrt(np.mean((img - ref) ** 2))) for img in (trap, pre))
        assert e_trap < e_pre / 1.3, (d, e_trap, e_pre)
        errors.append((e_trap, e_pre))
        gaps.append(float(np.sqrt(np.mean((pre - trap) ** 2))))
    for (t0, p0), (t1, p1), g0, g1 in zip(errors, errors[1:], gaps, gaps[1:]):
        assert t0 > 3 * t1 and p0 > 3 * p1 and g0 > 3 * g1, (errors, gaps)  # second order, one limit
    assert errors[0][1] > 5e-4 and errors[-1][1] < 1.5e-4  # measured 1.3e-3 and 7.9e-5: not vacuous
