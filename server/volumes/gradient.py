"""The gradient magnitude of a volume's trilinear reconstruction, and its histogram (gradient-opacity editor).

The gradient is the contract's (shading, `gradient_opacity`): the analytic gradient of the trilinear
reconstruction, in data units per world unit. Inside a cell it varies; the histogram samples it once per
cell, at the cell's centre, where each index-axis component is the mean of the cell's four edge
differences along that axis. The direction matrix is orthonormal, so the world magnitude is
`|g_index / spacing|`. `GET /volumes/{id}/histogram?of=gradient` answers with edges over [0, max |g|].
"""

from __future__ import annotations

import numpy as np

from server.volumes.model import Volume

SLABS = 16  # cells along k per pass: bounds the float64 temporaries to 16 slices of the volume


def _centre_magnitudes(data: np.ndarray, k0: int, k1: int, spacing: np.ndarray) -> np.ndarray:
    """|grad| at the centres of the cells k0 <= k < k1 (all i, j), shape (k1 - k0, ny - 1, nx - 1)."""
    v = np.asarray(data[k0:k1 + 1], dtype=np.float64)
    dx = v[:, :, 1:] - v[:, :, :-1]  # edges along i
    gx = 0.25 * (dx[:-1, :-1] + dx[:-1, 1:] + dx[1:, :-1] + dx[1:, 1:])
    dy = v[:, 1:, :] - v[:, :-1, :]
    gy = 0.25 * (dy[:-1, :, :-1] + dy[:-1, :, 1:] + dy[1:, :, :-1] + dy[1:, :, 1:])
    dz = v[1:] - v[:-1]
    gz = 0.25 * (dz[:, :-1, :-1] + dz[:, :-1, 1:] + dz[:, 1:, :-1] + dz[:, 1:, 1:])
    return np.sqrt((gx / spacing[0]) ** 2 + (gy / spacing[1]) ** 2 + (gz / spacing[2]) ** 2)


def _passes(volume: Volume):
    data = volume.data
    spacing = np.asarray(volume.geometry.spacing, dtype=np.float64)
    cells = data.shape[0] - 1
    for k0 in range(0, cells, SLABS):
        yield _centre_magnitudes(data, k0, min(k0 + SLABS, cells), spacing)


def max_gradient(volume: Volume) -> float:
    """The largest cell-centre gradient magnitude (world units)."""
    return max(float(m.max()) for m in _passes(volume))


def gradient_histogram(volume: Volume, bins: int) -> dict:
    """{"edges", "counts"} of the cell-centre gradient magnitudes over [0, max] (1 for a constant volume)."""
    hi = max_gradient(volume)
    if not hi > 0:
        hi = 1.0
    counts = np.zeros(bins, dtype=np.int64)
    for m in _passes(volume):
        c, _ = np.histogram(m, bins=bins, range=(0.0, hi))
        counts += c
    return {"edges": np.linspace(0.0, hi, bins + 1).tolist(), "counts": counts.tolist()}
