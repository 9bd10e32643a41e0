"""The GL renderer's crop box and clip planes (CLIP) against the float64 reference and closed forms.

The reference clips exactly in float64 (server/core/domain.py); the GL in float32 index space. Tolerances
are those of tests/gl/test_vs_reference.py per mode (same scenes, same sample distance), since clipping
changes where a ray starts and stops but not how it is integrated: the region is convex, so a ray's chord
is a continuous function of the ray and float32 set-up moves it by ~1e-5 voxels. Isosurfaces cut open
are discontinuous at the cut's rim, so there the hit masks may differ on up to 1 % of the pixels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.core.reference import render_reference
from server.render.binding import plan_variant
from server.render.plan import build_plan
from tests.gl.helpers import render, scene, volume
from tests.gl.test_vs_reference import BG, CAM, NEAR_CAM, TF, D, blob_volume, compare, multilinear

CROP = {"min": [3.5, 2, 0], "max": [19, 15.25, 12]}
PLANES = [{"point": [9, 14, 7], "normal": [1, 0.4, -0.3]}, {"point": [9, 14, 7], "normal": [-0.2, 1, 1]}]
TOL = {"composite": 5e-4, "mip": 2e-3, "minip": 2e-3, "average": 1e-4}


@pytest.mark.parametrize("mode", ["composite", "mip", "minip", "average"])
@pytest.mark.parametrize("what", ["crop", "planes", "both"])
def test_clipped_modes_match_the_reference(gl, renderer, mode, what):
    extra = {"crop": CROP} if what != "planes" else {}
    if what != "crop":
        extra["clip_planes"] = PLANES
    tf = TF if mode == "composite" else {"color": TF["color"], "opacity": [[0, 0], [1000, 1]]}
    sc = scene(
        width=24,
        height=20,
        camera=CAM,
        transfer_function=tf,
        sample_distance=D,
        background=BG,
        mode=mode,
        **extra,
    )
    img, ref = compare(gl, renderer, blob_volume(), sc, TOL[mode], what=f"{mode} {what}")
    full = render(
        gl,
        renderer,
        blob_volume(),
        scene(
            width=24, height=20, camera=CAM, transfer_function=tf, sample_distance=D, background=BG, mode=mode
        ),
    )
    assert np.abs(img - full).max() > 0.02  # the clip changed the frame


@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32"])
def test_clipped_shaded_composite_on_every_data_type(gl, renderer, dtype, interpolation):
    # the multilinear field: its trilinear interpolant is itself, so the shaded integrand is smooth and both
    # renderers converge at second order; integer data hold it rounded, which both read the same
    data = multilinear()
    if dtype != "float32":
        data = np.round(data / data.max() * (255 if dtype == "uint8" else 60000)).astype(dtype)
    vol = volume(data, spacing=(1.0, 1.5, 0.8))
    top = float(data.max())
    tf = {"color": [[0, 0.2, 0.4, 1], [top, 1, 0.6, 0.1]], "opacity": [[0, 0.01], [top, 0.08]]}
    sc = scene(
        width=24,
        height=20,
        camera=CAM,
        transfer_function=tf,
        sample_distance=D,
        background=BG,
        shading={},
        interpolation=interpolation,
        crop=CROP,
        clip_planes=PLANES[:1],
        preintegration=False,
    )
    # nearest: the value jumps at cell faces, the gradient is the trilinear one: first order, 3e-3
    compare(
        gl, renderer, vol, sc, 3e-3 if interpolation == "nearest" else 2e-3, what=f"{dtype} {interpolation}"
    )


def constant(n=12):
    return volume(np.ones((n, n, n), np.float32))


CONST_TF = {"color": [[0, 0.9, 0.5, 0.1]], "opacity": [[0, 0.2]]}


def const_scene(**kw):
    base = dict(width=16, height=16, transfer_function=CONST_TF, sample_distance=0.25, background=BG)
    return scene(**{**base, **kw})


def test_a_plane_through_the_camera_inside_the_volume(gl, renderer):
    cam = {"position": [5.5, 5.5, 5.5], "target": [11, 7, 6], "up": [0, 0, 1], "fov_deg": 60}
    sc = const_scene(camera=cam, clip_planes=[{"point": cam["position"], "normal": [0.1, 1, 0.2]}])
    img, _ = compare(gl, renderer, constant(), sc, 2e-5, what="plane through the eye")
    assert img[..., 3].min() < 0.5 < img[..., 3].max()  # some rays keep what is ahead, others nothing


def test_a_plane_tangent_to_a_face_and_a_crop_touching_every_face_change_nothing(gl, renderer):
    plain = const_scene(camera=CAM)
    base = render(gl, renderer, constant(), plain)
    for extra in (
        {"clip_planes": [{"point": [0, 0, 0], "normal": [1, 0, 0]}]},
        {"crop": {"min": [0, 0, 0], "max": [11, 11, 11]}},
    ):
        sc = const_scene(camera=CAM, **extra)
        assert plan_variant(build_plan(sc, constant(), renderer.settings))["CLIP"] == 1
        img = render(gl, renderer, constant(), sc)
        # same chords; the clip path only adds float32 rounding of the same box
        assert np.abs(img - base).max() < 1e-5


def test_a_plane_parallel_to_the_rays_keeps_whole_rays(gl, renderer):
    # orthographic view along +y; the plane x = 6.3 contains the view direction: columns left of it keep
    # their whole chord (11), columns right of it have none. No pixel centre lies in the plane.
    cam = {
        "position": [5.5, -20, 5.5],
        "target": [5.5, 0, 5.5],
        "up": [0, 0, 1],
        "projection": "orthographic",
        "ortho_height": 16,
    }
    sc = const_scene(camera=cam, clip_planes=[{"point": [6.3, 0, 0], "normal": [-1, 0, 0]}])
    img = render(gl, renderer, constant(), sc)
    ref = render_reference(constant().data, constant().geometry, sc, step=0.25)
    assert np.abs(img - ref).max() < 2e-5
    a = 1 - 0.8**11
    assert sorted(set(np.round(img[8, :, 3], 5))) == [0.0, round(a, 5)]


def test_six_planes_at_once_and_a_crop_one_cell_thick(gl, renderer):
    c = np.array([5.5, 5.5, 5.5])
    normals = [[1, 0.3, 0], [-1, 0.2, 0.1], [0.1, 1, 0], [0, -1, 0.3], [0.2, 0, 1], [0, 0.1, -1]]
    planes = [{"point": (c - 3.5 * np.asarray(n) / np.linalg.norm(n)).tolist(), "normal": n} for n in normals]
    sc = const_scene(camera=CAM, clip_planes=planes)
    img, _ = compare(gl, renderer, constant(), sc, 2e-5, what="six planes")
    assert 0 < np.count_nonzero(img[..., 3]) < img[..., 3].size
    sc = const_scene(camera=CAM, crop={"min": [0, 4, 0], "max": [11, 5, 11]})
    img, _ = compare(gl, renderer, constant(), sc, 2e-5, what="one cell thick")
    assert img[..., 3].max() > 0.1


def test_an_isosurface_cut_open_by_a_plane_shows_the_cut_face(gl, renderer):
    vol = blob_volume()
    plane = [{"point": [9.5, 14.25, 7.6], "normal": [-1, -1, -0.5]}]  # keeps the half away from the camera
    sc = scene(
        width=40,
        height=32,
        camera=NEAR_CAM,
        transfer_function=TF,
        sample_distance=D,
        background=BG,
        mode="isosurface",
        iso_value=400,
        shading={},
        clip_planes=plane,
    )
    img = render(gl, renderer, vol, sc)
    ref = render_reference(vol.data, vol.geometry, sc, step=D / 4)
    hit, hit_ref = img[..., 3] > 0.5, ref[..., 3] > 0.5
    assert np.mean(hit != hit_ref) <= 0.01
    both = hit & hit_ref
    assert np.abs(img[both] - ref[both]).max() <= 2e-3
    # the cut face is hit: where the plane cuts the blob, rays enter above the level, at the plane
    whole = render(
        gl,
        renderer,
        vol,
        scene(
            width=40,
            height=32,
            camera=NEAR_CAM,
            transfer_function=TF,
            sample_distance=D,
            background=BG,
            mode="isosurface",
            iso_value=400,
            shading={},
        ),
    )
    assert hit.sum() > 20 and np.abs(img - whole)[both].max() > 0.05


def test_scenes_without_clipping_run_todays_program(renderer):
    vol = blob_volume()
    plain = scene(camera=CAM, transfer_function=TF)
    clipped = scene(camera=CAM, transfer_function=TF, crop=CROP)
    assert "CLIP" not in plan_variant(build_plan(plain, vol, renderer.settings))
    assert plan_variant(build_plan(clipped, vol, renderer.settings))["CLIP"] == 1
    assert math.isclose(
        build_plan(plain, vol, renderer.settings).sample_distance,
        build_plan(clipped, vol, renderer.settings).sample_distance,
    )
