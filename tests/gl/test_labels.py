"""The GL renderer's segmentations (LABELS) against the float64 reference and closed forms.

The label volume has its own oblique geometry and a coarser spacing than the rendered volume. The reference
cuts rays exactly at the label cells' faces (server/core/domain.py); the GL samples the label at its
samples, so where the label changes between two samples it is off by up to one sample distance of
material: with D = 0.1 and segment opacities <= 0.5 a crossing costs at most sigma D ~ 0.07 of optical
depth, a few crossings per ray. Hence the tolerances: RMSE 5e-3 and max 4e-2 on composite (vs 5e-4 without
labels), hit masks agreeing on 98 % of the pixels for isosurfaces, and exact results where no label
boundary is involved (a mask over everything, a label volume wholly containing the volume).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.core.reference import render_reference
from server.render.binding import plan_variant
from server.render.plan import build_plan
from tests.gl.helpers import scene, volume
from tests.gl.test_vs_reference import BG, CAM, NEAR_CAM, TF, D, blob_volume

C, S = math.cos(math.radians(30)), math.sin(math.radians(30))
OBLIQUE = ((C, -S, 0.0), (S, C, 0.0), (0.0, 0.0, 1.0))


def label_volume():
    """8^3 labels, spacing 2.5 mm, rotated 30 degrees about z: 1 in a ball, 2 in a slab, 0 elsewhere."""
    k, j, i = np.mgrid[0:8, 0:8, 0:8]
    lab = np.zeros((8, 8, 8), np.uint8)
    lab[(i - 4) ** 2 + (j - 3) ** 2 + (k - 2) ** 2 <= 5] = 1
    lab[:, :, 6:] = 2
    return volume(lab, spacing=(2.5, 2.5, 2.5), origin=(6, -2, -1), direction=OBLIQUE)


def draw(gl, renderer, vol, labels, sc):
    plan = build_plan(sc, vol, renderer.settings, labels)
    image, _ = gl.call(lambda ctx: renderer.render(vol, plan), timeout=120)
    return image.astype(np.float64), plan


def reference(vol, labels, sc, step=None):
    return render_reference(
        vol.data, vol.geometry, sc, step=step or D / 4, labels=(labels.data, labels.geometry)
    )


def segs(*looks):
    return {"volume_id": "l", "segments": [{"label": lab, "color": c, "opacity": a} for lab, c, a in looks]}


COMPOSITE_CASES = {
    "colours": segs((1, [1, 0, 0], 0.5), (2, [0, 1, 0], 0.2)),
    "mask": segs((2, [0, 0, 0], 0)),
    "mask-outside": segs((0, [0, 0, 0], 0), (1, [0, 0, 1], 0.3)),
}


@pytest.mark.parametrize("case", COMPOSITE_CASES)
@pytest.mark.parametrize("shading", [None, {}])
def test_composite_with_segments_matches_the_reference(gl, renderer, case, shading):
    vol, lab = blob_volume(), label_volume()
    sc = scene(
        width=24,
        height=20,
        camera=CAM,
        transfer_function=TF,
        sample_distance=D,
        background=BG,
        shading=shading,
        labels=COMPOSITE_CASES[case],
    )
    img, plan = draw(gl, renderer, vol, lab, sc)
    ref = reference(vol, lab, sc)
    err = np.abs(img - ref)
    assert np.sqrt(np.mean(err**2)) <= 5e-3 and err.max() <= 4e-2, (err.max(), np.sqrt(np.mean(err**2)))
    plain = render_reference(
        vol.data,
        vol.geometry,
        scene(
            width=24,
            height=20,
            camera=CAM,
            transfer_function=TF,
            sample_distance=D,
            background=BG,
            shading=shading,
        ),
        step=D / 4,
    )
    assert np.abs(ref - plain).max() > 0.05  # the segments changed the frame
    assert plan_variant(plan)["LABELS"] == 1


@pytest.mark.parametrize("mode", ["mip", "minip", "average"])
def test_masks_in_mip_minip_average(gl, renderer, mode):
    vol, lab = blob_volume(), label_volume()
    tf = {"color": TF["color"], "opacity": [[0, 0], [1000, 1]]}
    sc = scene(
        width=24,
        height=20,
        camera=CAM,
        transfer_function=tf,
        sample_distance=D,
        background=BG,
        mode=mode,
        labels=segs((1, [0, 0, 0], 0), (2, [1, 1, 1], 0.5)),
    )  # only masks act here
    img, _ = draw(gl, renderer, vol, lab, sc)
    ref = reference(vol, lab, sc)
    err = np.abs(img - ref)
    assert np.sqrt(np.mean(err**2)) <= 5e-3 and err.max() <= 4e-2, (err.max(), np.sqrt(np.mean(err**2)))


def test_an_isosurface_with_a_mask_and_a_segment_colour(gl, renderer):
    vol, lab = blob_volume(), label_volume()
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
        labels=segs((1, [0, 0, 0], 0), (2, [0, 1, 0], 1)),
    )
    img, _ = draw(gl, renderer, vol, lab, sc)
    ref = reference(vol, lab, sc)
    hit, hit_ref = img[..., 3] > 0.5, ref[..., 3] > 0.5
    assert np.mean(hit != hit_ref) <= 0.02
    green = (ref[..., 1] > 0.3) & (ref[..., 0] < 0.05) & hit_ref
    assert green.sum() > 10 and np.mean((img[..., 1] > 0.3)[green] & (img[..., 0] < 0.05)[green]) > 0.9


@pytest.mark.parametrize("mode", ["composite", "mip", "minip", "average", "isosurface"])
def test_a_mask_that_hides_everything_leaves_the_background(gl, renderer, mode):
    vol, lab = blob_volume(), label_volume()
    sc = scene(
        width=16,
        height=12,
        camera=CAM,
        transfer_function=TF,
        sample_distance=D,
        background=BG,
        mode=mode,
        iso_value=10,
        labels=segs(*[(v, [1, 1, 1], 0) for v in (0, 1, 2)]),
    )
    img, _ = draw(gl, renderer, vol, lab, sc)
    assert np.all(img[..., 3] == 0)
    np.testing.assert_allclose(img[..., :3], np.broadcast_to(BG, img[..., :3].shape), atol=1e-6)


def test_a_label_volume_containing_the_volume_gives_the_segment_in_closed_form(gl, renderer):
    # constant data, every sample labelled 5 (a label volume whose box holds the volume): the segment's
    # colour and opacity replace the TF everywhere, Beer-Lambert over each ray's chord
    vol = volume(np.ones((10, 10, 10), np.float32))
    origin = np.array([4.5, 4.5, 4.5]) - np.asarray(OBLIQUE) @ np.array([10.0, 10.0, 10.0])  # centred on it
    lab = volume(np.full((3, 3, 3), 5, np.int16), spacing=(10, 10, 10), origin=origin, direction=OBLIQUE)
    cam = {
        "position": [4.5, 4.5, -20],
        "target": [4.5, 4.5, 4.5],
        "up": [0, 1, 0],
        "projection": "orthographic",
        "ortho_height": 6,
    }
    sc = scene(
        width=8,
        height=8,
        camera=cam,
        transfer_function={"color": [[0, 1, 1, 1]], "opacity": [[0, 0.9]]},
        sample_distance=0.3,
        labels=segs((5, [0.2, 0.4, 0.6], 0.3)),
    )
    # the rotated label box must cover the whole volume for the closed form
    corners = vol.geometry.index_to_world(
        np.array([[a, b, c] for a in (0, 9) for b in (0, 9) for c in (0, 9)])
    )
    q = lab.geometry.world_to_index(corners)
    assert np.all(q >= 0) and np.all(q <= 2)
    img, _ = draw(gl, renderer, vol, lab, sc)
    t = 0.7**9
    np.testing.assert_allclose(img[..., 3], 1 - t, atol=2e-6)
    np.testing.assert_allclose(
        img[..., :3], np.broadcast_to(np.array([0.2, 0.4, 0.6]) * (1 - t), (8, 8, 3)), atol=2e-6
    )


def test_scenes_without_labels_run_todays_program(renderer):
    vol = blob_volume()
    assert "LABELS" not in plan_variant(
        build_plan(scene(camera=CAM, transfer_function=TF), vol, renderer.settings)
    )
