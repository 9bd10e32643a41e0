"""The analytic scenes of the shadow measurements (issue 19): two Gaussian blobs on a 12^3 grid, the upper
one shadowing the lower, slab-like one, seen obliquely, and the hard lights. bench/shadow_step.py measures
on them and tests/gl/test_shadows.py asserts the targets on them, so both see the same scene."""

from __future__ import annotations

import numpy as np

N = 12  # samples per axis
SHADING = {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 8}
BLOB_CAM = {"position": [30, -20, 25], "target": [5.5, 5.5, 5.5], "up": [0, 0, 1], "fov_deg": 35}
SMOOTH_TF = {"color": [[0, 1, 0.7, 0.4], [1000, 1, 1, 1]], "opacity": [[0, 0], [1000, 0.5]]}
LIGHTS = {
    "oblique": [-0.4, 1.0, -0.7],
    "parallel-to-a-face": [0.0, 0.0, -1.0],  # from above: along the k faces of the grid
    "from-behind-the-camera": [-24.5, 25.5, -19.5],  # along the camera's forward: L = V
    "towards-the-camera": [24.5, -25.5, 19.5],
    # along a face diagonal: the shadow rays of the points with x = z leave the box through its edge
    # (x, z) = (11, 11), and those of the upper blob's top graze the edge on their way out
    "grazing-an-edge": [-1.0, 0.0, -1.0],
}


def two_blobs() -> np.ndarray:
    """A blob over a slab-like blob: the upper one shadows the lower one for a light from above."""
    k, j, i = np.mgrid[0:N, 0:N, 0:N].astype(np.float64)
    upper = np.exp(-((i - 5.5) ** 2 + (j - 5.5) ** 2 + (k - 8.5) ** 2) / 3.0)
    lower = np.exp(-((k - 2.5) ** 2) / 4.0) * np.exp(-(((i - 5.5) / 6) ** 4 + ((j - 5.5) / 6) ** 4))
    return (1000 * np.maximum(upper, lower)).astype(np.float32)
