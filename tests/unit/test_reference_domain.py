"""The reference renderer's v2 domain (crop, clip planes, labels) and gradient opacity, against closed forms.

Chord lengths are worked out here by hand from the ray's parameters (the conventions of
docs/api.md), so a wrong clip in the code under test cannot also be in the expectation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.api.schemas import Scene as SceneBody
from server.core.reference import render_reference
from server.core.scene import Scene
from server.volumes.model import Geometry

BG = (0.2, 0.3, 0.4)
# The oblique ray from (-10, 2, 3) along (1, 0.3, 0.2): at x it is at y = 2 + 0.3 (x + 10),
# z = 3 + 0.2 (x + 10), inside [0, 10] in y and z for every x in [0, 10];
# the chord from x = a to x = b is (b - a) |dir| long.
POS = np.array([-10.0, 2.0, 3.0])
DIR = np.array([1.0, 0.3, 0.2])
NORM = float(np.linalg.norm(DIR))


def scene(**kw) -> Scene:
    base = {
        "width": 1,
        "height": 1,
        "camera": {"position": POS.tolist(), "target": (POS + DIR).tolist(), "up": [0, 0, 1]},
        "transfer_function": {"color": [[0, 0.9, 0.5, 0.1]], "opacity": [[0, 0.3]]},
        "background": BG,
    }
    base.update(kw)
    return SceneBody.model_validate(base).to_core()


def ones(n=11):
    return np.ones((n, n, n), np.float32)


def ramp(n=11, scale=1.0):
    return np.broadcast_to(np.arange(n, dtype=np.float64) * scale, (n, n, n)).astype(np.float32)


def composite_of(length, alpha=0.3, c=(0.9, 0.5, 0.1), bg=BG):
    t = math.exp(math.log(1 - alpha) * length)
    return np.array([*(np.array(c) * (1 - t) + t * np.array(bg)), 1 - t])


PLANE_X_LE_5 = {"point": [5, 0, 0], "normal": [-2, 0, 0]}  # keeps x <= 5 (any normal length)


@pytest.mark.parametrize("step", [0.37, 1.0])
@pytest.mark.parametrize(
    "extra, a, b",
    [
        ({"crop": {"min": [2, 0, 0], "max": [8, 10, 10]}}, 2, 8),
        ({"clip_planes": [PLANE_X_LE_5]}, 0, 5),
        ({"crop": {"min": [2, 0, 0], "max": [10, 10, 10]}, "clip_planes": [PLANE_X_LE_5]}, 2, 5),
    ],
)
def test_constant_field_in_a_clipped_box_is_beer_lambert_over_the_clipped_chord(step, extra, a, b):
    img = render_reference(ones(), Geometry(), scene(**extra), step=step)[0, 0]
    np.testing.assert_allclose(img, composite_of((b - a) * NORM), atol=1e-12)


@pytest.mark.parametrize("mode, want", [("mip", 5.0), ("minip", 2.0), ("average", 3.5)])
def test_linear_field_extremes_and_mean_over_the_clipped_chord(mode, want):
    tf = {"color": [[0, 0, 0, 0], [10, 1, 1, 1]], "opacity": [[0, 0], [10, 1]]}
    sc = scene(
        mode=mode,
        transfer_function=tf,
        crop={"min": [2, 0, 0], "max": [10, 10, 10]},
        clip_planes=[PLANE_X_LE_5],
    )
    img = render_reference(ramp(), Geometry(), sc, step=0.3)[0, 0]
    a = want / 10
    np.testing.assert_allclose(
        img, [a * a + (1 - a) * BG[0], a * a + (1 - a) * BG[1], a * a + (1 - a) * BG[2], a], atol=1e-9
    )


def test_isosurface_cut_open_by_a_plane_hits_the_cut_face():
    # v = i: the surface v = 3.5 sits at x = 3.5; the plane keeps x >= 6, so the ray enters at x = 6 with
    # v = 6 >= 3.5 there: the cut face is the hit, coloured c(iso)
    tf = {"color": [[0, 0.1, 0.2, 0.3], [10, 0.1, 0.2, 0.3]], "opacity": [[0, 1]]}
    sc = scene(
        mode="isosurface",
        iso_value=3.5,
        transfer_function=tf,
        clip_planes=[{"point": [6, 0, 0], "normal": [1, 0, 0]}],
    )
    img = render_reference(ramp(), Geometry(), sc, step=0.3)[0, 0]
    np.testing.assert_allclose(img, [0.1, 0.2, 0.3, 1.0], atol=1e-12)
    # a plane keeping x <= 3 cuts the surface away: nothing is hit
    sc = scene(
        mode="isosurface",
        iso_value=3.5,
        transfer_function=tf,
        clip_planes=[PLANE_X_LE_5 | {"point": [3, 0, 0]}],
    )
    assert render_reference(ramp(), Geometry(), sc, step=0.3)[0, 0].tolist() == [*BG, 0.0]


def test_a_plane_through_the_camera_inside_the_volume_integrates_from_the_eye():
    sc = scene(
        camera={"position": [5, 5, 5], "target": [9, 5, 5], "up": [0, 0, 1]},
        clip_planes=[{"point": [5, 5, 5], "normal": [1, 0, 0]}],
    )
    np.testing.assert_allclose(
        render_reference(ones(), Geometry(), sc, step=0.3)[0, 0], composite_of(5), atol=1e-12
    )
    sc = scene(
        camera={"position": [5, 5, 5], "target": [9, 5, 5], "up": [0, 0, 1]},
        clip_planes=[{"point": [5, 5, 5], "normal": [-1, 0, 0]}],
    )  # keeps what is behind the eye
    assert render_reference(ones(), Geometry(), sc, step=0.3)[0, 0].tolist() == [*BG, 0.0]


def test_a_crop_one_cell_thick_and_a_plane_parallel_to_the_ray():
    sc = scene(crop={"min": [4, 0, 0], "max": [5, 10, 10]})
    np.testing.assert_allclose(
        render_reference(ones(), Geometry(), sc, step=0.3)[0, 0], composite_of(NORM), atol=1e-12
    )
    # a plane containing the ray's direction: kept whole on its inner side, dropped whole on the other
    n = np.cross(DIR, [0, 0, 1.0])
    for side, want in ((1.0, composite_of(10 * NORM)), (-1.0, np.array([*BG, 0.0]))):
        sc = scene(clip_planes=[{"point": (POS - side * n).tolist(), "normal": n.tolist()}])
        np.testing.assert_allclose(render_reference(ones(), Geometry(), sc, step=0.3)[0, 0], want, atol=1e-12)


# A label volume with its own, coarser geometry: 3 x 3 x 3 samples, spacing (2, 10, 10), origin (0, -5, -5):
# its box is x in [0, 4], y and z in [-5, 15]. Nearest samples along x: i = 0 for x < 1, 1 for x in [1, 3),
# 2 for x in [3, 4]; outside the box the label is 0.
LABEL_GEOM = Geometry(spacing=(2.0, 10.0, 10.0), origin=(0.0, -5.0, -5.0))


def label_volume(per_i=(1, 2, 0)) -> np.ndarray:
    return np.broadcast_to(np.asarray(per_i, np.uint8), (3, 3, 3)).copy()


def with_labels(segments, **kw):
    return scene(labels={"volume_id": "x", "segments": segments}, **kw)


def test_a_mask_removes_its_stretch_and_a_segment_replaces_the_tf_there():
    lab = (label_volume(), LABEL_GEOM)
    sc = with_labels([{"label": 2, "color": [0, 0, 0], "opacity": 0}])  # x in [1, 3) gone
    img = render_reference(ones(), Geometry(), sc, step=0.37, labels=lab)[0, 0]
    np.testing.assert_allclose(img, composite_of(8 * NORM), atol=1e-12)
    # label 1 (x in [0, 1)) drawn red with opacity 0.6, the rest with the TF: front to back
    sc = with_labels([{"label": 1, "color": [1, 0, 0], "opacity": 0.6}])
    img = render_reference(ones(), Geometry(), sc, step=0.37, labels=lab)[0, 0]
    t1 = 0.4**NORM
    rest = composite_of(9 * NORM, bg=(0, 0, 0))
    want_rgb = np.array([1, 0, 0]) * (1 - t1) + t1 * (rest[:3] + (1 - rest[3]) * np.array(BG))
    np.testing.assert_allclose(img[:3], want_rgb, atol=1e-12)
    assert img[3] == pytest.approx(1 - t1 * (1 - rest[3]), abs=1e-12)


def test_label_zero_applies_outside_the_label_box_and_a_mask_can_hide_everything():
    lab = (label_volume(), LABEL_GEOM)
    sc = with_labels([{"label": 0, "color": [0, 0, 0], "opacity": 0}])  # x in [3, 10] gone
    img = render_reference(ones(), Geometry(), sc, step=0.37, labels=lab)[0, 0]
    np.testing.assert_allclose(img, composite_of(3 * NORM), atol=1e-12)
    hide = [{"label": v, "color": [0, 0, 0], "opacity": 0} for v in (0, 1, 2)]
    for mode in ("composite", "mip", "average", "isosurface"):
        sc = with_labels(hide, mode=mode, iso_value=0.5)
        assert render_reference(ones(), Geometry(), sc, step=0.37, labels=lab)[0, 0].tolist() == [*BG, 0.0]


def test_isosurface_at_the_end_of_a_masked_stretch_hits_there_in_the_segment_colour():
    lab = (label_volume(), LABEL_GEOM)
    tf = {"color": [[0, 0.5, 0.5, 0.5]], "opacity": [[0, 1]]}
    sc = with_labels(
        [{"label": 1, "color": [0, 0, 0], "opacity": 0}, {"label": 2, "color": [0, 1, 0], "opacity": 1}],
        mode="isosurface",
        iso_value=0.5,
        transfer_function=tf,
    )
    img = render_reference(ones(), Geometry(), sc, step=0.37, labels=lab)[0, 0]
    assert img.tolist() == [0.0, 1.0, 0.0, 1.0]


def test_gradient_opacity_on_anisotropic_oblique_data_scales_alpha_by_g_of_the_gradient():
    # v = a . x (world), sampled on a rotated anisotropic grid: trilinear reconstruction is exact, and
    # |grad v| = |a| = 5 everywhere; G(5) = 0.25 on [[1, 0], [17, 1]]
    c, s = math.cos(0.5), math.sin(0.5)
    geom = Geometry(
        spacing=(0.7, 1.3, 0.9),
        origin=(-1.0, -2.0, 0.5),
        direction=((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)),
    )
    k, j, i = np.mgrid[0:12, 0:12, 0:12]
    world = geom.index_to_world(np.stack([i, j, k], -1).reshape(-1, 3).astype(float)).reshape(12, 12, 12, 3)
    data = (world @ np.array([3.0, 0.0, 4.0])).astype(np.float64)
    cam = {"position": [-20, 3, 5], "target": [0, 3.2, 5.1], "up": [0, 0, 1]}
    base = scene(camera=cam, transfer_function={"color": [[0, 0.9, 0.5, 0.1]], "opacity": [[0, 0.4]]})
    sc = scene(
        camera=cam,
        transfer_function={"color": [[0, 0.9, 0.5, 0.1]], "opacity": [[0, 0.4]]},
        gradient_opacity=[[1, 0], [17, 1]],
    )
    plain = render_reference(data, geom, base, step=0.2)[0, 0]
    got = render_reference(data, geom, sc, step=0.2)[0, 0]
    # same chord L: 1 - T = 1 - (1 - alpha)^L, so L = ln(1 - A) / ln(1 - alpha)
    length = math.log(1 - plain[3]) / math.log(0.6)
    assert length > 5
    want = composite_of(length, alpha=0.1)
    np.testing.assert_allclose(got, want, atol=1e-9)
