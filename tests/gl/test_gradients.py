"""Precomputed gradients (GRADIENT_TEXTURE: measured, not a service setting) and the interactive frame.

The precomputed gradient is an APPROXIMATION of the contract's (trilinear) gradient: exact for a linear
field (central differences of a linear field are its slope, and filtering a constant changes nothing,
up to float16 storage: ~1e-3 of the direction), close elsewhere. The still frame never uses it.
"""

from __future__ import annotations

import numpy as np

from server.render.gradients import central_differences
from server.render.plan import build_plan
from tests.gl.helpers import scene, volume

N = 20
CAM = {"position": [45, -35, 30], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 40}
TF = {"color": [[0, 0.9, 0.6, 0.3], [100, 0.3, 0.7, 1.0]], "opacity": [[0, 0], [30, 0.3], [100, 0.8]]}


def both(gl, renderer, vol, sc):
    """(exact gradients, precomputed gradients) frames of the same still plan."""
    plan = build_plan(sc, vol, renderer.settings)
    exact, _ = gl.call(lambda ctx: renderer.render(vol, plan))
    plan.defines = {**plan.defines, "GRADIENT_TEXTURE": 1}
    approx, _ = gl.call(lambda ctx: renderer.render(vol, plan))
    return exact.astype(np.float64), approx.astype(np.float64)


def test_central_differences_match_numpy_in_slabs():
    rng = np.random.default_rng(3)
    data = rng.normal(size=(37, 9, 11)).astype(np.float32)  # 37 z-slices: three slabs and a rest
    g = central_differences(data, 0.5)
    gz, gy, gx = np.gradient(data.astype(np.float64) * 0.5)
    np.testing.assert_allclose(g.astype(np.float64), np.stack([gx, gy, gz], axis=-1), atol=2e-3, rtol=2e-3)


def test_linear_field_shades_as_the_exact_gradient(gl, renderer):
    k, j, i = np.mgrid[0:N, 0:N, 0:N].astype(np.float64)
    vol = volume((2.0 * i + 3.0 * j + 1.5 * k).astype(np.float32))
    sc = scene(width=40, height=40, camera=CAM, transfer_function=TF, shading={"specular": 0.4})
    exact, approx = both(gl, renderer, vol, sc)
    assert (exact[..., 3] > 0.3).sum() > 200
    np.testing.assert_allclose(approx, exact, atol=3e-3)


def test_curved_field_is_close_but_not_exact(gl, renderer):
    k, j, i = (np.mgrid[0:N, 0:N, 0:N] - 9.5) / 9.5
    vol = volume((100 * np.exp(-2.5 * (i**2 + j**2 + k**2))).astype(np.float32))
    sc = scene(width=48, height=48, camera=CAM, transfer_function=TF, shading={"specular": 0.5},
               sample_distance=0.25)
    exact, approx = both(gl, renderer, vol, sc)
    rmse = np.sqrt(np.mean((approx[..., :3] - exact[..., :3]) ** 2))
    assert 1e-6 < rmse < 1e-2, rmse  # an approximation, and a close one (measured 1.1e-3)


def test_interactive_frame_full_size_close_to_still_and_memory_counted(gl, renderer):
    k, j, i = (np.mgrid[0:N, 0:N, 0:N] - 9.5) / 9.5
    vol = volume((100 * np.exp(-2.5 * (i**2 + j**2 + k**2))).astype(np.float32))
    base = dict(width=51, height=40, camera=CAM, transfer_function=TF, shading={})
    still_plan = build_plan(scene(**base), vol, renderer.settings)
    same = build_plan(scene(**base, quality="still"), vol, renderer.settings)
    assert (same.width, same.height, same.defines, same.output_size) == (51, 40, still_plan.defines, None)
    inter = build_plan(scene(**base, quality="interactive"), vol, renderer.settings)
    assert (inter.width, inter.height, inter.output_size) == (26, 20, (51, 40))
    assert inter.defines == still_plan.defines and inter.sample_distance == 2 * still_plan.sample_distance
    inter.defines = {**inter.defines, "GRADIENT_TEXTURE": 1}  # not a service setting: here for its memory

    before = gl.call(lambda ctx: renderer.textures.bytes_used)
    still, _ = gl.call(lambda ctx: renderer.render(vol, still_plan))
    with_grid = gl.call(lambda ctx: renderer.textures.bytes_used)
    fast, _ = gl.call(lambda ctx: renderer.render(vol, inter))
    assert fast.shape == still.shape == (40, 51, 4)
    assert gl.call(lambda ctx: renderer.textures.bytes_used) - with_grid == N**3 * 6  # RGB16F gradients
    rmse = np.sqrt(np.mean((fast[..., :3].astype(np.float64) - still[..., :3]) ** 2))
    assert 1e-5 < rmse < 0.05, rmse
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())
    assert gl.call(lambda ctx: renderer.textures.bytes_used) == before
