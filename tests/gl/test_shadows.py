"""The GL renderer's shadows (SHADOWS: shadow rays from each shaded sample) against closed forms and the
float64 reference (tests/unit/test_shadows.py checks the reference itself)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.shadow_scenes import BLOB_CAM, LIGHTS, SMOOTH_TF, two_blobs
from server.core.reference import render_reference
from server.render.binding import plan_variant, variant_name
from server.render.plan import build_plan
from tests.gl.helpers import render, scene, volume
from tests.unit.test_shadows import CAM, H_COS, N, SHADING, SIGMA, pixel_x, ramp, shaded

TARGET_RMSE, TARGET_MAX = 4e-3, 2e-2  # issue 19's targets at the default quality


def near_edge(ref, unshadowed) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood holds both shadowed and unshadowed pixels of the reference."""
    dark = np.pad(np.abs(ref - unshadowed).max(axis=-1) > 1e-3, 1, mode="edge")
    h, w = ref.shape[:2]
    views = [dark[1 + a:1 + a + h, 1 + b:1 + b + w] for a in (-1, 0, 1) for b in (-1, 0, 1)]
    return np.any(views, axis=0) & ~np.all(views, axis=0)


def errors(img, ref):
    e = np.abs(img - ref)
    return float(np.sqrt(np.mean(e**2))), float(e.max())


@pytest.mark.parametrize("planes, far",
                         [([], N - 1.0), ([{"point": [7.25, 0, 0], "normal": [-1, 0, 0]}], 7.25)])
def test_a_homogeneous_slab_casts_exp_of_its_depth_towards_the_light(gl, renderer, planes, far):
    vol = volume(ramp().astype(np.float32))
    sc = scene(width=16, height=16, camera=CAM, shading=SHADING, clip_planes=planes,
               transfer_function={"color": [[0, 0.8, 0.6, 0.4]], "opacity": [[0, 0.2]]},
               light={"direction": [-1.0, 0.0, 0.0], "shadows": True})
    assert variant_name(plan_variant(build_plan(sc, vol, renderer.settings))).endswith("/light/shadows")
    img = render(gl, renderer, vol, sc)
    x = pixel_x(sc)
    lit = img[..., 3] > 0.05
    assert lit.sum() > 50
    want = shaded(np.exp(-SIGMA * (far - x[lit])), H_COS)
    got = img[lit][:, :3] / img[lit][:, 3:]
    # constant extinction: the trapezoid is exact; float32 and the shadow ray's last partial step
    assert np.abs(got - want).max() <= 1e-4, np.abs(got - want).max()


@pytest.mark.parametrize("light", LIGHTS.values(), ids=LIGHTS.keys())
@pytest.mark.parametrize("mode", ["composite", "isosurface"])
def test_shadows_match_the_reference(gl, renderer, light, mode):
    """At the default quality the targets hold: a shadowed composite's default step is a quarter voxel
    (its shaded error is first order; at the plain half voxel the max is 2.5e-2 - 3.4e-2 here) and its
    shadow rays march at half a voxel (halving that changes no error by more than 1e-4), measured with
    bench/shadow_step.py (docs/accuracy.md). An explicit sample_distance is honoured."""
    vol = volume(two_blobs())
    extra = {"mode": "isosurface", "iso_value": 400.0} if mode == "isosurface" else {}
    kw = dict(width=32, height=32, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING, **extra)
    for d in (None, 0.5):
        sc = scene(**kw, light={"direction": light, "shadows": True}, sample_distance=d)
        plain = scene(**kw, light={"direction": light}, sample_distance=d)
        plan = build_plan(sc, vol, renderer.settings)
        want = d if d is not None else (0.25 if mode == "composite" else 0.5)
        assert plan.sample_distance == want and plan.shadow_step == max(want, 0.5)
        img = render(gl, renderer, vol, sc)
        ref = render_reference(vol.data, vol.geometry, sc, step=0.05)
        unshadowed = render_reference(vol.data, vol.geometry, plain, step=0.05)
        if mode == "composite" or light == LIGHTS["parallel-to-a-face"]:  # the blob's shadow on the slab
            assert np.abs(ref - unshadowed).max() > 0.05  # the shadow is seen (else it falls off the grid)
        if mode == "isosurface":
            hit = (img[..., 3] == 1) & (ref[..., 3] == 1)
            assert np.mean((img[..., 3] == 1) != (ref[..., 3] == 1)) <= 0.01
            # 0/1 visibility: a pixel next to the shadow's edge, or whose shadow ray grazes the level (a
            # march at the sample distance can step over a chord shorter than it; measured: 1 pixel of
            # 132 on the oblique light), may flip; every other pixel agrees
            wrong = (np.abs(img - ref).max(axis=-1) > 1e-3) & hit & ~near_edge(ref, unshadowed)
            assert wrong.sum() <= 0.02 * hit.sum(), f"{wrong.sum()} of {hit.sum()} hit pixels differ"
            continue
        rmse, worst = errors(img, ref)
        if d is None:
            assert rmse <= TARGET_RMSE and worst <= TARGET_MAX, (rmse, worst)
        else:  # a coarser explicit step: the shadowed frame is no worse than the unshadowed one
            base_rmse, base_worst = errors(render(gl, renderer, vol, plain), unshadowed)
            assert rmse <= base_rmse + 1e-3 and worst <= base_worst + 5e-3, (rmse, worst, base_rmse,
                                                                               base_worst)


def test_an_opaque_occluder_casts_a_hard_shadow_farther_than_a_voxel_from_its_edge(gl, renderer):
    k, j, i = np.mgrid[0:N, 0:N, 0:N]
    data = np.full((N, N, N), 100, np.float32)  # a thin medium
    data[(k >= 7) & (k <= 9) & (i >= 3) & (i <= 6)] = 1000  # an opaque plate above it
    vol = volume(data)
    tf = {"color": [[0, 0.9, 0.9, 0.9]], "opacity": [[0, 0.1], [500, 0.1], [500, 1.0]]}
    cam = {"position": [5.5, -30, 3.0], "target": [5.5, 5.5, 3.0], "up": [0, 0, 1],
           "projection": "orthographic", "ortho_height": 6.0}  # sees the medium below the plate only
    sc = scene(width=24, height=12, camera=cam, transfer_function=tf, shading=SHADING,
               light={"direction": [0.0, 0.0, -1.0], "shadows": True})  # the default quality
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.05)
    x = pixel_x(sc)
    covered = ref[..., 3] > 0.05
    # > 1 voxel from the shadow's edges x = 3, 6
    far = ((np.abs(x - 4.5) > 1.5 + 1.0) | (np.abs(x - 4.5) < 1.5 - 1.0)) & covered
    inside = (np.abs(x - 4.5) < 0.5) & covered
    assert ref[inside][:, 0].max() < ref[~inside & far][:, 0].min()  # the shadow is there
    assert inside.sum() >= 6 and (far & ~inside).sum() >= 60
    e = np.abs(img - ref)[far]
    assert np.sqrt(np.mean(e**2)) <= TARGET_RMSE and e.max() <= TARGET_MAX, (np.sqrt(np.mean(e**2)), e.max())


def test_a_clip_plane_removes_the_occluder_from_the_light_path(gl, renderer):
    """Keep z <= 6: the upper blob is cut away and casts no shadow on the slab any more. Values at z <= 6
    use samples k <= 6 only, so the clipped scene equals that of the data with every k >= 7 zeroed."""
    data = two_blobs()
    zeroed = data.copy()
    zeroed[7:] = 0
    kw = dict(width=32, height=32, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING,
              light={"direction": [0.0, 0.0, -1.0], "shadows": True},
              clip_planes=[{"point": [0, 0, 6.0], "normal": [0, 0, -1]}])
    sc = scene(**kw)
    vol, cut = volume(data), volume(zeroed)
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.05)
    same = render_reference(cut.data, cut.geometry, sc, step=0.05)
    np.testing.assert_allclose(ref, same, rtol=0, atol=1e-12)
    rmse, worst = errors(img, ref)
    assert rmse <= TARGET_RMSE and worst <= TARGET_MAX, (rmse, worst)
    assert np.abs(img - render(gl, renderer, cut, sc)).max() <= 1e-3
    unclipped = render_reference(vol.data, vol.geometry, scene(**{**kw, "clip_planes": []}), step=0.05)
    assert np.abs(unclipped - ref).max() > 0.05  # not vacuous: without the plane the picture differs
