"""The reference renderer's shadows (`light.shadows`): closed forms and the convergence of T_L."""

from __future__ import annotations

import numpy as np
import pytest

from server.api.schemas import Scene as SceneBody
from server.core.reference import render_reference
from server.core.reference_rays import camera_rays
from server.volumes.model import Geometry

GEOMETRY = Geometry(spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0),
                    direction=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
N = 12
SHADING = {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 8}
COLOR = (0.8, 0.6, 0.4)
ALPHA = 0.2  # per unit distance: sigma = -ln(0.8)
SIGMA = -np.log1p(-ALPHA)
# orthographic, looking along +y: each pixel's ray runs at one world x (right = +x)
CAM = {"position": [5.5, -30.0, 5.5], "target": [5.5, 0.0, 5.5], "up": [0, 0, 1],
       "projection": "orthographic", "ortho_height": 13.0}


def ramp() -> np.ndarray:
    """v = x (index i = world x): the normal is -x everywhere, |N.L| = 1 for a light along x."""
    return np.broadcast_to(np.arange(N, dtype=np.float64)[None, None, :], (N, N, N)).copy()


def body(**kw):
    b = {"width": 16, "height": 16, "camera": CAM, "shading": SHADING,
         "transfer_function": {"color": [[0, *COLOR]], "opacity": [[0, ALPHA]]},
         "light": {"direction": [-1.0, 0.0, 0.0], "shadows": True}}  # L = +x: shadows grow towards low x
    b.update(kw)
    return SceneBody.model_validate(b).to_core()


def shaded(t_l, half_cos):
    a, d, s, p = (SHADING[k] for k in ("ambient", "diffuse", "specular", "shininess"))
    return np.minimum(np.asarray(COLOR) * (a + d * t_l[:, None]) + (s * t_l * half_cos**p)[:, None], 1.0)


def pixel_x(sc) -> np.ndarray:
    rows, cols = np.meshgrid(np.arange(sc.height), np.arange(sc.width), indexing="ij")
    o, _d = camera_rays(sc, rows.ravel(), cols.ravel())
    return o[:, 0].reshape(sc.height, sc.width)


H_COS = abs(np.array([-1.0, 0, 0]) @ (np.array([1.0, 0, 0]) + np.array([0, -1.0, 0])) / np.sqrt(2))


@pytest.mark.parametrize("planes, far",
                         [([], N - 1.0), ([{"point": [7.25, 0, 0], "normal": [-1, 0, 0]}], 7.25)])
def test_a_homogeneous_slab_casts_exp_of_its_depth_towards_the_light(planes, far):
    sc = body(clip_planes=planes)
    img = render_reference(ramp(), GEOMETRY, sc)
    x = pixel_x(sc)
    lit = img[..., 3] > 0.05
    assert lit.sum() > 50
    t_l = np.exp(-SIGMA * (far - x[lit]))  # the half-line towards +x leaves the domain at x = far
    want = shaded(t_l, H_COS)
    got = img[lit][:, :3] / img[lit][:, 3:]  # constant colour along each ray: rgb = colour * alpha
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)
    assert want[:, 0].max() - want[:, 0].min() > 0.1  # the shadow varies across the image


def test_a_mask_removes_its_extinction_from_the_shadow():
    labels = np.zeros((N, N, N), np.uint8)
    labels[:, :, 8:] = 1  # x >= 7.5 is masked: no extinction there
    sc = body(labels={"volume_id": "0123456789abcdef", "segments": [{"label": 1, "opacity": 0}]})
    img = render_reference(ramp(), GEOMETRY, sc, labels=(labels, GEOMETRY))
    x = pixel_x(sc)
    lit = (img[..., 3] > 0.05) & (x < 7.0)
    t_l = np.exp(-SIGMA * (7.5 - x[lit]))
    np.testing.assert_allclose(img[lit][:, :3] / img[lit][:, 3:], shaded(t_l, H_COS), rtol=0, atol=1e-10)


def test_the_ambient_term_is_not_shadowed_and_the_light_from_the_other_side_is_free():
    # L = -x: the half-line towards low x; with the light the other way each point sees x + ... instead
    sc = body(light={"direction": [1.0, 0.0, 0.0], "shadows": True})
    img = render_reference(ramp(), GEOMETRY, sc)
    x = pixel_x(sc)
    lit = img[..., 3] > 0.05
    t_l = np.exp(-SIGMA * x[lit])
    h = abs(np.array([-1.0, 0, 0]) @ (np.array([-1.0, 0, 0]) + np.array([0, -1.0, 0])) / np.sqrt(2))
    np.testing.assert_allclose(img[lit][:, :3] / img[lit][:, 3:], shaded(t_l, h), rtol=0, atol=1e-10)


def blob() -> np.ndarray:
    k, j, i = np.mgrid[0:N, 0:N, 0:N].astype(np.float64)
    return 1000 * np.exp(-((i - 6) ** 2 + (j - 5) ** 2 + (k - 6.5) ** 2) / 10.0)


def test_the_transmittance_converges_at_second_order_as_its_step_shrinks():
    sc = body(camera={"position": [30, -20, 25], "target": [5.5, 5.5, 5.5], "up": [0, 0, 1], "fov_deg": 35},
              transfer_function={"color": [[0, 1, 0.7, 0.4], [1000, 1, 1, 1]],
                                 "opacity": [[0, 0], [150, 0], [1000, 0.6]]},
              light={"direction": [-0.4, 1.0, -0.7], "shadows": True})
    imgs = [render_reference(blob(), GEOMETRY, sc, step=0.1, shadow_step=h) for h in (0.4, 0.2, 0.1, 0.05)]
    diffs = [np.abs(a - b).max() for a, b in zip(imgs, imgs[1:])]
    assert diffs[0] > 1e-4  # the shadow is there
    assert diffs[1] < diffs[0] / 3 and diffs[2] < diffs[1] / 3, diffs  # ~4x per halving
    assert diffs[2] < 1e-4  # the reference's default shadow step (its step) is far below the GL targets


def test_isosurface_shadow_is_zero_when_the_half_line_meets_the_level():
    iso = {"mode": "isosurface", "iso_value": 5.0,
           "camera": {"position": [-30, 5.5, 5.5], "target": [5.5, 5.5, 5.5], "up": [0, 0, 1], "fov_deg": 20}}
    a, d, s = SHADING["ambient"], SHADING["diffuse"], SHADING["specular"]
    for direction, want_lit in (([-1.0, 0, 0], False), ([1.0, 0, 0], True)):
        sc = body(**iso, light={"direction": direction, "shadows": True})
        img = render_reference(ramp(), GEOMETRY, sc)
        hit = img[..., 3] == 1
        assert hit.sum() > 30
        c = np.asarray(COLOR)
        # the hit at x = 5 faces the camera (L = V = -x when lit: |N.L| = |N.H| = 1); towards +x v > 5
        # (blocked: the ambient term only), towards -x v < 5 (free)
        want = np.minimum(c * (a + d) + s, 1.0) if want_lit else c * a
        np.testing.assert_allclose(img[hit][:, :3], np.broadcast_to(want, (hit.sum(), 3)), rtol=0, atol=1e-9)


def test_shadows_need_shading_in_the_modes_that_shade():
    with pytest.raises(ValueError, match="light.shadows needs shading"):
        body(shading=None)
    body(shading=None, mode="mip")  # ignored there
