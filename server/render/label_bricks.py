"""Empty-space skipping with a segmentation: which bricks of the rendered volume a scene's segments leave
empty in composite mode, so `labels` scenes skip as label-free ones do.

A composite sample's material is its segment's look where its label is listed (opacity 0: a mask, zero
extinction), else the TF's (the contract's `labels`, shaders/common/labels.glsl). So a brick of the
rendered volume adds nothing when every label its points can read is masked, or is unlisted while the TF
is transparent on the brick's value range (the per-TF occupancy grid, bricks.occupancy); a listed label
with opacity > 0 makes it visible whatever the TF says. That needs the labels present near each brick:

- once per label volume (`label_sets`): the label volume's samples are cut into LABEL_BRICK^3 blocks
  (a partition, no overlap) and the set of distinct labels of each block is kept as sparse (block, label)
  pairs: small (a few labels per block in a segmentation), and independent of any scene;
- per (TF grid, which listed labels are masks or shown, geometry of the two volumes) (`label_occupancy`,
  milliseconds; cached with the TF grids by the binding, so a drag recomputes nothing): each label is
  classed shown / TF / masked, each block gets two flags (holds a shown label, holds a TF label), and
  each rendered brick ORs the flags of the blocks its points can reach. A rendered brick's closed region
  (widened by SLACK voxels) maps by the affine index map to a parallelepiped in the label volume's index
  space; its bounding box, widened by SLACK label voxels, gives the nearest samples floor(q + 0.5) any
  point of the brick can read, and whether a point can fall outside the label box (label 0's rule there).
  The OR over a box of blocks is a difference of summed-area tables, so the cost is per brick, not per
  sample.

The result is conservative (a bounding box of a rotated brick reaches a few extra blocks) and exact in
what it skips: a skipped brick's samples all have sigma = 0, as the march's exactness argument needs
(common/bricks.glsl). Gradient opacity only lowers alpha and changes nothing here. The other modes get the
same grid with a TF that is visible everywhere: a brick left empty then is one whose labels are all masks
(`label_masked`); and, since there a label only matters where it is a mask, how far each brick lies from
one that can read a mask (`label_may_mask`, `mask_distance`): chunks of the march that cannot reach a mask
skip the per-sample mask test. Pure NumPy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# label samples per block edge. 4 made the masked isosurface's grids finer (1.72x -> ~1.35x before its
# rays were bounded by unmasked_box; ~1.22x at 4 and at 8 after) but doubled a segments grid's cost (4.8
# -> 8.9 ms a TF change on the demo head) and the label sets' size
LABEL_BRICK = 8
SLACK = 0.01  # voxels: float32 positions and the shader's affine map stay well inside it


@dataclass(frozen=True)
class LabelSets:
    """The distinct labels of each block of a label volume, as (block, label) pairs."""

    values: np.ndarray  # (D,) float64, the label volume's distinct values, sorted
    blocks: tuple[int, int, int]  # blocks per axis (bz, by, bx)
    dims: tuple[int, int, int]  # the label volume's samples per axis (nx, ny, nz)
    block: np.ndarray  # (P,) int32 flat block index (z-major) of each pair
    rank: np.ndarray  # (P,) int32 index into `values` of each pair

    @property
    def nbytes(self) -> int:
        return int(self.values.nbytes + self.block.nbytes + self.rank.nbytes)


def _distinct(data: np.ndarray) -> np.ndarray:
    if data.dtype.kind in "iu" and data.dtype.itemsize <= 2:  # a histogram is faster than a sort
        lo = int(np.iinfo(data.dtype).min)
        counts = np.bincount(data.ravel().astype(np.int64) - lo)
        return (np.flatnonzero(counts) + lo).astype(np.float64)
    return np.unique(np.asarray(data, dtype=np.float64))


def label_sets(data: np.ndarray, brick: int = LABEL_BRICK) -> LabelSets:
    """The (block, label) pairs of a label volume (nz, ny, nx), computed a slab of blocks at a time."""
    values = _distinct(data)
    nz, ny, nx = data.shape
    bz, by, bx = (-(-n // brick) for n in (nz, ny, nx))
    pad_y, pad_x = by * brick - ny, bx * brick - nx
    pairs = []
    for z in range(bz):
        slab = np.asarray(data[z * brick:(z + 1) * brick])
        rank = np.searchsorted(values, slab.astype(np.float64)).astype(np.int64)
        rank = np.pad(rank, ((0, 0), (0, pad_y), (0, pad_x)), mode="edge")  # repeats labels already there
        rank = rank.reshape(rank.shape[0], by, brick, bx, brick).transpose(1, 3, 0, 2, 4).reshape(by * bx, -1)
        key = (np.arange(by * bx, dtype=np.int64)[:, None] + z * by * bx) * len(values) + rank
        key = key.ravel()
        key = key[np.concatenate([[True], key[1:] != key[:-1]])]  # runs of one label: one entry
        pairs.append(np.unique(key))
    key = np.concatenate(pairs) if pairs else np.zeros(0, np.int64)
    # int32 halves what a volume of noise keeps (a pair per label sample at worst); blocks < 2^31
    return LabelSets(values, (bz, by, bx), (nx, ny, nz), (key // len(values)).astype(np.int32),
                     (key % len(values)).astype(np.int32))


def label_classes(values: np.ndarray, listed: tuple[float, ...], opacity: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(shown, tf) per distinct value: listed with opacity > 0; not listed (the TF applies). Listed with
    opacity 0 (a mask) is neither."""
    shown = np.zeros(len(values), bool)
    tf = np.ones(len(values), bool)
    for label, a in zip(listed, opacity, strict=True):
        at = np.searchsorted(values, label)
        if at < len(values) and values[at] == label:
            tf[at] = False
            shown[at] = a > 0
    return shown, tf


def _summed(flags: np.ndarray) -> np.ndarray:
    """Summed-area table with a zero border: s[z, y, x] = flags[:z, :y, :x].sum()."""
    s = np.zeros(tuple(n + 1 for n in flags.shape), np.int64)
    s[1:, 1:, 1:] = flags.astype(np.int64).cumsum(0).cumsum(1).cumsum(2)
    return s


def _box_any(s: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Whether any flag in the block box [lo, hi] (inclusive, (N, 3) as (x, y, z)) is set."""
    x0, y0, z0 = lo.T
    x1, y1, z1 = (hi + 1).T
    total = (s[z1, y1, x1] - s[z0, y1, x1] - s[z1, y0, x1] - s[z1, y1, x0]
             + s[z0, y0, x1] + s[z0, y1, x0] + s[z1, y0, x0] - s[z0, y0, x0])
    return total > 0


def brick_reach(volume_dims: tuple[int, int, int], bricks: tuple[int, int, int], brick: int,
                to_label: np.ndarray,
                sets: LabelSets) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per rendered brick (flat, z-major; bricks = (bx, by, bz)): the label blocks its points can read,
    as an inclusive box (lo, hi) of (x, y, z) block indices, whether it reads any label sample at all,
    and whether a point of it can lie outside the label box."""
    bx, by, bz = bricks
    k, j, i = np.meshgrid(np.arange(bz), np.arange(by), np.arange(bx), indexing="ij")
    b = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1).astype(np.float64)
    top = np.asarray(volume_dims, dtype=np.float64) - 1.0
    lo = b * brick - SLACK
    hi = np.minimum((b + 1) * brick, top) + SLACK
    m, t = to_label[:3, :3], to_label[:3, 3]
    # the image of a box under an affine map: per axis, the sum of each column's extreme contributions
    centre = (0.5 * (lo + hi)) @ m.T + t
    half = (0.5 * (hi - lo)) @ np.abs(m).T
    q_lo, q_hi = centre - half - SLACK, centre + half + SLACK
    ldims = np.asarray(sets.dims, dtype=np.float64)
    edge = 1e-4  # the shader's (and the reference's) tolerance of the label box
    outside = np.any((q_lo < -edge) | (q_hi > ldims - 1.0 + edge), axis=1)
    reads = np.all((q_hi >= -edge) & (q_lo <= ldims - 1.0 + edge), axis=1)
    top_sample = np.asarray(sets.dims, dtype=np.int64) - 1
    s_lo = np.clip(np.floor(q_lo + 0.5), 0, top_sample).astype(np.int64)
    s_hi = np.clip(np.floor(q_hi + 0.5), 0, top_sample).astype(np.int64)
    return s_lo // LABEL_BRICK, s_hi // LABEL_BRICK, reads, outside


def label_masked(sets: LabelSets, reach, listed: tuple[float, ...], opacity: np.ndarray,
                 shape: tuple[int, int, int]) -> np.ndarray:
    """uint8 grid `shape` (bz, by, bx): 1 where every label a point of the brick can read is a mask (its
    samples are all outside the domain: MIP, MinIP and the isosurface skip it)."""
    return 1 - label_occupancy(np.ones(shape, np.uint8), sets, reach, listed, opacity)


def label_may_mask(sets: LabelSets, reach, listed: tuple[float, ...], opacity: np.ndarray,
                   shape: tuple[int, int, int]) -> np.ndarray:
    """bool grid `shape` (bz, by, bx): True where some point of the brick can read a masked label (a
    listed label of opacity 0; label 0 also outside the label box). Conservative like label_occupancy."""
    mask = np.zeros(len(sets.values), bool)
    for label, a in zip(listed, opacity, strict=True):
        at = np.searchsorted(sets.values, label)
        if a <= 0 and at < len(sets.values) and sets.values[at] == label:
            mask[at] = True
    flags = np.zeros(int(np.prod(sets.blocks)), bool)
    flags[sets.block[mask[sets.rank]]] = True
    lo, hi, reads, outside = reach
    may = reads & _box_any(_summed(flags.reshape(sets.blocks)), lo, hi)
    if any(label == 0.0 and a <= 0 for label, a in zip(listed, opacity, strict=True)):
        may |= outside
    return may.reshape(shape)


def _reaches_outside(volume_dims, to_label: np.ndarray, label_dims) -> bool:
    """Whether a point of the rendered domain [0, n - 1] can lie outside the label box (the shader's 1e-4
    tolerance, less 5e-5 for its float32 arithmetic): its corners' images, the domain being convex."""
    top = np.asarray(volume_dims, dtype=np.float64) - 1.0
    corners = np.array(np.meshgrid(*zip(np.zeros(3), top), indexing="ij")).reshape(3, -1).T
    q = corners @ to_label[:3, :3].T + to_label[:3, 3]
    edge = 1e-4 - 5e-5
    return bool(np.any((q < -edge) | (q > np.asarray(label_dims, dtype=np.float64) - 1.0 + edge)))


def unmasked_box(sets: LabelSets, data: np.ndarray, volume_dims, listed: tuple[float, ...],
                 opacity: np.ndarray,
                 to_label: np.ndarray):
    """The rendered volume's index-space box (lo, hi), each (x, y, z), holding every point whose label is
    not a mask (lo > hi: none), or None when that is not smaller than the volume (label 0 unmasked and
    read outside the label box). A tight ray bound for the isosurface (binding._bricks): a mask that cuts
    the head open leaves its rays nothing to march above the cut. Exact to the label sample: the blocks
    with an unmasked label give each face's block, and only that slab of the label volume is scanned."""
    masks = [label for label, a in zip(listed, opacity, strict=True) if a <= 0]
    if 0.0 not in masks and _reaches_outside(volume_dims, to_label, sets.dims):
        return None
    keep = ~np.isin(sets.values, masks)  # per distinct value: not a mask
    flags = np.zeros(int(np.prod(sets.blocks)), bool)
    flags[sets.block[keep[sets.rank]]] = True
    blocks = np.argwhere(flags.reshape(sets.blocks))  # (z, y, x) of the blocks holding unmasked labels
    if blocks.size == 0:
        return (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)
    lo = np.zeros(3)
    hi = np.zeros(3)
    for axis in range(3):  # data axis order (z, y, x); the box is (x, y, z)
        for end, pick in ((0, np.min), (1, np.max)):
            b = int(pick(blocks[:, axis]))
            index = [slice(None)] * 3
            index[axis] = slice(b * LABEL_BRICK, (b + 1) * LABEL_BRICK)
            slab = ~np.isin(np.asarray(data[tuple(index)]), masks)
            other = tuple(a for a in range(3) if a != axis)
            at = np.flatnonzero(slab.any(axis=other)) + b * LABEL_BRICK
            if end == 0:
                lo[2 - axis] = at.min() - 0.5
            else:
                hi[2 - axis] = at.max() + 0.5
    # the label cells' box (nearest samples: +-0.5, SLACK for float32), mapped back: its corners' box
    corners = np.array(np.meshgrid(*zip(lo - SLACK, hi + SLACK), indexing="ij")).reshape(3, -1).T
    back = np.linalg.inv(to_label)
    p = corners @ back[:3, :3].T + back[:3, 3]
    return tuple(float(v) for v in p.min(axis=0) - SLACK), tuple(float(v) for v in p.max(axis=0) + SLACK)


MASK_DISTANCE_CAP = 255  # bricks: an R8 texel; farther than any chunk of the march reaches


def mask_distance(may_mask: np.ndarray, cap: int = MASK_DISTANCE_CAP) -> np.ndarray:
    """uint8 grid: per brick, the Chebyshev distance in bricks (max over axes of |b - m|) to the nearest
    brick m where a mask can be read (0 there), at most `cap`. The march takes a chunk of samples without
    the per-sample mask test when every brick the chunk can touch is farther from a mask than the chunk
    is long (shaders/common/bricks.glsl, chunk_unmasked). Grown one brick per step by a separable
    dilation (a cube of radius r is the L-infinity ball), a few dozen steps for a head's brick grid."""
    dist = np.full(may_mask.shape, cap, np.uint8)
    reached = may_mask.astype(bool).copy()
    dist[reached] = 0
    r = 0
    while not reached.all() and reached.any() and r < cap - 1:
        r += 1
        grown = reached.copy()
        for axis in range(3):  # dilate by one brick along each axis in turn: the 3x3x3 cube
            step = grown.copy()
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[axis], hi[axis] = slice(1, None), slice(None, -1)
            step[tuple(lo)] |= grown[tuple(hi)]
            step[tuple(hi)] |= grown[tuple(lo)]
            grown = step
        dist[grown & ~reached] = r
        reached = grown
    return dist


def label_occupancy(tf_grid: np.ndarray, sets: LabelSets, reach, listed: tuple[float, ...],
                    opacity: np.ndarray) -> np.ndarray:
    """uint8 grid (bz, by, bx): 1 where a composite sample in the brick can be visible with these segments
    (module docstring). tf_grid: the TF's occupancy of the same bricks; reach: brick_reach(...)."""
    shown, tf = label_classes(sets.values, listed, opacity)
    flags_shown = np.zeros(int(np.prod(sets.blocks)), bool)
    flags_tf = np.zeros(int(np.prod(sets.blocks)), bool)
    flags_shown[sets.block[shown[sets.rank]]] = True
    flags_tf[sets.block[tf[sets.rank]]] = True
    lo, hi, reads, outside = reach
    any_shown = reads & _box_any(_summed(flags_shown.reshape(sets.blocks)), lo, hi)
    any_tf = reads & _box_any(_summed(flags_tf.reshape(sets.blocks)), lo, hi)
    zero = [a for label, a in zip(listed, opacity, strict=True) if label == 0.0]
    if not zero:  # outside the label box the label is 0: unlisted, the TF applies
        any_tf |= outside
    elif zero[0] > 0:
        any_shown |= outside
    visible = any_shown | (any_tf & (tf_grid.ravel() > 0))
    return visible.reshape(tf_grid.shape).astype(np.uint8)
