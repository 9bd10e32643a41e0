"""Empty-space skipping: per-brick value ranges of a volume (once per volume) and, per transfer function,
which bricks the TF can make visible (milliseconds; cached by TF key).

About the grid: the domain [0, n-1] (index space, samples at vertices) is cut into bricks of BRICK cells
per axis; brick b covers the closed region [b BRICK, min((b + 1) BRICK, n - 1)] per axis. The value
range of a brick is the min / max over ALL the samples of that closed region, so neighbouring bricks
share their boundary samples (they overlap by one sample): the trilinear reconstruction anywhere in the
region, and the nearest sample floor(p + 0.5) of any point in it, lie inside the range. The range is
widened by RANGE_MARGIN of the data's span (float32 texel -> data rounding, positions a float32 rounding
outside the brick) and rounded outwards to float32.

What a brick means to each mode (shaders/common/bricks.glsl decides, the host only supplies grids):
- composite: the brick is EMPTY when alpha is 0 for every value of its range, judged from the table's
  entries (what the linear lookup interpolates between, one hundredth of a cell of slack) AND from the
  exact TF, so every sample in it has sigma = 0 and every segment between such samples adds nothing,
  point-sampled or integrated over the TF's pieces (its values lie in the union of the touching bricks'
  overlapping ranges, where the TF is 0). An R8 grid per TF (`occupancy`). With a segmentation the grid
  is refined per scene by which labels each brick can read (server/render/label_bricks.py): masked
  labels count as empty, shown segments as visible, unlisted labels keep the TF's verdict.
- MIP / MinIP: a brick whose max (min) cannot beat the ray's current extreme; isosurface: a brick whose
  max (plus the margin) is below the iso value. Both read the RG32F range grid (exact ranges) directly.
Runs on the GL thread (textures); the numpy functions are pure and tested on their own.
"""

from __future__ import annotations

from collections.abc import Callable

import moderngl
import numpy as np

from server.core.transfer import TransferTable, piecewise
from server.render.lru import ReleasingLRU

BRICK = 8  # cells per brick edge (16 measured: no difference beyond run-to-run noise, docs/performance.md)
RANGE_MARGIN = 1e-4  # of the data's span, added to each side of a brick's range
OCCUPANCY_KEPT = 8  # per volume: per-TF (and per-segments) grids kept (an editor cycles through a few)


def skip_every(volume, sample_distance: float, mode: str = "MODE_COMPOSITE") -> int:
    """Samples between brick tests. A test costs a few samples' work and llvmpipe's SIMD lanes pay for
    it together, so it runs once per chunk (measured, CPU time per 512^2 frame, docs/performance.md):
    composite and isosurface, whose static empty space the tight bounds already cut off, test every two
    brick lengths, at least every 16 samples; MIP / MinIP, whose skippable bricks appear as the extreme
    grows, once per brick length, at least every 8 samples."""
    per_brick = BRICK * min(volume.geometry.spacing) / sample_distance
    if mode in ("MODE_MIP", "MODE_MINIP"):
        return max(8, int(per_brick))
    return max(16, int(2 * per_brick))


def brick_dims(dims: tuple[int, int, int], brick: int = BRICK) -> tuple[int, int, int]:
    """Bricks per axis (x, y, z) for a volume of dims (nx, ny, nz): ceil((n - 1) / brick), at least 1."""
    return tuple(max(1, -(-(int(n) - 1) // brick)) for n in dims)  # type: ignore[return-value]


def _reduce_axis(a: np.ndarray, axis: int, brick: int, fn) -> np.ndarray:
    """fn (np.minimum / np.maximum) over samples [b brick, (b + 1) brick] along `axis`, both ends included."""
    n = a.shape[axis]
    starts = np.arange(max(1, -(-(n - 1) // brick))) * brick
    blocks = fn.reduceat(a, starts, axis=axis)  # [b brick, (b + 1) brick), the last one to the end
    shared = np.take(a, np.minimum(starts + brick, n - 1), axis=axis)  # the next brick's first sample
    return fn(blocks, shared)


def brick_ranges(data: np.ndarray, brick: int = BRICK) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), float64 arrays of shape (bz, by, bx): min and max over each brick's samples (overlapping
    by one sample with each neighbour), NOT yet widened. data is (nz, ny, nx)."""
    lo = hi = data
    for axis in (2, 1, 0):  # separable: a box's min is the min over x, then y, then z
        lo = _reduce_axis(lo, axis, brick, np.minimum)
        hi = _reduce_axis(hi, axis, brick, np.maximum)
    return lo.astype(np.float64), hi.astype(np.float64)


def range_margin(value_range: tuple[float, float]) -> float:
    """RANGE_MARGIN of the span (plus a float32 rounding of the largest value)."""
    vmin, vmax = float(value_range[0]), float(value_range[1])
    return RANGE_MARGIN * (vmax - vmin) + 1e-6 * max(abs(vmin), abs(vmax), np.finfo(np.float32).tiny)


def widen(lo: np.ndarray, hi: np.ndarray, m: float) -> tuple[np.ndarray, np.ndarray]:
    """The ranges widened by m, as float32 rounded outwards."""
    lo32 = np.asarray(lo - m, dtype=np.float32)
    hi32 = np.asarray(hi + m, dtype=np.float32)
    lo32 = np.where(lo32 > lo - m, np.nextafter(lo32, np.float32(-np.inf)), lo32).astype(np.float32)
    hi32 = np.where(hi32 < hi + m, np.nextafter(hi32, np.float32(np.inf)), hi32).astype(np.float32)
    return lo32, hi32


def occupancy(lo: np.ndarray, hi: np.ndarray, table: TransferTable, opacity=None) -> np.ndarray:
    """uint8 grid: 1 where some value in [lo, hi] can be visible (composite): the table's
    entries that the linear lookup reads there (a hundredth of a cell of slack), and, given the TF's
    opacity points, the exact piecewise-linear alpha (its max over an interval is at an end or a point;
    the pre-integrated segments integrate the exact TF)."""
    lo = lo.astype(np.float64)
    hi = hi.astype(np.float64)
    visible = table.rgba[:, 3] > 0
    count = np.concatenate([[0], np.cumsum(visible)])  # count[e] = visible entries below e
    h = table.resolution
    last = table.size - 1
    with np.errstate(invalid="ignore", over="ignore"):
        e0 = np.clip(np.floor((lo - table.lo) / h - 0.01), 0, last).astype(np.int64)
        e1 = np.clip(np.ceil((hi - table.lo) / h + 0.01), 0, last).astype(np.int64)
    occ = count[e1 + 1] - count[e0] > 0
    if opacity is not None:
        pts = np.asarray(opacity, dtype=np.float64)
        knots = np.sort(pts[pts[:, 1] > 0, 0])
        inside = np.searchsorted(knots, hi, side="right") - np.searchsorted(knots, lo, side="left") > 0
        occ |= inside | (piecewise(pts, lo) > 0) | (piecewise(pts, hi) > 0)
    return occ.astype(np.uint8)


def grid_box(mask: np.ndarray, dims: tuple[int, int, int], brick: int = BRICK):
    """The index-space box (lo, hi), each (x, y, z), holding every brick where mask (bz, by, bx) is true,
    1e-3 voxel wider per side; lo > hi when none is."""
    idx = np.nonzero(mask)
    if idx[0].size == 0:
        return (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)
    bmin = np.array([i.min() for i in idx][::-1], dtype=np.float64)  # (x, y, z)
    bmax = np.array([i.max() for i in idx][::-1], dtype=np.float64)
    lo = bmin * brick - 1e-3
    hi = np.minimum((bmax + 1) * brick, np.asarray(dims, dtype=np.float64) - 1) + 1e-3
    return tuple(float(v) for v in lo), tuple(float(v) for v in hi)


class BrickSet:
    """A volume's brick grids on the GPU: the range grid (RG32F) and per-TF occupancy grids (R8)."""

    def __init__(self, ctx: moderngl.Context, data: np.ndarray, value_range: tuple[float, float]):
        self.ctx = ctx
        self.volume_dims = data.shape[::-1]  # (nx, ny, nz)
        lo, hi = brick_ranges(data)
        self.margin = range_margin(value_range)
        self.lo, self.hi = widen(lo, hi, self.margin)  # for the occupancy grids
        self.dims = self.lo.shape[::-1]  # (bx, by, bz)
        # the GPU gets the exact ranges (float32 rounded outwards): MIP / MinIP compare them with sampled
        # values (a reconstruction is a convex combination: never beyond them); the isosurface adds
        # u_brick_margin before comparing with the level
        rg = np.ascontiguousarray(np.stack(widen(lo, hi, 0.0), axis=-1), dtype=np.float32)
        self.range_texture = self._texture(rg, 2, "f4")
        # per TF key: (R8 grid texture, the box of its visible bricks), least recently used out first
        self._occupancy: ReleasingLRU = ReleasingLRU(OCCUPANCY_KEPT, release=lambda entry: entry[0].release())
        # per step-level key (the plan's step_key, error_target): the R8UI grid of per-brick step levels
        self._steps: ReleasingLRU = ReleasingLRU(OCCUPANCY_KEPT)

    def _texture(self, arr: np.ndarray, components: int, dtype: str) -> moderngl.Texture3D:
        tex = self.ctx.texture3d(self.dims, components, data=arr.tobytes(), dtype=dtype, alignment=1)
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False
        return tex

    def occupancy_texture(self, key: str, table: TransferTable, opacity=None,
                          refine: Callable[[np.ndarray], np.ndarray] | None = None) -> moderngl.Texture3D:
        """The per-TF grid (key: the plan's tf_key, which covers TF and data range). `refine(tf_grid)`
        turns the TF's grid into the scene's (a segmentation's, label_bricks.label_occupancy); the key must
        then cover what it depends on too."""
        entry = self._occupancy.get(key)
        if entry is None:
            grid = occupancy(self.lo, self.hi, table, opacity)
            if refine is not None:
                grid = refine(grid)
            tex = self._texture(np.ascontiguousarray(grid * np.uint8(255)), 1, "f1")  # R8: 1.0 = visible
            entry = (tex, grid_box(grid > 0, self.volume_dims))
            self._occupancy[key] = entry
        return entry[0]

    def step_texture(self, key: str, levels: np.ndarray) -> moderngl.Texture3D:
        """The per-brick step levels of an adaptive frame (uint8 (bz, by, bx), server/core/adaptive.py) as
        an R8UI grid read with texelFetch; cached by the plan's step_key."""
        tex = self._steps.get(key)
        if tex is None:
            if levels.shape[::-1] != tuple(self.dims):
                raise ValueError(f"step levels of shape {levels.shape} for a brick grid of {self.dims[::-1]}")
            tex = self.ctx.texture3d(self.dims, 1, data=np.ascontiguousarray(levels, np.uint8).tobytes(),
                                     dtype="u1", alignment=1)
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._steps[key] = tex
        return tex

    def masked_texture(self, key: str, make: Callable[[], tuple[np.ndarray, np.ndarray, tuple | None]]
                       ) -> tuple[moderngl.Texture3D, np.ndarray, tuple | None]:
        """A segmentation's mask grids, made by `make()` on first use: (masked, distance, box): uint8 (bz,
        by, bx) grids, 1 where the brick is masked whole (label_bricks.label_masked) and the distance in
        bricks to the nearest brick that can read a mask (label_bricks.mask_distance), and the box of the
        points no mask hides (label_bricks.unmasked_box, or None). Returns an RG8 texture (R: masked, G:
        distance / 255), the masked grid as booleans and the box; kept with the occupancy grids (key: what
        `make` uses)."""
        entry = self._occupancy.get(key)
        if entry is None:
            masked, distance, box = make()
            rg = np.stack([masked * np.uint8(255), distance.astype(np.uint8)], axis=-1)
            tex = self._texture(np.ascontiguousarray(rg), 2, "f1")
            entry = (tex, masked > 0, box)
            self._occupancy[key] = entry
        return entry

    def occupancy_box(self, key: str):
        """The box of the visible bricks of an occupancy grid made by occupancy_texture(key)."""
        return self._occupancy[key][1]

    def iso_box(self, iso: float, masked: np.ndarray | None = None, within: tuple | None = None):
        """The box of the bricks an isosurface at `iso` can cross (max + margin >= iso), leaving out the
        bricks a segmentation masks whole (`masked`, from masked_texture), cut to the box `within` (the
        points no mask hides) when given."""
        lo, hi = grid_box(self.hi >= iso if masked is None else (self.hi >= iso) & ~masked, self.volume_dims)
        if within is None:
            return lo, hi
        return (tuple(max(a, b) for a, b in zip(lo, within[0], strict=True)),
                tuple(min(a, b) for a, b in zip(hi, within[1], strict=True)))

    def domain_box(self):
        return (0.0, 0.0, 0.0), tuple(float(n - 1) for n in self.volume_dims)

    @property
    def nbytes(self) -> int:
        n = int(np.prod(self.dims))  # a byte per brick per channel: R8 occupancy, RG8 mask grids, R8UI steps
        grids = sum(entry[0].components for entry in self._occupancy.values())
        return n * 8 + n * (grids + len(self._steps))

    def release(self) -> None:
        self.range_texture.release()
        self._occupancy.clear()  # releases each grid
        self._steps.clear()
