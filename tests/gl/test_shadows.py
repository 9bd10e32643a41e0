"""The GL renderer's shadows (SHADOWS: shadow rays from each shaded sample) against closed forms and the
float64 reference (tests/unit/test_shadows.py checks the reference itself)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.shadow_scenes import BLOB_CAM, LIGHTS, SMOOTH_TF, two_blobs
from server.core.reference import render_reference
from server.render.binding import plan_variant, variant_name
from server.render.plan import build_plan
from tests.gl.helpers import render, scene, volume
from tests.unit.test_shadows import CAM, H_COS, SHADING, SIGMA, N, pixel_x, ramp, shaded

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
    (its shaded error is first order; at the plain half voxel the max is 1.8e-2 - 3.4e-2 here) and its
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


# ---- consistency with the other v2 features, empty-space skipping, long shadow rays ------------------

ABOVE = {"direction": [0.0, 0.0, -1.0], "shadows": True}  # the upper blob shadows the slab
BLOB_KW = dict(width=32, height=32, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING)


def draw(gl, renderer, vol, sc, labels=None, **replace):
    plan = build_plan(sc, vol, renderer.settings, labels)
    if replace:
        plan = dataclasses.replace(plan, **replace)
    image, _ = gl.call(lambda ctx: renderer.render(vol, plan), timeout=300)
    return image.astype(np.float64)


def upper_labels():
    """Label 1 in a ball around the upper blob (whose data there is under 2 % of its peak), 0 elsewhere."""
    k, j, i = np.mgrid[0:N, 0:N, 0:N]
    lab = np.zeros((N, N, N), np.uint8)
    lab[(i - 5.5) ** 2 + (j - 5.5) ** 2 + (k - 8.5) ** 2 <= 12.25] = 1
    return volume(lab)


def test_a_crop_removes_the_occluder_from_the_light_path(gl, renderer):
    """Crop to z <= 6: as the clip plane above, the frame equals that of the data with every k >= 7 zeroed,
    and the shadow of the upper blob is gone."""
    data = two_blobs()
    zeroed = data.copy()
    zeroed[7:] = 0
    sc = scene(**BLOB_KW, light=ABOVE, crop={"min": [0, 0, 0], "max": [11, 11, 6.0]})
    vol, cut = volume(data), volume(zeroed)
    img = draw(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.05)
    rmse, worst = errors(img, ref)
    assert rmse <= TARGET_RMSE and worst <= TARGET_MAX, (rmse, worst)
    assert np.abs(img - draw(gl, renderer, cut, sc)).max() <= 1e-3
    uncropped = render_reference(vol.data, vol.geometry, scene(**BLOB_KW, light=ABOVE), step=0.05)
    assert np.abs(uncropped - ref).max() > 0.05  # not vacuous: the shadow was there


@pytest.mark.parametrize("look, darker", [((1, [0, 0, 0], 0.0), False), ((1, [0.2, 0.4, 1.0], 0.5), True)],
                         ids=["masked", "shown"])
def test_segments_enter_the_shadow_extinction(gl, renderer, look, darker):
    """A masked segment casts no shadow (its extinction is 0 along the light's path); a shown segment casts
    the shadow of its own opacity, not the TF's. Against the reference with tests/gl/test_labels.py's
    tolerances and its sample distance, 0.1: the GL samples labels at its samples, the reference cuts at
    label faces, so a primary ray crossing the ball's face is off by up to sigma d (0.18 at the default
    0.25 on the shown ball: a primary-ray error, the same without shadows)."""
    vol, labels = volume(two_blobs()), upper_labels()
    segs = {"volume_id": labels.id, "segments": [{"label": look[0], "color": look[1], "opacity": look[2]}]}
    sc = scene(**BLOB_KW, light=ABOVE, labels=segs, sample_distance=0.1)
    img = draw(gl, renderer, vol, sc, labels)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.05, labels=(labels.data, labels.geometry))
    plain = scene(**BLOB_KW, light={"direction": ABOVE["direction"]}, labels=segs, sample_distance=0.1)
    img0 = draw(gl, renderer, vol, plain, labels)
    ref0 = render_reference(vol.data, vol.geometry, plain, step=0.05, labels=(labels.data, labels.geometry))
    rmse, worst = errors(img, ref)
    rmse0, worst0 = errors(img0, ref0)  # the primary rays' own error at the label faces
    assert rmse <= 5e-3 and worst <= max(4e-2, worst0 + 5e-3), (rmse, worst, rmse0, worst0)
    # the shadow term itself follows the segment: shadowed minus unshadowed, GL against the reference
    term_ref = ref - ref0
    assert np.abs((img - img0) - term_ref).max() <= TARGET_MAX, np.abs((img - img0) - term_ref).max()
    # not vacuous: against the TF's own shadow (no labels), the segment's is weaker (masked) or stronger
    tf_term = (render_reference(vol.data, vol.geometry, scene(**BLOB_KW, light=ABOVE), step=0.05)
               - render_reference(vol.data, vol.geometry, scene(**BLOB_KW, light={"direction": [0, 0, -1]}),
                                  step=0.05))
    ratio = np.abs(term_ref[..., :3]).sum() / np.abs(tf_term[..., :3]).sum()
    assert (ratio > 1.2) if darker else (ratio < 0.8), ratio


def test_gradient_opacity_enters_the_shadow_extinction(gl, renderer):
    vol = volume(two_blobs())
    gop = [[0, 0], [150, 0.2], [400, 1]]
    sc = scene(**BLOB_KW, light=ABOVE, gradient_opacity=gop)
    img = draw(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.05)
    rmse, worst = errors(img, ref)
    assert rmse <= TARGET_RMSE and worst <= TARGET_MAX, (rmse, worst)
    plain = scene(**BLOB_KW, light={"direction": ABOVE["direction"]}, gradient_opacity=gop,
                  sample_distance=0.25)
    term_gl = img - draw(gl, renderer, vol, plain)
    term_ref = ref - render_reference(vol.data, vol.geometry, plain, step=0.05)
    assert np.abs(term_ref).max() > 0.05  # the shadow is there
    assert np.abs(term_gl - term_ref).max() <= TARGET_MAX, np.abs(term_gl - term_ref).max()


@pytest.mark.parametrize("mode", ["composite", "isosurface"])
def test_shadow_rays_skip_empty_space_without_changing_the_frame(gl, renderer, mode):
    """Two small blobs in a 40^3 grid of zeros: the shadow rays jump TF-transparent bricks (isosurface:
    bricks below the level) and stop past the visible bricks' box; the frame equals the full march's."""
    n = 40
    k, j, i = np.mgrid[0:n, 0:n, 0:n].astype(np.float64)
    data = 1000 * (np.exp(-((i - 14) ** 2 + (j - 20) ** 2 + (k - 28) ** 2) / 8.0)
                   + np.exp(-((i - 24) ** 2 + (j - 20) ** 2 + (k - 10) ** 2) / 30.0))
    vol = volume(data.astype(np.float32))
    tf = {"color": [[0, 1, 0.7, 0.4], [1000, 1, 1, 1]], "opacity": [[0, 0], [100, 0], [1000, 0.6]]}
    extra = {"mode": "isosurface", "iso_value": 300.0} if mode == "isosurface" else {}
    cam = {"position": [100, -60, 60], "target": [19.5, 19.5, 19.5], "up": [0, 0, 1], "fov_deg": 30}
    sc = scene(width=32, height=32, camera=cam, transfer_function=tf, shading=SHADING,
               light={"direction": [-0.6, 0.1, -1.0], "shadows": True}, **extra)
    assert build_plan(sc, vol, renderer.settings).skip_empty_space
    fast, full = draw(gl, renderer, vol, sc), draw(gl, renderer, vol, sc, skip_empty_space=False)
    plain = draw(gl, renderer, vol, scene(width=32, height=32, camera=cam, transfer_function=tf,
                                          shading=SHADING, light={"direction": [-0.6, 0.1, -1.0]},
                                          sample_distance=build_plan(sc, vol, renderer.settings)
                                          .sample_distance, **extra))
    assert np.abs(fast - plain).max() > 0.05  # the lower blob lies in the upper one's shadow
    np.testing.assert_allclose(fast, full, rtol=0, atol=2e-6)


def test_long_shadow_rays_on_the_demo_head_keep_every_primary_ray_whole(gl, renderer):
    """llvmpipe ends all of a fragment's loops after 65535 iterations in total: shadow rays from every
    shaded sample of the 181 x 217 x 181 head used to exhaust it and cut primary rays short (alpha up to
    0.5 off). Shadows change colour, never opacity; and the capped shadow rays still meet the targets."""
    from bench.scenes import SHADING as HEAD_SHADING
    from bench.scenes import camera_for, mri_head

    head = mri_head()
    vol = volume(head.data, spacing=head.geometry.spacing, origin=head.geometry.origin,
                 direction=head.geometry.direction)
    tf = {"color": [[0, 0, 0, 0], [60, 0.9, 0.6, 0.5], [120, 1, 0.9, 0.8], [255, 1, 1, 1]],
          "opacity": [[0, 0], [30, 0], [70, 0.05], [140, 0.15], [255, 0.5]]}
    kw = dict(width=16, height=16, camera=camera_for(head), transfer_function=tf, shading=HEAD_SHADING)
    sc = scene(**kw, light={"direction": [0.5, 0.4, -1.0], "shadows": True})
    img = draw(gl, renderer, vol, sc)
    d = build_plan(sc, vol, renderer.settings).sample_distance
    plain = draw(gl, renderer, vol, scene(**kw, light={"direction": [0.5, 0.4, -1.0]}, sample_distance=d))
    assert img[..., 3].max() > 0.9
    np.testing.assert_allclose(img[..., 3], plain[..., 3], rtol=0, atol=1e-6)
    ref = render_reference(vol.data, vol.geometry, sc, step=0.5)
    rmse, worst = errors(img, ref)
    assert rmse <= TARGET_RMSE and worst <= TARGET_MAX, (rmse, worst)
