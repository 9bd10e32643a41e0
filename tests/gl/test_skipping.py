"""Empty-space skipping over the brick grid changes no pixel: every mode renders the same image with
skipping (the default variants) and without it (the same program compiled with SKIP 0), to float32
tolerance (1e-6: the skipped samples add exactly nothing; what differs is only the order of float
operations in no place at all, so the images are in fact bit-identical today).

Scenes: a sparse volume of isolated Gaussian blobs whose dims leave partial bricks at the far faces, with
blobs in a domain corner and centred on brick boundaries (so the overlap of bricks by one sample matters);
a TF change on the same volume (the per-TF grid must follow); a TF whose opacity is non-zero only in a
narrow band that lies between the samples of a brick (its range, not its samples, decides).
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from server.core.transfer import build_table
from server.render.binding import extremum_bounds
from server.render.bricks import BRICK, brick_dims, brick_ranges, grid_box, occupancy, range_margin, widen
from server.render.plan import build_plan
from tests.gl.helpers import render, scene, volume

NZ, NY, NX = 26, 35, 43  # 25, 34, 42 cells: partial bricks on every far face
OUTSIDE = {"position": [120, -70, 60], "target": [21, 17, 12.5], "up": [0, 0, 1], "fov_deg": 35}
INSIDE = {"position": [30, 20, 14], "target": [5, 5, 5], "up": [0, 0, 1], "fov_deg": 70}
BLOBS = ((0, 0, 0), (8, 16, 16), (24, 8, 20), (40, 30, 24), (16.5, 24, 8))  # (x, y, z) index centres


def blobs(dtype=np.float32, peak=200.0, width=2.4) -> np.ndarray:
    k, j, i = np.mgrid[0:NZ, 0:NY, 0:NX].astype(np.float64)
    v = np.zeros((NZ, NY, NX))
    for x, y, z in BLOBS:
        v += peak * np.exp(-((i - x) ** 2 + (j - y) ** 2 + (k - z) ** 2) / (2 * width**2))
    if dtype == np.int16:
        return (np.round(v) - 1000).astype(np.int16)  # CT-like: "air" at -1000
    return (np.round(v) if np.dtype(dtype).kind in "iu" else v).astype(dtype)


def ramp_tf(lo: float, hi: float, peak: float = 0.6) -> dict:
    return {"color": [[lo, 1, 0.2, 0.1], [hi, 0.2, 0.9, 1]], "opacity": [[lo, 0], [hi, peak]]}


def render_both(gl, renderer, vol, sc):
    """(skipping, full march) images of the same plan."""
    plan = build_plan(sc, vol, renderer.settings)
    skipping, _ = gl.call(lambda ctx: renderer.render(vol, plan))
    plan = replace(plan, skip_empty_space=False)
    full, _ = gl.call(lambda ctx: renderer.render(vol, plan))
    return skipping.astype(np.float64), full.astype(np.float64)


def assert_same(skipping, full, bg, min_lit=20):
    lit = np.abs(full[..., :3] - np.asarray(bg)).max(axis=-1) > 1e-3
    assert lit.sum() >= min_lit, "the scene shows too little to test anything"
    np.testing.assert_allclose(skipping, full, atol=1e-6, rtol=0)


CASES = [
    dict(mode="composite", volume_model=m, shading=sh)
    for m, sh in itertools.product(["emission_absorption", "emission", "absorption"], [None, {}])
] + [
    dict(mode="mip"),
    dict(mode="minip"),
    dict(mode="average"),
    dict(mode="isosurface", iso_value=60.0, shading={}),
    dict(mode="isosurface", iso_value=60.0),
]


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(str(v) for v in c.values() if v != {}))
@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_every_mode_same_pixels_with_and_without_skipping(gl, renderer, case, interpolation):
    data = blobs(np.float32)
    if case["mode"] == "minip":
        data = 200.0 - data  # dark blobs in a bright volume
    vol = volume(data)
    bg = [0.1, 0.2, 0.3]
    special = {"isosurface": ramp_tf(0, 200), "average": ramp_tf(0, 8, peak=1.0)}
    tf = special.get(case["mode"], ramp_tf(10, 200))
    sc = scene(width=48, height=40, camera=OUTSIDE, transfer_function=tf, background=bg,
               sample_distance=0.45, interpolation=interpolation, **case)
    assert_same(*render_both(gl, renderer, vol, sc), bg)


@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.uint16])
@pytest.mark.parametrize("camera", [OUTSIDE, INSIDE], ids=["outside", "inside"])
def test_integer_formats_and_a_camera_inside(gl, renderer, dtype, camera):
    data = blobs(dtype)
    off = -1000.0 if dtype == np.int16 else 0.0
    vol = volume(data)
    bg = [0.0, 0.0, 0.0]
    for extra in ({}, {"shading": {}}, {"mode": "mip"}, {"mode": "isosurface", "iso_value": off + 80}):
        sc = scene(width=40, height=40, camera=camera, transfer_function=ramp_tf(off + 10, off + 200),
                   background=bg, sample_distance=0.6, **extra)
        assert_same(*render_both(gl, renderer, vol, sc), bg, min_lit=10)


@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
@pytest.mark.parametrize("camera", [OUTSIDE, INSIDE], ids=["outside", "inside"])
def test_a_windowed_extremum_stops_where_the_tf_turns_constant_with_the_same_pixels(
        gl, renderer, mode, interpolation, camera):
    # MIP / MinIP stop (and do not refine) once the extreme passes where the TF table turns constant:
    # here the window ends at 60 of the blobs' 200 (MinIP: 140 of 200 - blob), so most blob rays stop early
    data = blobs(np.int16) + 1000
    if mode == "minip":
        data = (200 - data).astype(np.int16)
    vol = volume(data)
    bg = [0.1, 0.2, 0.3]
    tf = ({"color": [[10, 0, 0, 0], [60, 1, 1, 1]], "opacity": [[10, 0], [60, 1]]} if mode == "mip" else
          {"color": [[140, 1, 1, 1], [190, 0, 0, 0]], "opacity": [[140, 1], [190, 0]]})
    sc = scene(width=48, height=40, camera=camera, transfer_function=tf, background=bg, mode=mode,
               sample_distance=0.45, interpolation=interpolation)
    plan = build_plan(sc, vol, renderer.settings)
    lo, hi = extremum_bounds(plan)
    dmin, dmax = plan.domain.value_range
    assert (hi < 61 < dmax) if mode == "mip" else (lo > 139 > dmin)  # MIP reads hi, MinIP lo
    skipping, full = render_both(gl, renderer, vol, sc)
    assert extremum_bounds(replace(plan, skip_empty_space=False)) == (dmin, dmax)
    saturated = np.abs(full[..., :3] - 1.0).max(axis=-1) < 1e-6  # white: the extreme is past the window
    assert saturated.sum() >= 30
    assert_same(skipping, full, bg)


def test_a_tf_change_rebuilds_the_visibility_grid(gl, renderer):
    vol = volume(blobs(np.float32))
    bg = [0.0, 0.0, 0.0]
    # A: only the blobs' cores; B: only their faint tails (a value band A makes invisible); C: values
    # no blob reaches: everything transparent
    images = []
    for tf in (ramp_tf(100, 200, peak=0.9), ramp_tf(2, 6, peak=0.9)):
        sc = scene(width=64, height=64, camera=OUTSIDE, transfer_function=tf, background=bg,
                   sample_distance=0.5)
        skipping, full = render_both(gl, renderer, vol, sc)
        assert_same(skipping, full, bg)
        images.append(skipping)
    assert np.abs(images[0] - images[1]).max() > 0.05  # the two TFs show different things
    sc = scene(width=40, height=40, camera=OUTSIDE, transfer_function=ramp_tf(300, 400), background=bg)
    skipping, full = render_both(gl, renderer, vol, sc)
    np.testing.assert_allclose(skipping, full, atol=1e-6)
    np.testing.assert_allclose(skipping[..., :3], 0.0, atol=1e-7)


def test_a_narrow_band_between_a_bricks_samples_is_not_skipped(gl, renderer):
    # Two-valued data: 0 everywhere, 100 on the plane x = 12 (inside brick 1, BRICK = 8). The band
    # [49.5, 50.5] holds no sample value at all; only the trilinear reconstruction between x = 11 and 12
    # and 12 and 13 passes through it, so a grid judged from sample values (not ranges) would skip it.
    assert BRICK == 8
    data = np.zeros((17, 17, 25), np.float32)
    data[:, :, 12] = 100.0
    vol = volume(data)
    tf = {"color": [[0, 1, 1, 1]], "opacity": [[49.5, 0], [50, 1], [50.5, 0]]}
    cam = {"position": [-30, 8, 8], "target": [12, 8, 8], "up": [0, 0, 1], "fov_deg": 30}
    bg = [0.0, 0.0, 0.0]
    sc = scene(width=32, height=32, camera=cam, transfer_function=tf, background=bg, sample_distance=0.01)
    skipping, full = render_both(gl, renderer, vol, sc)
    assert_same(skipping, full, bg, min_lit=100)


# -- the grid itself (numpy) ----------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(26, 35, 43), (2, 9, 17), (17, 16, 2)])
def test_brick_ranges_include_the_neighbours_boundary_samples(shape):
    rng = np.random.default_rng(1)
    data = rng.integers(-500, 500, size=shape).astype(np.int16)
    lo, hi = brick_ranges(data)
    nz, ny, nx = shape
    assert lo.shape == brick_dims((nx, ny, nz))[::-1]
    for bz, by, bx in itertools.product(*(range(n) for n in lo.shape)):
        box = data[bz * BRICK : bz * BRICK + BRICK + 1, by * BRICK : by * BRICK + BRICK + 1,
                   bx * BRICK : bx * BRICK + BRICK + 1]  # closed region: both boundary samples
        assert lo[bz, by, bx] == box.min() and hi[bz, by, bx] == box.max()


def test_occupancy_follows_the_tables_entries():
    lo = np.array([[[0.0, 10.0, 48.0, 60.0, 80.0]]])
    hi = np.array([[[5.0, 40.0, 52.0, 70.0, 100.0]]])
    lo32, hi32 = widen(lo, hi, range_margin((0.0, 100.0)))
    assert np.all(lo32 < lo) and np.all(hi32 > hi)
    table = build_table([[0, 1, 1, 1]], [[49.5, 0], [50, 1], [50.5, 0], [75, 0], [90, 0.5]], (0.0, 100.0),
                        integer_data=False)
    occ = occupancy(lo32, hi32, table)
    assert occ.tolist() == [[[0, 0, 1, 0, 1]]]


def test_brick_grids_count_in_the_budget_and_go_with_the_volume(gl, renderer):
    vol = volume(blobs(np.float32))
    sc = scene(width=16, height=16, camera=OUTSIDE, transfer_function=ramp_tf(10, 200))
    before = gl.call(lambda ctx: renderer.textures.bytes_used)
    render(gl, renderer, vol, sc)
    nb = int(np.prod(brick_dims(vol.dims)))
    held = gl.call(lambda ctx: renderer.textures.bytes_used) - before
    assert held == vol.nbytes + nb * 8 + nb  # volume + range grid (RG32F) + one occupancy grid (R8)
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())
    assert gl.call(lambda ctx: renderer.textures.bytes_used) == before


def test_visible_box_is_the_union_of_visible_bricks():
    mask = np.zeros((4, 5, 6), bool)
    assert grid_box(mask, (43, 35, 26)) == ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0))  # none: every ray misses
    mask[1, 2, 5] = mask[3, 0, 1] = True  # (z, y, x) bricks; x brick 5 is the partial last one
    lo, hi = grid_box(mask, (43, 35, 26))
    np.testing.assert_allclose(lo, (8 - 1e-3, 0 - 1e-3, 8 - 1e-3))
    np.testing.assert_allclose(hi, (42 + 1e-3, 24 + 1e-3, 25 + 1e-3))  # clamped to n - 1 on the far faces


def test_a_single_corner_blob_the_rest_of_the_frame_is_background(gl, renderer):
    # only the far corner brick is visible: rays missing its box take no sample, rays through it skip to it
    data = np.zeros((NZ, NY, NX), np.float32)
    data[-3:, -3:, -3:] = 150.0
    vol = volume(data)
    bg = [0.3, 0.2, 0.1]
    sc = scene(width=48, height=48, camera=OUTSIDE, transfer_function=ramp_tf(10, 200), background=bg,
               sample_distance=0.3)
    skipping, full = render_both(gl, renderer, vol, sc)
    assert_same(skipping, full, bg, min_lit=3)
