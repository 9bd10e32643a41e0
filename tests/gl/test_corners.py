"""The corner texture (server/render/textures.py): shaded composite takes the exact trilinear gradient's
8 samples from 2 RGBA fetches instead of 8, and trapezoidal composites take linear values as the exact
trilinear interpolant of the same texels. Frames whose values are fetched as before must be the 8-fetch
path's bit for bit, the others the exactly filtered frame;
its memory is counted, released with the volume, and a volume whose corner texture does not fit the
budget renders without one."""

from __future__ import annotations

import numpy as np
import pytest

from server.config import Settings
from server.render.binding import corners_variant, plan_variant
from server.render.plan import build_plan
from server.render.renderer import Renderer
from server.render.textures import corner_texels
from tests.gl.helpers import scene, volume

CAM = {"position": [30, -22, 20], "target": [8.5, 6.5, 5.5], "up": [0, 0, 1], "fov_deg": 40}


def field(dtype) -> np.ndarray:
    """A curved field with detail at the voxel scale, over most of the dtype's range (signed: negative
    values included, so the offset-binary encoding is exercised)."""
    k, j, i = np.mgrid[0:12, 0:14, 0:18].astype(np.float64)
    f = np.sin(0.7 * i) * np.cos(0.5 * j) + 0.4 * np.sin(0.9 * k + 0.3 * i)  # in [-1.4, 1.4]
    if dtype == np.float32:
        return (300.0 * f).astype(np.float32)
    info = np.iinfo(dtype)
    lo, hi = float(info.min), float(info.max)
    return np.round(lo + (f + 1.4) / 2.8 * (hi - lo)).astype(dtype)


def tf_for(data: np.ndarray) -> dict:
    lo, hi = float(data.min()), float(data.max())
    mid = 0.5 * (lo + hi)
    return {"color": [[lo, 0.9, 0.4, 0.1], [hi, 0.2, 0.6, 1.0]],
            "opacity": [[lo, 0.0], [mid, 0.05], [hi, 0.6]], "unit_distance": 2.0}


def frames(gl, renderer, vol, sc):
    """(8-fetch frame, corner-texture frame) of one plan; the renderer picks corners by itself."""
    plan = build_plan(sc, vol, renderer.settings)
    twin = corners_variant(plan_variant(plan), vol.data.dtype.itemsize)
    assert twin is not None
    with_corners, _ = gl.call(lambda ctx: renderer.render(vol, plan))
    assert gl.call(lambda ctx: renderer.textures._textures[(vol.id, 0)].corners) is not None
    plan_8 = build_plan(sc, vol, renderer.settings)
    eight = gl.call(lambda ctx: _render_8(renderer, vol, plan_8))
    return eight, with_corners


def _render_8(renderer, vol, plan):
    """The 8-fetch variant: hide the corner texture for one frame."""
    tex = renderer.textures._textures[(vol.id, 0)]
    saved, tex.corners = tex.corners, None
    budget, renderer.textures.budget = renderer.textures.budget, renderer.textures.bytes_used  # no room
    try:
        image, _ = renderer.render(vol, plan)
    finally:
        renderer.textures.budget = budget
        tex.corners = saved
    return image


def test_corner_texels_hold_each_texels_x_y_and_xy_neighbours():
    a = np.arange(2 * 3 * 4).reshape(2, 3, 4)
    c = corner_texels(a)
    assert c.shape == (2, 3, 4, 4)
    assert list(c[1, 0, 0]) == [a[1, 0, 0], a[1, 0, 1], a[1, 1, 0], a[1, 1, 1]]
    assert list(c[0, 2, 3]) == [a[0, 2, 3]] * 4  # the far corner repeats itself
    assert list(c[0, 1, 3]) == [a[0, 1, 3], a[0, 1, 3], a[0, 2, 3], a[0, 2, 3]]


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.int16, np.float32])
@pytest.mark.parametrize("extra", [
    {"interpolation": "nearest", "preintegration": True},
    {"interpolation": "nearest", "preintegration": False, "volume_model": "emission"},
    {"preintegration": True},
])
def test_frames_with_the_values_fetched_as_before_equal_the_8_fetch_frames_bit_for_bit(gl, renderer, dtype,
                                                                                       extra):
    """Nearest values, and linear ones under pre-integration, are fetched as before; the gradient's 8
    numbers are the same numbers."""
    data = field(dtype)
    vol = volume(data, spacing=(1.0, 0.8, 1.3))
    sc = scene(width=40, height=36, camera=CAM, transfer_function=tf_for(data),
               shading={"specular": 0.5, "shininess": 12}, sample_distance=0.4, **extra)
    eight, corners = frames(gl, renderer, vol, sc)
    assert (eight[..., 3] > 0.2).sum() > 300  # the field shows
    assert eight[..., :3].std() > 0.02  # and is shaded, not flat
    np.testing.assert_array_equal(corners, eight)
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.int16, np.float32])
@pytest.mark.parametrize("integrator", [{"preintegration": False},
                                        {"preintegration": False, "volume_model": "emission"}])
def test_linear_values_from_the_corners_are_the_exact_trilinear_ones(gl, renderer, dtype, integrator):
    """Trapezoidal composites take linear values from the corner texels too, interpolated in float32
    without filter weights: for
    16-bit and float data the frame is the filtered one (llvmpipe filters those exactly), for 8-bit data
    it is closer to the exact interpolant (a float32 copy of the data, filtered exactly) than llvmpipe's
    ~8-bit-weighted R8 filter is."""
    data = field(dtype)
    spacing = (1.0, 0.8, 1.3)
    vol = volume(data, spacing=spacing)
    sc = scene(width=40, height=36, camera=CAM, transfer_function=tf_for(data),
               shading={"specular": 0.5, "shininess": 12}, sample_distance=0.4, **integrator)
    eight, corners = frames(gl, renderer, vol, sc)
    assert (eight[..., 3] > 0.2).sum() > 300
    exact_copy = volume(data.astype(np.float32), spacing=spacing)
    exact, _ = frames(gl, renderer, exact_copy, sc)
    if data.dtype.itemsize > 1:
        np.testing.assert_allclose(corners, eight, atol=2e-5)
    else:
        rms = lambda a: float(np.sqrt(np.mean((a - exact) ** 2)))  # noqa: E731
        assert rms(corners) < rms(eight) / 3, (rms(corners), rms(eight))
        assert np.abs(corners - eight).max() < 2e-2  # the same picture
    for v in (vol, exact_copy):
        renderer.schedule_release(v.id)
    gl.call(lambda ctx: renderer.release_pending())


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.float32])
def test_unshaded_composite_reads_exact_values_from_the_corners_for_8_bit_data_only(gl, renderer, dtype):
    data = field(dtype)
    vol = volume(data)
    sc = scene(width=32, height=30, camera=CAM, transfer_function=tf_for(data), sample_distance=0.4)
    plan = build_plan(sc, vol, renderer.settings)
    frame, _ = gl.call(lambda ctx: renderer.render(vol, plan))
    made = gl.call(lambda ctx: renderer.textures._textures[(vol.id, 0)].corners) is not None
    assert made == (data.dtype.itemsize == 1)
    assert (frame[..., 3] > 0.2).sum() > 100
    if made:
        exact_copy = volume(data.astype(np.float32))
        exact_plan = build_plan(sc, exact_copy, renderer.settings)
        exact, _ = gl.call(lambda ctx: renderer.render(exact_copy, exact_plan))
        np.testing.assert_allclose(frame, exact, atol=2e-5)  # exact trilinear values, not 8-bit weights
        renderer.schedule_release(exact_copy.id)
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())


def test_corner_texture_is_counted_released_and_skipped_when_over_budget(gl, tmp_path):
    data = field(np.uint16)
    vol = volume(data)
    sc = scene(width=24, height=24, camera=CAM, transfer_function=tf_for(data), shading={})
    settings = Settings(data_dir=tmp_path, demo_volume=False)
    r = gl.call(lambda ctx: Renderer(ctx, settings, compile_all=False), timeout=120)
    try:
        plan = build_plan(sc, vol, settings)
        with_corners, _ = gl.call(lambda ctx: r.render(vol, plan))
        tex = r.textures._textures[(vol.id, 0)]
        assert tex.corners is not None
        assert tex.total_bytes == 5 * data.nbytes + tex.bricks.nbytes  # the volume, 4x it, the bricks
        r.schedule_release(vol.id)
        gl.call(lambda ctx: r.release_pending())
        assert r.textures.bytes_used == 0

        # a budget with room for the volume and its bricks but not 4x more: no corner texture, the same
        # frame (16-bit data: llvmpipe's filter is exact there)
        r.textures.budget = 2 * data.nbytes
        without, _ = gl.call(lambda ctx: r.render(vol, plan))
        assert r.textures._textures[(vol.id, 0)].corners is None
        np.testing.assert_allclose(without, with_corners, atol=2e-5)
    finally:
        gl.call(lambda ctx: r.release())
