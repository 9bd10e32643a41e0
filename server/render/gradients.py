"""Precomputed gradients (GRADIENT_TEXTURE variants): one filtered fetch per shaded sample instead of eight.

Status: measured and NOT used by any service setting (docs/performance.md): on the real MRI the exact
gradient gives the lower error at equal time, in still and interactive frames alike, and these cost 6
bytes a voxel. The variants compile on first use (tests; the peer benchmark's pregrad curve).

About this approximation
------------------------
The contract's normal is the gradient of the TRILINEAR reconstruction, which the exact path computes
from the cell's 8 samples (shaders/common/volume.glsl). Here each sample gets the central difference
(g_i = (v_{i+1} - v_{i-1}) / 2 per axis, one-sided on the domain's faces) and the shader filters these
trilinearly. For a field that is linear per cell the two agree; elsewhere they differ by O(h^2 f''') in
the gradient's direction inside smooth regions but by up to a cell's change of slope at sharp edges, so
the shading of thin, sharp features is softened (what VTK's and most GPU ray casters do). Measured in
tests/gl/test_gradients.py and docs/performance.md.

Storage: RGB16F (6 bytes a voxel), in data units per index step times the plan's value_norm (a power of
two ~ 1 / max|v|, so every component is within float16's range; half precision keeps the direction to
~1e-3). Made lazily, on the first frame of a volume that asks for them, slab by slab (bounded host memory),
counted in the GPU budget and released with the volume (server/render/textures.py).
"""

from __future__ import annotations

import numpy as np

SLAB = 16  # z-slices computed at a time (plus a halo slice on each side)


def central_differences(data: np.ndarray, norm: float) -> np.ndarray:
    """(nz, ny, nx, 3) float16: (d/di, d/dj, d/dk) of the data by central differences (one-sided at the
    faces), times `norm`. data is (nz, ny, nx); every axis has >= 2 samples."""
    nz = data.shape[0]
    out = np.empty(data.shape + (3,), dtype=np.float16)
    for z0 in range(0, nz, SLAB):
        z1 = min(z0 + SLAB, nz)
        a, b = max(z0 - 1, 0), min(z1 + 1, nz)
        slab = data[a:b].astype(np.float32) * np.float32(norm)
        gz, gy, gx = np.gradient(slab, axis=(0, 1, 2))
        out[z0:z1, ..., 0] = gx[z0 - a : z0 - a + (z1 - z0)]
        out[z0:z1, ..., 1] = gy[z0 - a : z0 - a + (z1 - z0)]
        out[z0:z1, ..., 2] = gz[z0 - a : z0 - a + (z1 - z0)]
    return out
