"""Anatomical slices: axial, coronal and sagittal planes of the RAS world, whatever the volume's index order.

The contract's `GET /volumes/{id}/reslice` (v2). The image covers the plane's cut through the
world-axis-aligned bounding box of the volume's corner samples: on each in-plane world axis, with the box
spanning [lo, hi], `floor((hi - lo) / pixel_size + 1e-6) + 1` pixel centres at `lo + n pixel_size`. Each
pixel centre is a world point, reconstructed like a probe (trilinear or nearest, in the volume's own index
space); points outside the volume's domain are black. So an object gives the same value at a world point
whether it was stored axially, coronally, LPS or obliquely.

Display orientation (radiological, the default): axial - image left = patient right (+x), top = anterior (+y);
coronal - left = patient right, top = superior (+z); sagittal - left = anterior (+y), top = superior.
`neurological` mirrors axial and coronal left-right. Row 0 is the TOP of the image, column 0 its LEFT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from server.errors import InvalidRequest
from server.volumes.model import Volume
from server.volumes.queries import sample_indices, window_png

PLANES = ("axial", "coronal", "sagittal")
CONVENTIONS = ("radiological", "neurological")
NORMAL_AXIS = {"axial": 2, "coronal": 1, "sagittal": 0}  # world axis along the plane's normal
# (column world axis, column sign, row world axis, row sign) in the radiological convention; sign -1: the
# coordinate falls from left to right (or from top to bottom)
LAYOUT = {
    "axial": (0, -1, 1, -1),  # left = +x (patient right), top = +y (anterior)
    "coronal": (0, -1, 2, -1),  # left = +x, top = +z (superior)
    "sagittal": (1, -1, 2, -1),  # left = +y (anterior), top = +z
}
LETTERS = ("LR", "PA", "IS")  # per world axis: (the side at -, the side at +)
CHUNK_POINTS = 1 << 20  # world points reconstructed at once (bounds the float64 temporaries)


@dataclass(frozen=True)
class ResliceGrid:
    """Where an anatomical slice's pixels lie: pixel (row, col) is at `corner + col * column_step +
    row * row_step` (world mm)."""

    plane: str
    convention: str
    position: float
    pixel_size: float
    width: int
    height: int
    corner: tuple[float, float, float]  # the world point of the top-left pixel's centre
    column_step: tuple[float, float, float]  # world vector from one column to the next (right)
    row_step: tuple[float, float, float]  # world vector from one row to the next (down)

    @property
    def orientation(self) -> dict[str, str]:
        """The patient side at each image edge: {"left": "R", "right": "L", "top": "A", "bottom": "P"}."""

        def side(step) -> tuple[str, str]:
            axis = int(np.argmax(np.abs(step)))
            lo, hi = LETTERS[axis]
            return (hi, lo) if step[axis] < 0 else (lo, hi)  # (side where the image starts, where it ends)

        left, right = side(self.column_step)
        top, bottom = side(self.row_step)
        return {"left": left, "right": right, "top": top, "bottom": bottom}

    def points(self, rows: slice) -> np.ndarray:
        """World points (n_rows * width, 3) of the pixel centres in `rows`, row-major."""
        r = np.arange(self.height)[rows].astype(np.float64)
        c = np.arange(self.width, dtype=np.float64)
        corner, cs, rs = (np.asarray(v, dtype=np.float64) for v in (self.corner, self.column_step,
                                                                    self.row_step))
        return (corner + r[:, None, None] * rs + c[None, :, None] * cs).reshape(-1, 3)


def reslice_grid(volume: Volume, plane: str, position: float | None, pixel_size: float | None,
                 convention: str = "radiological", max_pixels: int | None = None) -> ResliceGrid:
    """The contract's grid for a plane of `volume`; InvalidRequest (422) naming the field
    when out of range."""
    if plane not in PLANES:
        raise InvalidRequest(f"plane must be one of {', '.join(PLANES)}; got {plane!r}")
    if convention not in CONVENTIONS:
        raise InvalidRequest(f"convention must be one of {', '.join(CONVENTIONS)}; got {convention!r}")
    lo, hi = volume.world_bounds()
    normal = NORMAL_AXIS[plane]
    if position is None:
        position = float(lo[normal] + hi[normal]) / 2
    name = "xyz"[normal]
    if not (math.isfinite(position) and lo[normal] <= position <= hi[normal]):
        raise InvalidRequest(
            f"position must be the world {name} coordinate of the {plane} plane, in [{lo[normal]:.6g}, "
            f"{hi[normal]:.6g}] mm (the volume's bounding box); got {position}"
        )
    if pixel_size is None:
        pixel_size = float(min(volume.geometry.spacing))
    if not (math.isfinite(pixel_size) and pixel_size > 0):
        raise InvalidRequest(f"pixel_size must be finite and > 0 (mm); got {pixel_size}")
    col_axis, col_sign, row_axis, row_sign = LAYOUT[plane]
    if convention == "neurological" and plane != "sagittal":
        col_sign = -col_sign
    width = math.floor((hi[col_axis] - lo[col_axis]) / pixel_size + 1e-6) + 1
    height = math.floor((hi[row_axis] - lo[row_axis]) / pixel_size + 1e-6) + 1
    if max_pixels is not None and width * height > max_pixels:
        # the smallest pixel size whose image fits: area scales with 1 / pixel_size^2
        fits = pixel_size * math.sqrt(width * height / max_pixels) * 1.01
        raise InvalidRequest(
            f"pixel_size {pixel_size:g} mm makes a {width} x {height} image, over the limit of {max_pixels} "
            f"pixels (VOXCAST_MAX_IMAGE_PIXELS); use pixel_size >= {fits:.4g}"
        )
    corner = np.zeros(3)
    corner[normal] = position
    col_step, row_step = np.zeros(3), np.zeros(3)
    for axis, sign, count, step in ((col_axis, col_sign, width, col_step),
                                    (row_axis, row_sign, height, row_step)):
        step[axis] = sign * pixel_size
        # the pixel centres are lo + n pixel_size, n = 0 .. count - 1; a falling axis starts at the last one
        corner[axis] = lo[axis] + (count - 1) * pixel_size if sign < 0 else lo[axis]
    return ResliceGrid(plane, convention, float(position), float(pixel_size), width, height,
                       tuple(float(v) for v in corner), tuple(float(v) for v in col_step),
                       tuple(float(v) for v in row_step))  # fmt: skip


def reslice_values(volume: Volume, grid: ResliceGrid, interpolation: str = "linear") -> np.ndarray:
    """The reconstructed values (height, width) float64 at the grid's pixel centres; NaN
    outside the domain."""
    out = np.empty((grid.height, grid.width))
    rows_per_chunk = max(1, CHUNK_POINTS // grid.width)
    for r0 in range(0, grid.height, rows_per_chunk):
        rows = slice(r0, min(grid.height, r0 + rows_per_chunk))
        ijk = volume.geometry.world_to_index(grid.points(rows))
        out[rows] = sample_indices(volume.data, ijk, interpolation).reshape(-1, grid.width)
    return out


def reslice_png(volume: Volume, grid: ResliceGrid, interpolation: str, window: float | None,
                level: float | None, threshold: float | None = None) -> bytes:
    """The anatomical slice as an 8-bit PNG with window/level (and the threshold tint), outside black."""
    return window_png(volume, reslice_values(volume, grid, interpolation), window, level, threshold)
