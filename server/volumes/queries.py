"""Queries on a stored volume that need no GL: reconstruction at points, histogram, slice images.

Reconstruction follows the contract: samples sit at grid vertices, the domain is [0, n-1] per index axis,
trilinear ("linear") or nearest sample (index floor(x + 0.5)), and points outside are None.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from server.errors import InvalidRequest
from server.volumes.model import Volume

# Continuous indices within this distance of the domain (in voxels) count as on its face: world->index
# through a rotation can land a point that lies exactly on a face at -1e-15.
DOMAIN_EPS = 1e-6


def sample_indices(data: np.ndarray, ijk: np.ndarray, interpolation: str = "linear") -> np.ndarray:
    """Reconstruct values at continuous indices ijk (N, 3); NaN where outside the domain."""
    nz, ny, nx = data.shape
    n = np.array([nx, ny, nz], dtype=np.float64)
    ijk = np.asarray(ijk, dtype=np.float64).reshape(-1, 3)
    inside = np.all((ijk >= -DOMAIN_EPS) & (ijk <= n - 1 + DOMAIN_EPS), axis=1)
    out = np.full(len(ijk), np.nan)
    if not inside.any():
        return out
    p = np.clip(ijk[inside], 0.0, n - 1)
    if interpolation == "nearest":
        idx = np.floor(p + 0.5).astype(np.int64)
        idx = np.minimum(idx, (n - 1).astype(np.int64))
        out[inside] = data[idx[:, 2], idx[:, 1], idx[:, 0]]
        return out
    i0 = np.minimum(np.floor(p).astype(np.int64), (n - 2).astype(np.int64))
    f = p - i0
    acc = np.zeros(len(p))
    for dz in (0, 1):
        wz = f[:, 2] if dz else 1 - f[:, 2]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1 - f[:, 1]
            for dx in (0, 1):
                wx = f[:, 0] if dx else 1 - f[:, 0]
                v = data[i0[:, 2] + dz, i0[:, 1] + dy, i0[:, 0] + dx].astype(np.float64)
                acc += wx * wy * wz * v
    out[inside] = acc
    return out


def probe(volume: Volume, points, interpolation: str) -> list[float | None]:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    vals = sample_indices(volume.data, volume.geometry.world_to_index(pts), interpolation)
    return [None if np.isnan(v) else float(v) for v in vals]


def histogram(volume: Volume, bins: int) -> dict:
    lo, hi = volume.value_range
    if hi <= lo:  # a constant volume: one value, give it a unit-wide range so edges increase
        hi = lo + 1.0
    counts = np.zeros(bins, dtype=np.int64)
    edges = np.linspace(lo, hi, bins + 1)
    # chunked over k so a large volume is not converted to float64 whole
    flat = volume.data.reshape(volume.data.shape[0], -1)
    for plane in flat:
        c, _ = np.histogram(plane, bins=bins, range=(lo, hi))
        counts += c
    return {"edges": edges.tolist(), "counts": counts.tolist()}


AXES = {"i": 2, "j": 1, "k": 0}  # index axis -> numpy axis of the (nz, ny, nx) array


def slice_plane(volume: Volume, axis: str, index: int) -> np.ndarray:
    """The index-aligned plane as a 2-D array: rows along the next-slower axis, row 0 = index 0.

    axis k -> rows j, columns i;  axis j -> rows k, columns i;  axis i -> rows k, columns j.
    """
    if axis not in AXES:
        raise InvalidRequest(f"axis must be one of i, j, k; got {axis!r}")
    n = volume.dims["ijk".index(axis)]
    if not 0 <= index < n:
        raise InvalidRequest(f"index must be in [0, {n - 1}] for axis {axis}; got {index}")
    return np.take(volume.data, index, axis=AXES[axis])


def slice_png(volume: Volume, axis: str, index: int, window: float | None, level: float | None,
              threshold: float | None = None) -> bytes:
    """An index-aligned slice as an 8-bit PNG with window/level (window_png)."""
    return window_png(volume, slice_plane(volume, axis, index).astype(np.float64), window, level, threshold)


def window_png(volume: Volume, plane: np.ndarray, window: float | None, level: float | None,
               threshold: float | None = None) -> bytes:
    """Window/level values to 8-bit grey: (v - (level - window/2)) / window, clamped to [0, 1].

    window and level default to the volume's value range. With a threshold, samples >= threshold are tinted
    red (an RGB image) so a person sees the segmented part. NaN (outside the domain) is black, never tinted.
    """
    lo, hi = volume.value_range
    if window is None:
        window = hi - lo if hi > lo else 1.0
    if level is None:
        level = (lo + hi) / 2
    if not np.isfinite(window) or window <= 0:
        raise InvalidRequest(f"window must be > 0; got {window}")
    if not np.isfinite(level):
        raise InvalidRequest(f"level must be finite; got {level}")
    outside = np.isnan(plane)
    grey = np.clip((plane - (level - window / 2)) / window, 0.0, 1.0)
    g8 = np.round(np.where(outside, 0.0, grey) * 255).astype(np.uint8)
    if threshold is None:
        img = Image.fromarray(g8)
    else:
        rgb = np.stack([g8, g8, g8], axis=-1)
        mask = ~outside & (np.where(outside, -np.inf, plane) >= threshold)
        rgb[mask] = (0.5 * rgb[mask] + np.array([127.5, 0, 0])).astype(np.uint8)
        img = Image.fromarray(rgb)
    buf = io.BytesIO()
    img.save(buf, format="PNG", compress_level=1)
    return buf.getvalue()
