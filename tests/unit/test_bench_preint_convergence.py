"""bench/preint_convergence.py's optical-depth account (docs/accuracy.md, "Pre-integration on a smooth
TF"): the leading-order formula for the difference of the two integrators' optical depths holds."""

from __future__ import annotations

import numpy as np

from bench.preint_convergence import optical_depth
from bench.run import load_bench
from bench.scenes import MRI_PATH, scene_of


def test_the_pre_integrated_minus_trapezoidal_depth_is_the_predicted_bend_term():
    """On the CT phantom (24 voxels, 16 x 16 px, every 3rd ray) tau_pre - tau_trap follows
    -(d^2 / 12) integral sigma''(v) v'^2 ds: correlated > 0.9 per ray, and its least-squares factor tends
    to 1 as d halves (measured 0.78, 0.92, 1.05 at d = 1, 0.5, 0.25)."""
    vols, scenes, _ = load_bench(24, MRI_PATH, "ct_composite")
    bv = vols["ct_phantom"]
    sc = scene_of({**scenes[0].scene, "width": 16, "height": 16})
    fits = []
    for d in (1.0, 0.5, 0.25):
        a = optical_depth(bv.data, bv.geometry, sc, d, 3)
        assert len(a) > 20 and np.sqrt(np.mean(a[:, 2] ** 2)) > 1e-3  # the rays see the head
        assert np.corrcoef(a[:, 2], a[:, 3])[0, 1] > 0.9, d
        fits.append(float(np.sum(a[:, 2] * a[:, 3]) / np.sum(a[:, 3] ** 2)))
    assert abs(fits[-1] - 1) < abs(fits[0] - 1) and abs(fits[-1] - 1) < 0.15, fits
