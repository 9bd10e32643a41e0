"""The GL renderer's gradient opacity (GRADIENT_OPACITY) against closed forms and the float64 reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.render.binding import plan_variant
from server.render.plan import build_plan
from tests.gl.helpers import render, scene, volume
from tests.gl.test_vs_reference import BG, CAM, TF, D, blob_volume, compare


def rotated_linear_field():
    """v = a . x (world) on a rotated anisotropic grid: trilinear reconstruction is exact and
    |grad v| = |a|."""
    c, s = math.cos(0.5), math.sin(0.5)
    direction = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    vol = volume(
        np.zeros((14, 14, 14), np.float32), spacing=(0.7, 1.3, 0.9), origin=(-1, -2, 0.5), direction=direction
    )
    k, j, i = np.mgrid[0:14, 0:14, 0:14]
    world = vol.geometry.index_to_world(np.stack([i, j, k], -1).reshape(-1, 3).astype(float))
    data = (world @ np.array([3.0, 0.0, 4.0]) + 100).reshape(14, 14, 14).astype(np.float32)
    return volume(data, spacing=(0.7, 1.3, 0.9), origin=(-1, -2, 0.5), direction=direction)


@pytest.mark.parametrize("shading", [None, {}])
def test_gradient_opacity_on_anisotropic_oblique_data_is_alpha_times_g(gl, renderer, shading):
    # |grad v| = 5 everywhere; G(5) = 0.25 on [[1, 0], [17, 1]]; alpha 0.4 -> 0.1 at every point
    vol = rotated_linear_field()
    cam = {"position": [-25, 4, 6], "target": [3, 4.5, 6.2], "up": [0, 0, 1], "fov_deg": 30}
    tf = lambda a: {"color": [[0, 0.9, 0.5, 0.1]], "opacity": [[0, a]]}  # noqa: E731
    with_g = scene(
        width=20,
        height=16,
        camera=cam,
        transfer_function=tf(0.4),
        sample_distance=0.2,
        gradient_opacity=[[1, 0], [17, 1]],
        shading=shading,
        background=BG,
    )
    plain = scene(
        width=20,
        height=16,
        camera=cam,
        transfer_function=tf(0.1),
        sample_distance=0.2,
        shading=shading,
        background=BG,
    )
    a, b = render(gl, renderer, vol, with_g), render(gl, renderer, vol, plain)
    assert b[..., 3].max() > 0.3
    assert np.abs(a - b).max() < 2e-5
    assert "GRADIENT_OPACITY" in plan_variant(build_plan(with_g, vol, renderer.settings))


@pytest.mark.parametrize("shading", [None, {}])
def test_gradient_opacity_on_a_curved_field_matches_the_reference(gl, renderer, shading):
    # G suppresses the flat middle of the blob and keeps its flanks; the gradient jumps at cell faces, so
    # the integrand is discontinuous there and both schemes are first order: 3e-3, as shaded composites
    sc = scene(
        width=24,
        height=20,
        camera=CAM,
        transfer_function=TF,
        sample_distance=D,
        background=BG,
        gradient_opacity=[[0, 0], [150, 0.2], [400, 1]],
        shading=shading,
    )
    img, _ = compare(gl, renderer, blob_volume(), sc, 3e-3, what="gradient opacity")
    plain = render(
        gl,
        renderer,
        blob_volume(),
        scene(
            width=24,
            height=20,
            camera=CAM,
            transfer_function=TF,
            sample_distance=D,
            background=BG,
            shading=shading,
        ),
    )
    assert np.abs(img - plain).max() > 0.02


def test_gradient_opacity_is_ignored_outside_composite_and_forces_the_trapezoid(renderer):
    vol = blob_volume()
    sharp = {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [500, 0], [500, 0.5]]}
    mip = scene(camera=CAM, transfer_function=TF, mode="mip", gradient_opacity=[[0, 0]])
    assert "GRADIENT_OPACITY" not in plan_variant(build_plan(mip, vol, renderer.settings))
    comp = scene(camera=CAM, transfer_function=sharp, gradient_opacity=[[0, 0]], preintegration=True)
    assert build_plan(comp, vol, renderer.settings).integrator == "trapezoid"
