"""The isosurface decides with the EXACT trilinear value on 8-bit data (modes/isosurface.glsl).

llvmpipe filters R8 textures with ~8-bit weights (up to 1.9 data units off across a 0 -> 255 cell,
bench/texture_filter.py); before the exact checks the 8-bit skin isosurface of the MRI never converged
(RMSE ~1e-2 at every sample distance). Here a uint8 ball with steep edges, shaded, against the float64
reference: the hit masks agree and where both hit the colour agrees to 1e-3 (with the
filtered values deciding, as before, it is 0.11).
"""

from __future__ import annotations

import numpy as np

from tests.gl.helpers import scene, volume
from tests.gl.test_vs_reference import compare_iso

CAM = {"position": [48, 36, 30], "target": [11.5, 11.5, 11.5], "up": [0, 0, 1], "fov_deg": 28}


def uint8_ball(n=24) -> np.ndarray:
    x = np.linspace(-1, 1, n)
    zz, yy, xx = np.meshgrid(x, x, x, indexing="ij")
    r = np.sqrt(xx**2 + 1.3 * yy**2 + 0.8 * zz**2)
    return np.round(255 / (1 + np.exp((r - 0.7) / 0.06))).astype(np.uint8)  # 0 -> 255 in ~2 voxels


def test_uint8_isosurface_matches_the_reference(gl, renderer):
    vol = volume(uint8_ball())
    tf = {"color": [[0, 0.9, 0.8, 0.7]], "opacity": [[0, 1]]}
    sc = scene(width=32, height=28, camera=CAM, transfer_function=tf, sample_distance=0.1, mode="isosurface",
               iso_value=60.0, shading={"ambient": 0.1, "diffuse": 0.8, "specular": 0.4, "shininess": 20},
               background=[0.1, 0.2, 0.3])
    compare_iso(gl, renderer, vol, sc, tol=1e-3)
