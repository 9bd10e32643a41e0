"""The reference renderer's v2 directional light (`light`, shadows off) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.api.schemas import Scene as SceneBody
from server.core.reference import render_reference
from server.core.reference_rays import camera_basis
from server.volumes.model import Geometry

A = np.array([3.0, -1.0, 4.0])  # v = A . x + 100 (world): trilinear reconstruction is exact, N = -A / |A|
SHADING = {"ambient": 0.15, "diffuse": 0.6, "specular": 0.45, "shininess": 9}
CAM = {"position": [-25, 4, 6], "target": [3, 4.5, 6.2], "up": [0, 0, 1], "fov_deg": 30}
COLOR = (0.9, 0.5, 0.1)


def linear_field():
    """A rotated anisotropic grid sampling v = A . x + 100 exactly."""
    c, s = math.cos(0.5), math.sin(0.5)
    geometry = Geometry(spacing=(0.7, 1.3, 0.9), origin=(-1.0, -2.0, 0.5),
                        direction=((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))
    k, j, i = np.mgrid[0:14, 0:14, 0:14]
    world = geometry.index_to_world(np.stack([i, j, k], -1).reshape(-1, 3).astype(float))
    return (world @ A + 100).reshape(14, 14, 14), geometry


def closed_form(direction, color=COLOR) -> np.ndarray:
    """The contract's shaded colour of the constant normal N = -A / |A| under `direction` (None: the
    headlight)."""
    n = -A / np.linalg.norm(A)
    v = -camera_basis(SceneBody.model_validate(body(None)).to_core().camera)[0]
    if direction is None:
        light = half = v
    else:
        light = -np.asarray(direction, float) / np.linalg.norm(direction)
        half = light + v
        half = half / np.linalg.norm(half) if np.linalg.norm(half) > 1e-12 else light
    a, d, s, p = (SHADING[k] for k in ("ambient", "diffuse", "specular", "shininess"))
    return np.minimum(np.asarray(color) * (a + d * abs(n @ light)) + s * abs(n @ half) ** p, 1.0)


def body(direction, **kw):
    b = {"width": 12, "height": 10, "camera": CAM, "shading": SHADING,
         "transfer_function": {"color": [[0, *COLOR]], "opacity": [[0, 0.3]]}}
    if direction is not None:
        b["light"] = {"direction": list(direction)}
    b.update(kw)
    return b


FWD = (28.0, 0.5, 0.2)  # the camera's forward (unnormalised)
DIRECTIONS = [
    (1.0, 2.0, -0.5),  # oblique
    FWD,  # from behind the camera: L = V = H, the headlight's picture
    tuple(-c for c in FWD),  # straight at the camera: L = -V, H taken as L
    (0.0, 0.0, -1.0),  # from above, parallel to the grid's k faces
    (0.0, 1.0, 0.0),  # grazing: perpendicular to the view
]


@pytest.mark.parametrize("direction", DIRECTIONS)
@pytest.mark.parametrize("mode", ["composite", "isosurface"])
def test_directional_light_on_a_linear_field_is_the_closed_form(direction, mode):
    data, geometry = linear_field()
    extra = {"mode": "isosurface", "iso_value": 105.0} if mode == "isosurface" else {}
    sc = SceneBody.model_validate(body(direction, **extra)).to_core()
    img = render_reference(data, geometry, sc)
    want = closed_form(direction)
    lit = img[..., 3] > 0.05
    assert lit.sum() > 30 and (~lit).sum() > 0  # not vacuous
    # composite with constant colour and extinction over black: rgb = shaded * alpha exactly
    got = img[lit][:, :3] / img[lit][:, 3:]
    np.testing.assert_allclose(got, np.broadcast_to(want, got.shape), rtol=0, atol=1e-12)


def test_light_from_behind_the_camera_is_the_headlight():
    data, geometry = linear_field()
    head = render_reference(data, geometry, SceneBody.model_validate(body(None)).to_core())
    behind = render_reference(data, geometry, SceneBody.model_validate(body(FWD)).to_core())
    np.testing.assert_allclose(behind, head, rtol=0, atol=1e-12)


def test_a_different_light_changes_the_picture():
    data, geometry = linear_field()
    head = render_reference(data, geometry, SceneBody.model_validate(body(None)).to_core())
    side = render_reference(data, geometry, SceneBody.model_validate(body(DIRECTIONS[0])).to_core())
    assert np.abs(head - side).max() > 0.05


@pytest.mark.parametrize("mode", ["mip", "minip", "average"])
def test_light_is_ignored_where_nothing_is_shaded(mode):
    data, geometry = linear_field()
    a = render_reference(data, geometry, SceneBody.model_validate(body(None, mode=mode)).to_core())
    b = render_reference(data, geometry, SceneBody.model_validate(body(DIRECTIONS[0], mode=mode)).to_core())
    np.testing.assert_array_equal(a, b)
