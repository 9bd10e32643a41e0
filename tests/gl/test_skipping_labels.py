"""Empty-space skipping with segmentations changes no pixel (composite's segments grid,
server/render/label_bricks.py): with skipping and without it (SKIP 0) the frames are the same to float32
tolerance, as tests/gl/test_skipping.py shows for label-free scenes.

The label volume has its own oblique geometry and a coarser spacing, and covers only part of the rendered
volume (outside its box the label is 0). Its segments include one lying where the TF is transparent
everywhere (a shown segment makes TF-empty bricks visible: they must not be skipped), masks over blobs
(masked bricks count as empty: they are skipped), and label 0 listed (it applies outside the label box).
Each case also checks that the grid really skips bricks, so the comparison is not between two full marches.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import server.render.textures as textures_module
from server.render.binding import BRICK_MASKED_UNIT, BRICK_OCCUPANCY_UNIT, bind
from server.render.plan import build_plan
from tests.gl.helpers import scene, volume
from tests.gl.test_skipping import OUTSIDE, assert_same, blobs, ramp_tf

C, S = math.cos(math.radians(35)), math.sin(math.radians(35))
OBLIQUE = ((C, 0.0, S), (0.0, 1.0, 0.0), (-S, 0.0, C))  # rotated 35 degrees about y


def label_volume():
    """14 x 12 x 11 labels, spacing 2.3, rotated: 1 around the blob at (8, 16, 16), 2 over the blob at
    (24, 8, 20), 3 a ball where the blobs volume is empty (~ (30, 22, 6)), 0 elsewhere."""
    nz, ny, nx = 11, 12, 14
    rotated = volume(np.zeros((nz, ny, nx), np.uint8), spacing=(2.3, 2.3, 2.3), direction=OBLIQUE).geometry
    middle = rotated.index_to_world(np.array([[nx - 1, ny - 1, nz - 1]]) / 2.0)[0]
    origin = np.array([19.0, 15.0, 14.0]) - middle  # the box's centre near the three regions below
    geom = volume(np.zeros((nz, ny, nx), np.uint8), spacing=(2.3, 2.3, 2.3), origin=origin,
                  direction=OBLIQUE).geometry
    k, j, i = np.mgrid[0:nz, 0:ny, 0:nx].astype(np.float64)
    world = geom.index_to_world(np.stack([i, j, k], -1).reshape(-1, 3)).reshape(nz, ny, nx, 3)
    lab = np.zeros((nz, ny, nx), np.uint8)

    def near(c, r):
        return np.sum((world - np.asarray(c)) ** 2, axis=-1) <= r * r

    lab[near((8, 16, 16), 9)] = 1
    lab[near((24, 8, 20), 9)] = 2
    lab[near((31, 22, 7), 5)] = 3
    for n in (1, 2, 3):
        assert (lab == n).sum() >= 4, n
    return volume(lab, spacing=geom.spacing, origin=geom.origin, direction=geom.direction)


def segs(*looks):
    return {"volume_id": "l", "segments": [{"label": lab, "color": c, "opacity": a} for lab, c, a in looks]}


CASES = {
    "shown-in-empty-space": segs((1, [1, 0, 0], 0.4), (3, [0, 1, 0], 0.3)),
    "masks": segs((2, [0, 0, 0], 0), (1, [0, 0, 0], 0)),
    "shown-and-mask": segs((3, [0, 0, 1], 0.5), (2, [0, 0, 0], 0)),
    "label-0-masked": segs((0, [0, 0, 0], 0), (1, [1, 1, 0], 0.2)),
}


def brick_grid(gl, renderer, plan, vol) -> np.ndarray:
    """The plan's brick grid as uint8 texels: composite's occupancy (bz, by, bx); the other modes' mask
    grid (bz, by, bx, 2): masked whole (255) and the distance in bricks to a brick that can read a mask."""
    unit = BRICK_OCCUPANCY_UNIT if plan.mode == "composite" else BRICK_MASKED_UNIT
    tex = gl.call(lambda ctx: bind(plan, vol, renderer.textures, renderer._table_texture).textures[unit])
    raw = np.frombuffer(gl.call(lambda ctx: tex.read()), np.uint8)
    bx, by, bz = tex.size
    return raw.reshape(bz, by, bx, -1)[..., 0] if plan.mode == "composite" else raw.reshape(bz, by, bx, 2)


def frames(gl, renderer, vol, labels, sc):
    """(skipping, full march) frames of the same plan, and the share of bricks the grid skips (composite:
    its occupancy grid's empty bricks; the other modes: the bricks masked whole)."""
    plan = build_plan(sc, vol, renderer.settings, labels)

    def draw(p):
        frame = renderer.draw(vol, p)
        return frame.image, frame.variant

    skipping, name = gl.call(lambda ctx: draw(plan), timeout=120)
    assert "no-skip" not in name and "labels" in name, name
    grid = brick_grid(gl, renderer, plan, vol)
    skipped = float(np.mean(grid == 0 if sc.mode == "composite" else grid[..., 0] > 0))
    full, name = gl.call(lambda ctx: draw(replace(plan, skip_empty_space=False)), timeout=120)
    assert "no-skip" in name
    return skipping.astype(np.float64), full.astype(np.float64), skipped


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("extra", [{}, {"shading": {}}, {"volume_model": "emission"},
                                   {"interpolation": "nearest"}],
                         ids=["plain", "shaded", "emission", "nearest"])
def test_segments_same_pixels_with_and_without_skipping(gl, renderer, case, extra):
    vol = volume(blobs(np.float32))
    lab = label_volume()
    bg = [0.1, 0.2, 0.3]
    sc = scene(width=48, height=40, camera=OUTSIDE, transfer_function=ramp_tf(10, 200), background=bg,
               sample_distance=0.45, labels=CASES[case], **extra)
    skipping, full, skipped = frames(gl, renderer, vol, lab, sc)
    assert_same(skipping, full, bg)
    assert skipped > 0.3, skipped  # the blobs volume is mostly empty: most bricks go


MASK_CASES = {  # label 0 masked: everything outside the balls, and outside the label box
    "all-but-1-and-3": segs((0, [0, 0, 0], 0), (2, [0, 0, 0], 0)),
    "all-but-3": segs((0, [0, 0, 0], 0), (3, [1, 1, 0], 0.2), (1, [0, 0, 0], 0)),
}


@pytest.mark.parametrize("case", MASK_CASES)
@pytest.mark.parametrize("mode",
                         [{"mode": "mip"}, {"mode": "minip"}, {"mode": "isosurface", "iso_value": 20.0},
                                  {"mode": "isosurface", "iso_value": 20.0, "shading": {}}],
                         ids=["mip", "minip", "iso", "iso-shaded"])
def test_masked_bricks_skip_in_mip_minip_and_isosurface_with_the_same_pixels(gl, renderer, case, mode):
    data = blobs(np.float32)
    if mode["mode"] == "minip":
        data = 200.0 - data  # dark blobs in a bright volume
    vol = volume(data)
    lab = label_volume()
    bg = [0.1, 0.2, 0.3]
    tf = ramp_tf(0, 200) if mode["mode"] == "isosurface" else ramp_tf(10, 200)
    sc = scene(width=48, height=40, camera=OUTSIDE, transfer_function=tf, background=bg, sample_distance=0.45,
               labels=MASK_CASES[case], **mode)
    skipping, full, masked = frames(gl, renderer, vol, lab, sc)
    assert_same(skipping, full, bg, min_lit=10)
    assert masked > 0.05, masked  # some bricks are masked whole: the comparison is not two full marches


def test_a_shown_segment_in_tf_empty_space_is_drawn_and_a_mask_removes_a_blob(gl, renderer):
    """What the grid must keep: a segment the TF alone would skip appears, and a masked blob disappears."""
    vol = volume(blobs(np.float32))
    lab = label_volume()
    bg = [0.0, 0.0, 0.0]
    base = {"width": 48, "height": 40, "camera": OUTSIDE, "transfer_function": ramp_tf(10, 200),
            "background": bg, "sample_distance": 0.45}
    plain = gl.call(lambda ctx: renderer.draw(vol, build_plan(scene(**base), vol, renderer.settings)).image)
    shown, _, _ = frames(gl, renderer, vol, lab, scene(**base, labels=CASES["shown-in-empty-space"]))
    masked, _, _ = frames(gl, renderer, vol, lab, scene(**base, labels=CASES["masks"]))
    green = (shown[..., 1] > shown[..., 0] + 0.05) & (plain[..., 3] < 1e-3)
    assert green.sum() >= 5  # the segment over empty space is drawn where nothing was
    assert masked[..., 3].sum() < 0.8 * plain[..., 3].sum()  # two blobs fewer


def test_the_grid_is_cached_by_what_it_depends_on(gl, renderer, monkeypatch):
    """A colour or non-zero opacity change (a slider drag) reuses the grid; a mask toggle makes a new one;
    the label volume's label sets are computed once for both."""
    vol = volume(blobs(np.float32))
    lab = label_volume()
    base = {"width": 16, "height": 16, "camera": OUTSIDE, "transfer_function": ramp_tf(10, 200)}
    computed = []
    real = textures_module.label_sets
    monkeypatch.setattr(textures_module, "label_sets", lambda data: computed.append(1) or real(data))

    def grids():
        return len(gl.call(lambda ctx: renderer.textures.bricks(vol)._occupancy))

    frames(gl, renderer, vol, lab, scene(**base, labels=segs((1, [1, 0, 0], 0.4))))
    first = grids()
    frames(gl, renderer, vol, lab, scene(**base, labels=segs((1, [0, 1, 0], 0.7))))
    assert grids() == first  # the drag made no grid
    frames(gl, renderer, vol, lab, scene(**base, labels=segs((1, [0, 1, 0], 0.0))))
    assert grids() == first + 1  # the mask did
    assert len(computed) == 1


def half_label_volume():
    """label_volume()'s oblique, coarser geometry over the whole blobs volume (34 x 27 x 21 labels, spacing
    1.6): 2 where world x + 0.3 z > 30, an oblique plane through the bricks (a mask's edge inside
    them, as the bench's cut of the head), 1 around the blob at (8, 16, 16), 0 elsewhere."""
    nz, ny, nx = 21, 27, 34
    rotated = volume(np.zeros((nz, ny, nx), np.uint8), spacing=(1.6,) * 3, direction=OBLIQUE).geometry
    middle = rotated.index_to_world(np.array([[nx - 1, ny - 1, nz - 1]]) / 2.0)[0]
    geom = volume(np.zeros((nz, ny, nx), np.uint8), spacing=(1.6,) * 3, origin=np.array([21.0, 17.0, 12.5])
                  - middle, direction=OBLIQUE).geometry
    k, j, i = np.mgrid[0:nz, 0:ny, 0:nx].astype(np.float64)
    world = geom.index_to_world(np.stack([i, j, k], -1).reshape(-1, 3)).reshape(nz, ny, nx, 3)
    lab = np.zeros((nz, ny, nx), np.uint8)
    lab[np.sum((world - np.array([8.0, 16.0, 16.0])) ** 2, axis=-1) <= 49] = 1
    lab[world[..., 0] + 0.3 * world[..., 2] > 30.0] = 2
    return volume(lab, spacing=geom.spacing, origin=geom.origin, direction=geom.direction)


EDGE_CASES = {
    "half-masked": segs((2, [0, 0, 0], 0)),
    "half-masked-1-shown": segs((2, [0, 0, 0], 0), (1, [1, 0.5, 0], 0.5)),
    # only the ball of label 1 is left: no chunk is free of masks, and the isosurface's rays are bounded
    # by the box of what no mask hides (label_bricks.unmasked_box), far inside the bricks' box
    "all-but-1": segs((0, [0, 0, 0], 0), (2, [0, 0, 0], 0)),
}
EDGE_MODES = [{"mode": "mip"}, {"mode": "minip"}, {"mode": "isosurface", "iso_value": 20.0},
              {"mode": "isosurface", "iso_value": 20.0, "shading": {}},
              {"mode": "isosurface", "iso_value": 20.0, "interpolation": "nearest"}]


def edge_scene(case, mode, data):
    bg = [0.1, 0.2, 0.3]
    tf = ramp_tf(0, 200) if mode["mode"] == "isosurface" else ramp_tf(10, 200)
    return scene(width=48, height=40, camera=OUTSIDE, transfer_function=tf, background=bg,
                 sample_distance=0.45, labels=EDGE_CASES[case], **mode), bg


def edge_data(mode):
    data = blobs(np.float32)
    return 200.0 - data if mode["mode"] == "minip" else data


@pytest.mark.parametrize("case", EDGE_CASES)
@pytest.mark.parametrize("mode", EDGE_MODES, ids=["mip", "minip", "iso", "iso-shaded", "iso-nearest"])
def test_chunks_no_mask_can_reach_skip_the_mask_test_with_the_same_pixels(gl, renderer, case, mode):
    """MIP, MinIP and the isosurface march the chunks of a ray that no mask can reach without the
    per-sample mask test (common/march.glsl, chunk_unmasked): the frames equal the full march's, with a
    mask's edge crossing bricks obliquely in a coarser, rotated label volume, and both kinds of chunk
    occur (bricks next to the mask, and bricks farther from it than a chunk reaches)."""
    vol = volume(edge_data(mode))
    lab = half_label_volume()
    sc, bg = edge_scene(case, mode, None)
    skipping, full, _ = frames(gl, renderer, vol, lab, sc)
    assert_same(skipping, full, bg, min_lit=10)
    plan = build_plan(sc, vol, renderer.settings, lab)
    distance = brick_grid(gl, renderer, plan, vol)[..., 1]
    if case == "all-but-1":
        assert (distance == 0).all()
        if sc.mode == "isosurface":
            uniforms = gl.call(lambda ctx: bind(plan, vol, renderer.textures,
                                                renderer._table_texture).uniforms)
            lo, hi = np.array(uniforms["u_visible_lo"]), np.array(uniforms["u_visible_hi"])
            assert np.all(hi - lo < 20.0), (lo, hi)  # the ball (radius 7) and a label cell's slack
    else:
        assert (distance == 0).mean() > 0.2 and (distance >= 1).mean() > 0.25, np.bincount(distance.ravel())


def test_a_wrong_mask_distance_would_show_the_masked_half(gl, renderer, monkeypatch):
    """What the equality above guards: told that no brick is near a mask (every distance 255), the
    isosurface marches the masked half without the test and draws what the mask hides."""
    import server.render.binding as binding_module

    mode = {"mode": "isosurface", "iso_value": 20.0}
    vol = volume(edge_data(mode))
    lab = half_label_volume()
    sc, bg = edge_scene("half-masked", mode, None)
    right, _, _ = frames(gl, renderer, vol, lab, sc)
    vol = volume(edge_data(mode))  # a new volume: its grids are made again, with the wrong distances
    monkeypatch.setattr(binding_module, "mask_distance", lambda may: np.full(may.shape, 255, np.uint8))
    wrong, full, _ = frames(gl, renderer, vol, lab, sc)
    np.testing.assert_allclose(right, full, atol=1e-6, rtol=0)
    assert np.abs(wrong - full).max() > 0.1  # the masked blobs' surfaces appear


def test_the_mask_grids_count_both_channels_in_the_gpu_bytes(gl, renderer):
    """The mask grids are RG8 (masked, distance): two bytes a brick in the figure the budget and the
    /metrics gauge read, as the R8 occupancy grids count one."""
    vol = volume(np.zeros((24, 24, 24), np.uint8))

    def grow(ctx):
        bricks = renderer.textures.bricks(vol)
        before, n = bricks.nbytes, math.prod(bricks.dims)
        shape = tuple(bricks.dims)[::-1]
        bricks.masked_texture("test-mask",
                              lambda: (np.zeros(shape, np.uint8), np.zeros(shape, np.uint8), None))
        return bricks.nbytes - before, n

    added, n = gl.call(grow)
    assert added == 2 * n
