"""The segmentation's skipping grid (server/render/label_bricks.py) against brute force.

The label sets must be exactly the labels of each block; the grid must be conservative (every brick where
some point reads a shown label, or a TF label where the TF can be visible, is marked visible, checked on
dense random points of each brick mapped into an oblique, coarser label volume), and it must still skip
the bricks that only masked or TF-transparent labels reach.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.render.bricks import BRICK, brick_dims
from server.render.label_bricks import (
    LABEL_BRICK,
    brick_reach,
    label_may_mask,
    label_occupancy,
    label_sets,
    mask_distance,
    unmasked_box,
)


@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.uint16, np.float32])
def test_label_sets_are_the_labels_of_each_block(dtype):
    rng = np.random.default_rng(1)
    data = rng.choice(np.array([0, 3, 7, 250]), size=(13, 19, 10)).astype(dtype)
    data[:, :9, :] = 3  # runs of one label as well as noise
    sets = label_sets(data)
    bz, by, bx = sets.blocks
    assert (bz, by, bx) == tuple(-(-n // LABEL_BRICK) for n in (13, 19, 10))
    got = {}
    for b, r in zip(sets.block, sets.rank, strict=True):
        got.setdefault(int(b), set()).add(float(sets.values[r]))
    for z in range(bz):
        for y in range(by):
            for x in range(bx):
                block = data[z * LABEL_BRICK:(z + 1) * LABEL_BRICK, y * LABEL_BRICK:(y + 1) * LABEL_BRICK,
                             x * LABEL_BRICK:(x + 1) * LABEL_BRICK]
                assert got[(z * by + y) * bx + x] == {float(v) for v in np.unique(block)}


def rotation(deg_z: float, deg_x: float) -> np.ndarray:
    cz, sz = math.cos(math.radians(deg_z)), math.sin(math.radians(deg_z))
    cx, sx = math.cos(math.radians(deg_x)), math.sin(math.radians(deg_x))
    return np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])


def labels_read(points: np.ndarray, to_label: np.ndarray, lab: np.ndarray) -> np.ndarray:
    """The contract's label at rendered index points: nearest label sample, 0 outside the label box."""
    q = points @ to_label[:3, :3].T + to_label[:3, 3]
    nz, ny, nx = lab.shape
    top = np.array([nx, ny, nz]) - 1.0
    outside = np.any((q < -1e-4) | (q > top + 1e-4), axis=1)
    i = np.clip(np.floor(q + 0.5), 0, top).astype(int)
    return np.where(outside, 0, lab[i[:, 2], i[:, 1], i[:, 0]])


def oblique_labels() -> tuple[tuple[int, int, int], np.ndarray, np.ndarray]:
    """The rendered dims (nx, ny, nz: partial bricks on the far faces), a label volume (a ball of 1, a slab
    of 2 at x >= 7, a slab of 3 at z < 3) and the rendered-index -> label-index map: label index =
    R (rendered index * 0.45) + offset, coarser, oblique, partly outside the volume."""
    k, j, i = np.mgrid[0:14, 0:12, 0:10]
    lab = np.zeros((14, 12, 10), np.uint8)
    lab[(i - 5) ** 2 + (j - 6) ** 2 + (k - 7) ** 2 <= 9] = 1
    lab[:, :, 7:] = 2
    lab[:3] = 3
    to_label = np.eye(4)
    to_label[:3, :3] = 0.45 * rotation(25, 10)
    to_label[:3, 3] = (1.5, -2.0, 0.5)
    return (43, 35, 26), lab, to_label


@pytest.mark.parametrize("listed, opacity, skips", [
    ((1.0, 2.0), (0.4, 0.0), True),  # a shown segment and a mask; 0 and 3 keep the TF
    ((0.0, 2.0), (0.0, 0.0), True),  # label 0 (and outside the box) masked
    ((0.0, 3.0), (0.5, 0.0), False),  # label 0 (and outside) shown: every brick reads it
])
def test_the_grid_is_conservative_and_still_skips(listed, opacity, skips):
    rng = np.random.default_rng(7)
    dims, lab, to_label = oblique_labels()
    bricks = brick_dims(dims)
    tf_grid = (rng.random(bricks[::-1]) < 0.5).astype(np.uint8)
    sets = label_sets(lab)
    grid = label_occupancy(tf_grid, sets, brick_reach(dims, bricks, BRICK, to_label, sets), listed,
                           np.array(opacity))
    shown = {lb for lb, a in zip(listed, opacity, strict=True) if a > 0}
    masked = {lb for lb, a in zip(listed, opacity, strict=True) if a == 0}
    top = np.asarray(dims, dtype=float) - 1
    n_visible_truth = 0
    for z in range(bricks[2]):
        for y in range(bricks[1]):
            for x in range(bricks[0]):
                lo = np.array([x, y, z]) * BRICK
                hi = np.minimum(lo + BRICK, top)
                pts = lo + rng.random((600, 3)) * (hi - lo)
                pts = np.concatenate([pts,
                                      lo + (hi - lo) * np.array(np.meshgrid(*[[0, 1]] * 3)).reshape(3, -1).T])
                read = set(labels_read(pts, to_label, lab).tolist())
                visible = bool(read & shown) or (bool(read - shown - masked) and tf_grid[z, y, x] > 0)
                n_visible_truth += visible
                if visible:
                    assert grid[z, y, x] == 1, (x, y, z, read)
    assert (n_visible_truth < tf_grid.size) == skips
    assert (grid.sum() < tf_grid.size) == skips  # it skips where something can be skipped ...
    assert grid.sum() <= n_visible_truth + 0.2 * tf_grid.size  # ... most of it


def test_without_segments_that_matter_the_grid_is_the_tfs():
    lab = np.full((6, 6, 6), 5, np.uint8)
    dims = (20, 20, 20)
    bricks = brick_dims(dims)
    tf_grid = np.random.default_rng(0).integers(0, 2, bricks[::-1]).astype(np.uint8)
    sets = label_sets(lab)
    to_label = np.eye(4)
    to_label[:3, :3] *= 0.25  # the label box (5 label cells) holds the whole volume (19 cells) ...
    to_label[:3, 3] = 0.1  # ... with a margin: no point is outside it, even with the grid's slack
    reach = brick_reach(dims, bricks, BRICK, to_label, sets)
    np.testing.assert_array_equal(label_occupancy(tf_grid, sets, reach, (1.0,), np.array([0.7])), tf_grid)
    assert label_occupancy(tf_grid, sets, reach, (5.0,), np.array([0.0])).sum() == 0  # all masked
    assert label_occupancy(tf_grid, sets, reach, (5.0,), np.array([0.2])).all()  # all shown


@pytest.mark.parametrize("listed, opacity", [
    ((2.0,), (0.0,)),  # one mask: the slab x >= 7 of the label volume
    ((1.0, 2.0), (0.6, 0.0)),  # and a shown segment (not a mask)
    ((0.0, 3.0), (0.0, 0.4)),  # label 0 masked: outside the label box too
])
def test_the_bricks_that_can_read_a_mask_are_all_flagged_and_the_distances_are_chebyshevs(listed, opacity):
    """label_may_mask flags every brick where some point (dense random points and the corners, mapped
    into an oblique, coarser label volume) reads a mask, and not all of them; mask_distance is the brute
    force Chebyshev distance in bricks to the nearest flagged brick (label 0 masked: every brick reads it)."""
    rng = np.random.default_rng(11)
    dims, lab, to_label = oblique_labels()
    bricks = brick_dims(dims)
    sets = label_sets(lab)
    may = label_may_mask(sets, brick_reach(dims, bricks, BRICK, to_label, sets), listed, np.array(opacity),
                         bricks[::-1])
    masks = {lb for lb, a in zip(listed, opacity, strict=True) if a == 0}
    top = np.asarray(dims, dtype=float) - 1
    truth = np.zeros(bricks[::-1], bool)
    for z in range(bricks[2]):
        for y in range(bricks[1]):
            for x in range(bricks[0]):
                lo = np.array([x, y, z]) * BRICK
                hi = np.minimum(lo + BRICK, top)
                pts = lo + rng.random((600, 3)) * (hi - lo)
                pts = np.concatenate([pts,
                                      lo + (hi - lo) * np.array(np.meshgrid(*[[0, 1]] * 3)).reshape(3, -1).T])
                truth[z, y, x] = bool(set(labels_read(pts, to_label, lab).tolist()) & masks)
    assert truth.any()
    assert not (truth & ~may).any()  # conservative: every brick where a mask is read is flagged ...
    assert may.sum() <= truth.sum() + 0.25 * may.size  # ... and not many more
    dist = mask_distance(may)
    flagged = np.argwhere(may)
    for b in np.ndindex(may.shape):
        want = int(np.abs(flagged - np.array(b)).max(axis=1).min())
        assert dist[b] == min(want, 255), (b, dist[b], want)


def test_without_a_mask_every_brick_is_as_far_as_the_grid_says():
    assert (mask_distance(np.zeros((3, 4, 5), bool)) == 255).all()
    d = mask_distance(np.zeros((1, 1, 400), bool) | (np.arange(400) == 0))
    assert d[0, 0, 0] == 0 and d[0, 0, 100] == 100 and d[0, 0, 399] == 255  # capped at an R8 texel


@pytest.mark.parametrize("listed, opacity, share_at_most", [
    ((0.0, 2.0, 3.0), (0.0, 0.0, 0.0), 0.3),  # only the ball of 1 is left
    ((0.0, 2.0), (0.0, 0.0), 0.7),  # the ball and the slab of 3
    ((2.0,), (0.0,), None),  # label 0 unmasked and read outside the label box: no bound
])
def test_the_unmasked_box_holds_every_point_no_mask_hides(listed, opacity, share_at_most):
    """Dense random points of the rendered domain mapped into an oblique, coarser label volume: every
    point whose label is not a mask lies in unmasked_box, which leaves out much of the volume."""
    rng = np.random.default_rng(5)
    dims, lab, to_label = oblique_labels()
    sets = label_sets(lab)
    box = unmasked_box(sets, lab, dims, listed, np.array(opacity), to_label)
    if share_at_most is None:
        assert box is None
        return
    pts = rng.random((200_000, 3)) * (np.asarray(dims, dtype=float) - 1)
    keep = pts[~np.isin(labels_read(pts, to_label, lab), [lb for lb, a in zip(listed, opacity) if a == 0])]
    assert len(keep) > 100
    lo, hi = np.array(box[0]), np.array(box[1])
    assert np.all(keep >= lo) and np.all(keep <= hi)
    top = np.asarray(dims, dtype=float) - 1
    share = np.prod(np.clip(hi, 0, top) - np.clip(lo, 0, top)) / np.prod(top)
    assert share < share_at_most, share  # it bounds the rays: less than the volume
