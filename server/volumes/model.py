"""The voxel model: a grid of samples with spacing, origin and orientation.

Conventions (docs/api.md): the array is C-ordered with shape (nz, ny, nx), so i varies fastest; a 4-D
volume (contract v2) is a series of such frames, (frames, nz, ny, nx), sharing one geometry.
Sample (i, j, k) lies at the world point `origin + D @ (spacing * [i, j, k])`, where the COLUMNS of the
orthonormal matrix D are the world directions of the i, j, k axes. The world frame is RAS. Samples sit at
grid vertices: the domain is the closed box [0, n-1] on each index axis; nothing outside is extrapolated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from server.errors import InvalidVolume

STORED_DTYPES = ("uint8", "int8", "uint16", "int16", "float32")
# dtypes that arrive as float32 (the metadata's dtype then says float32)
TO_FLOAT32 = ("float64", "int32", "uint32")
ORTHONORMAL_TOL = 1e-4


def box_corners(lo, hi) -> np.ndarray:
    """The 8 corners (8, 3) of the axis-aligned box [lo, hi] (index or world coordinates)."""
    return np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])],
                    dtype=np.float64)


@dataclass(frozen=True)
class Geometry:
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # rows of D: direction[r][c] is component r of axis c
    direction: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @property
    def matrix(self) -> np.ndarray:
        """D as a float64 3x3 array (columns = world directions of i, j, k)."""
        return np.asarray(self.direction, dtype=np.float64)

    def index_to_world(self, ijk: np.ndarray) -> np.ndarray:
        ijk = np.asarray(ijk, dtype=np.float64)
        return np.asarray(self.origin) + (ijk * np.asarray(self.spacing)) @ self.matrix.T

    def world_to_index(self, xyz: np.ndarray) -> np.ndarray:
        """Continuous voxel indices of world points: (D^T (p - origin)) / spacing (D is orthonormal)."""
        xyz = np.asarray(xyz, dtype=np.float64)
        return ((xyz - np.asarray(self.origin)) @ self.matrix) / np.asarray(self.spacing)

    def index_to_world_matrix(self) -> np.ndarray:
        """4x4 affine taking homogeneous (i, j, k, 1) to world (x, y, z, 1)."""
        m = np.eye(4)
        m[:3, :3] = self.matrix * np.asarray(self.spacing)[None, :]
        m[:3, 3] = self.origin
        return m


def validate_geometry(spacing, origin, direction) -> Geometry:
    """Check geometry as the contract says; raise InvalidVolume naming the fault."""
    try:
        sp = np.asarray(spacing, dtype=np.float64).reshape(-1)
        org = np.asarray(origin, dtype=np.float64).reshape(-1)
        d = np.asarray(direction, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidVolume(f"geometry must be numbers: {exc}") from None
    if sp.shape != (3,):
        raise InvalidVolume(f"spacing must be 3 numbers [dx, dy, dz], got {np.asarray(spacing).tolist()}")
    if not np.all(np.isfinite(sp)) or np.any(sp <= 0):
        raise InvalidVolume(f"spacing must be finite and > 0 on every axis, got {sp.tolist()}")
    if org.shape != (3,) or not np.all(np.isfinite(org)):
        raise InvalidVolume(f"origin must be 3 finite numbers [x, y, z], got {np.asarray(origin).tolist()}")
    if d.shape != (3, 3) or not np.all(np.isfinite(d)):
        raise InvalidVolume(
            "direction must be a 3x3 matrix given as 3 rows of 3 finite numbers, got "
            f"{np.asarray(direction).tolist()}"
        )
    err = float(np.max(np.abs(d.T @ d - np.eye(3))))
    if err > ORTHONORMAL_TOL:
        raise InvalidVolume(
            f"direction must be orthonormal (max |D^T D - I| <= {ORTHONORMAL_TOL}); "
            f"got {d.tolist()} with max |D^T D - I| = {err:.3g}"
        )
    return Geometry(
        spacing=tuple(float(v) for v in sp),
        origin=tuple(float(v) for v in org),
        direction=tuple(tuple(float(v) for v in row) for row in d),
    )


def normalize_array(data: np.ndarray, max_bytes: int | None = None) -> np.ndarray:
    """Return the array as stored: C-ordered, native byte order, one of STORED_DTYPES; (nz, ny, nx), or
    (frames, nz, ny, nx) for several frames (a single frame is stored 3-D).

    Raises InvalidVolume (not 3-D or 4-D, an axis < 2 samples, a dtype we do not store, non-finite values) and
    VolumeTooLarge (over max_bytes: all frames together).
    """
    from server.errors import VolumeTooLarge

    if data.ndim == 4 and data.shape[0] == 1:
        data = data[0]
    if data.ndim not in (3, 4):
        raise InvalidVolume(
            f"the array must be 3-D with shape (nz, ny, nx), or 4-D (frames, nz, ny, nx); got {data.ndim}-D "
            f"shape {data.shape}"
        )
    if data.ndim == 4 and data.shape[0] < 1:
        raise InvalidVolume("a 4-D array (frames, nz, ny, nx) needs at least one frame; got shape "
                            f"{data.shape}")
    if min(data.shape[-3:]) < 2:
        nz, ny, nx = data.shape[-3:]
        raise InvalidVolume(
            f"every axis needs at least 2 samples; got dims [nx, ny, nz] = [{nx}, {ny}, {nz}]"
        )
    name = data.dtype.newbyteorder("=").name if data.dtype.byteorder not in ("=", "|") else data.dtype.name
    if name in TO_FLOAT32:
        target = np.dtype(np.float32)
    elif name in STORED_DTYPES:
        target = np.dtype(name)
    else:
        raise InvalidVolume(
            f"dtype {data.dtype.str} ({name}) is not supported; stored dtypes are {', '.join(STORED_DTYPES)} "
            f"(float64, int32 and uint32 are converted to float32)"
        )
    nbytes = int(np.prod(data.shape)) * target.itemsize
    if max_bytes is not None and nbytes > max_bytes:
        raise VolumeTooLarge(
            f"the volume needs {nbytes} bytes stored, over the limit of {max_bytes} bytes "
            "(VOXCAST_MAX_VOLUME_BYTES)"
        )
    out = np.ascontiguousarray(data, dtype=target)
    if target.kind == "f":
        bad = int(np.count_nonzero(~np.isfinite(out)))
        if bad:
            raise InvalidVolume(f"the data holds {bad} non-finite samples (NaN or Inf); every sample must "
                                "be finite")
    return out


@dataclass
class Volume:
    """A stored volume: data (nz, ny, nx) plus geometry and a name.

    A 4-D volume is made from a (frames, nz, ny, nx) array: `series` holds every frame and `data` is the one
    frame `frame` (0 unless `at_frame` chose another), so every query and the renderer read `data` alone.
    `value_range` always covers every frame.
    """

    id: str
    name: str
    data: np.ndarray
    geometry: Geometry
    value_range: tuple[float, float] = field(default=(0.0, 0.0))
    checksum: str = ""
    is_labels: bool = False  # uploaded as a segmentation (server/volumes/labels.py)
    segments: list[dict] | None = None  # a label volume's segments: {"label", "name", "color"}
    frame_interval_s: float | None = None  # seconds between frames, when the file said
    frame: int = 0  # which frame `data` is
    series: np.ndarray | None = None  # (frames, nz, ny, nx) when there are several frames, else None

    def __post_init__(self):
        if self.data.ndim == 4:
            self.series, self.data = self.data, self.data[self.frame]
        if self.value_range == (0.0, 0.0) and self.data.size:
            whole = self.series if self.series is not None else self.data
            self.value_range = (float(whole.min()), float(whole.max()))

    @property
    def frames(self) -> int:
        return 1 if self.series is None else int(self.series.shape[0])

    def at_frame(self, frame: int) -> Volume:
        """The same volume with `data` = that frame; InvalidRequest (422) outside [0, frames - 1]."""
        from server.errors import InvalidRequest

        if not 0 <= frame < self.frames:
            raise InvalidRequest(
                f"frame must be in [0, {self.frames - 1}] (volume {self.id} has {self.frames} "
                f"frame{'s' if self.frames > 1 else ''}); got {frame}"
            )
        if frame == self.frame:
            return self
        return replace(self, data=self.series[frame], frame=frame)

    @property
    def dims(self) -> tuple[int, int, int]:
        nz, ny, nx = self.data.shape
        return (nx, ny, nz)

    @property
    def nbytes(self) -> int:
        """Bytes of one frame (what one GPU texture holds)."""
        return int(math.prod(self.data.shape)) * self.data.dtype.itemsize

    @property
    def stored_bytes(self) -> int:
        """Bytes of every frame (the metadata's `bytes`)."""
        return self.nbytes * self.frames

    def info(self) -> dict:
        g = self.geometry
        return {
            "id": self.id,
            "name": self.name,
            "dims": list(self.dims),
            "dtype": self.data.dtype.name,
            "spacing": list(g.spacing),
            "origin": list(g.origin),
            "direction": [list(r) for r in g.direction],
            "range": [self.value_range[0], self.value_range[1]],
            "is_labels": self.is_labels,
            "segments": self.segments,
            "bytes": self.stored_bytes,
            "frames": self.frames,
            "frame_interval_s": self.frame_interval_s,
        }

    def world_corners(self) -> np.ndarray:
        """The domain's 8 corners in world coordinates, (8, 3)."""
        return self.geometry.index_to_world(box_corners((0, 0, 0), np.asarray(self.dims, np.float64) - 1))

    def world_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned world bounding box of the domain (min corner, max corner)."""
        w = self.world_corners()
        return w.min(axis=0), w.max(axis=0)
