"""Picking (server/core/pick.py) against closed forms: where 1 - T reaches 1/2, the surface, the extreme."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.api.schemas import Scene as SceneBody
from server.core.pick import pick
from server.volumes.model import Geometry

SIGMA = -math.log(1 - 0.3)
HALF = math.log(2) / SIGMA  # depth into homogeneous material where 1 - T = 1/2


def scene(**kw):
    base = {
        "width": 1,
        "height": 1,
        "camera": {"position": [-10, 5, 5], "target": [0, 5, 5], "up": [0, 0, 1]},
        "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.3]]},
    }
    base.update(kw)
    return SceneBody.model_validate(base).to_core()


def ones():
    return np.ones((11, 11, 11), np.float32)


def ramp():
    return np.broadcast_to(np.arange(11, dtype=np.float32), (11, 11, 11)).copy()


CENTRE = [[0.5, 0.5]]


@pytest.mark.parametrize("step", [0.5, 0.37, 3.0])
def test_composite_picks_where_half_the_light_is_gone(step):
    (p,) = pick(ones(), Geometry(), scene(), CENTRE, step)
    assert p["hit"] and p["distance"] == pytest.approx(10 + HALF, abs=1e-9)
    np.testing.assert_allclose(p["world"], [HALF, 5, 5], atol=1e-9)
    assert p["value"] == 1.0 and p["label"] is None
    (p,) = pick(ones(), Geometry(), scene(crop={"min": [2, 0, 0], "max": [10, 10, 10]}), CENTRE, step)
    assert p["distance"] == pytest.approx(12 + HALF, abs=1e-9)


def test_composite_pick_carries_the_depth_across_a_masked_stretch_and_reports_the_label():
    # labels per x: 0 on [0, 1), 7 on [1, 3), 0 beyond (a label volume of unit spacing along x)
    lab = np.zeros((11, 11, 11), np.uint8)
    lab[:, :, 1:3] = 7  # samples i = 1, 2: nearest for x in [0.5, 2.5)
    masked = scene(labels={"volume_id": "l", "segments": [{"label": 7, "color": [0, 0, 0], "opacity": 0}]})
    (p,) = pick(ones(), Geometry(), masked, CENTRE, 0.4, labels=(lab, Geometry()))
    # depth 0.5 sigma before the mask, the rest after x = 2.5
    want = 2.5 + (math.log(2) - 0.5 * SIGMA) / SIGMA
    assert p["distance"] == pytest.approx(10 + want, abs=1e-9)
    assert p["label"] == 0.0
    shown = scene(labels={"volume_id": "l", "segments": [{"label": 7, "color": [1, 0, 0], "opacity": 0.9}]})
    (p,) = pick(ones(), Geometry(), shown, CENTRE, 0.4, labels=(lab, Geometry()))
    s7 = -math.log(0.1)
    assert p["distance"] == pytest.approx(10 + 0.5 + (math.log(2) - 0.5 * SIGMA) / s7, abs=1e-9)
    assert p["label"] == 7.0


def test_isosurface_mip_minip_average_and_misses():
    tf = {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [10, 1]]}
    (p,) = pick(
        ramp(), Geometry(), scene(mode="isosurface", iso_value=3.5, transfer_function=tf), CENTRE, 0.3
    )
    assert p["distance"] == pytest.approx(13.5, abs=1e-9) and p["value"] == pytest.approx(3.5, abs=1e-9)
    plane = [{"point": [5, 0, 0], "normal": [-1, 0, 0]}]
    (p,) = pick(ramp(), Geometry(), scene(mode="mip", transfer_function=tf, clip_planes=plane), CENTRE, 0.3)
    assert p["distance"] == pytest.approx(15, abs=1e-9) and p["value"] == pytest.approx(5, abs=1e-9)
    crop = {"min": [2, 0, 0], "max": [10, 10, 10]}
    (p,) = pick(ramp(), Geometry(), scene(mode="minip", transfer_function=tf, crop=crop), CENTRE, 0.3)
    assert p["distance"] == pytest.approx(12, abs=1e-9) and p["value"] == pytest.approx(2, abs=1e-9)
    (p,) = pick(ramp(), Geometry(), scene(mode="average", transfer_function=tf), CENTRE, 0.3)
    assert p == {"hit": False, "world": None, "distance": None, "value": None, "label": None}
    # off the volume, and an all-transparent TF: nothing reaches 1/2
    wide = scene(
        width=100,
        height=100,
        camera={"position": [-10, 5, 5], "target": [0, 5, 5], "up": [0, 0, 1], "fov_deg": 120},
    )
    far, centre = pick(ones(), Geometry(), wide, [[0, 0], [50, 50]], 0.3)
    assert not far["hit"] and centre["hit"]  # the corner ray passes 17 units beside the volume's face
    clear = scene(transfer_function={"color": [[0, 1, 1, 1]], "opacity": [[0, 0]]})
    assert not pick(ones(), Geometry(), clear, CENTRE, 0.3)[0]["hit"]


def test_pixel_coordinates_follow_the_camera_formula_without_the_half_pixel():
    # orthographic, 10 world units tall over 10 rows: image point (col, row) looks at
    # y = 5 - (2 col / 10 - 1) 5 ... right = forward x up = x cross z = -y; up = z
    sc = scene(
        width=10,
        height=10,
        mode="isosurface",
        iso_value=0.5,
        camera={
            "position": [-10, 5, 5],
            "target": [0, 5, 5],
            "up": [0, 0, 1],
            "projection": "orthographic",
            "ortho_height": 10,
        },
        transfer_function={"color": [[0, 1, 1, 1]], "opacity": [[0, 1]]},
    )
    got = pick(ones(), Geometry(), sc, [[2.0, 7.0], [5, 5]], 0.3)
    np.testing.assert_allclose(
        got[0]["world"], [0, 5 - (2 * 2 / 10 - 1) * 5, 5 + (1 - 2 * 7 / 10) * 5], atol=1e-9
    )
    np.testing.assert_allclose(got[1]["world"], [0, 5, 5], atol=1e-9)
