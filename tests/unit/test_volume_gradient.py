"""The gradient-magnitude histogram samples the reference's gradient (trilinear, world) at cell centres."""

from __future__ import annotations

import numpy as np
import pytest

from server.core.reference_tf import FieldRef
from server.volumes.gradient import gradient_histogram, max_gradient
from server.volumes.model import Geometry, Volume


def test_cell_centre_magnitudes_are_the_reference_gradient_on_oblique_anisotropic_data():
    rng = np.random.default_rng(3)
    data = rng.integers(0, 4000, size=(19, 6, 7)).astype(np.int16)  # 19 slices: two passes of 16
    c, s = np.cos(0.4), np.sin(0.4)
    geom = Geometry(spacing=(0.3, 1.7, 2.5), origin=(4.0, -1.0, 2.0),
                    direction=((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))
    vol = Volume("x", "x", data, geom)
    k, j, i = np.mgrid[0:18, 0:5, 0:6]
    centres = np.stack([i, j, k], axis=-1).reshape(-1, 3) + 0.5
    _, g = FieldRef(data, geom).value_and_gradient(centres)
    mags = np.linalg.norm(g, axis=1)
    hi = max_gradient(vol)
    assert hi == pytest.approx(mags.max(), rel=1e-13)  # the same sums in another order
    h = gradient_histogram(vol, 50)
    want, _ = np.histogram(np.minimum(mags, hi), bins=50, range=(0.0, hi))
    assert h["counts"] == want.tolist()
    assert sum(h["counts"]) == 18 * 5 * 6
