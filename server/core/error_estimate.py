"""A frame's error estimate (the Scene's `estimate_error`, the X-Error-Estimate header): pure NumPy.

About this technique
--------------------
The exact frame of a scene is its ray casting with the integrals exact (sample distance to 0), no early
termination and no reduced resolution. The service cannot render that, but its error as a function of
the sample distance d is, asymptotically, E(d) ~ K d^p for an integrator of order p. A COMPANION frame F2
of the same scene at d2 = d / r (r = 2: half the step; r = 1/2, twice the step, when half the step is
over the service's limits), at full resolution and without early termination, has the error ~ E(d) r^-p.
Per pixel and channel, F - F2 = E(d) - E(d2), so (Richardson)

    |F - exact| ~ |F - F2| / |1 - r^-p|               where the error is SMOOTH in d (the same sign and
                                                       shape at both steps: 4/3 |F - F2| for p = 2),
    |F - exact| ~ |F - F2| / sqrt(1 + r^-2p)          where it behaves like NOISE in the sample phase
                                                       (uncorrelated between the two grids: 0.89 |F - F2|
                                                       for p = 1).

The estimate's RMSE and max are those of that over R, G, B and A of every pixel. The parts of the error
that do not shrink with the step (reduced resolution, early termination: absent from F2) are in F - F2
whole and get the same factor (over-estimated by at most 4/3).

Which integrator errs how was measured (`voxcast bench`'s estimate-vs-true rows, docs/accuracy.md):
unshaded composites (the trapezoid, and exact segment integration) and average are smooth and second
order; shaded composites are first order and noise-like (the contract's normal jumps at every cell face,
so the error depends on where the samples fall); MIP / MinIP are second order and noise-like (the
refinement's bracket follows the sample grid); isosurfaces are first order and noise-like (whole pixels
hit at one step and missed at the other).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HALF_STEP = 2.0  # the companion frame's step is d / HALF_STEP


@dataclass(frozen=True)
class ErrorEstimate:
    rmse: float
    max: float

    def header(self) -> str:
        """The X-Error-Estimate header's value."""
        return f"rmse={self.rmse:.4g}; max={self.max:.4g}"


def error_model(mode: str, shaded: bool) -> tuple[float, bool]:
    """(order p, smooth?) of the frame's error in the sample distance (module docstring)."""
    if mode == "composite":
        return (1.0, False) if shaded else (2.0, True)
    if mode == "average":
        return 2.0, True
    if mode == "isosurface":
        return 1.0, False
    return 2.0, False  # mip, minip


def richardson_factor(ratio: float, order: float, smooth: bool = True) -> float:
    """|F - exact| ~ factor |F - F2| for a companion frame F2 at d / ratio (module docstring)."""
    if smooth:
        return 1.0 / abs(1.0 - ratio ** -order)
    return 1.0 / (1.0 + ratio ** (-2.0 * order)) ** 0.5


def estimate(frame: np.ndarray, companion: np.ndarray, ratio: float, order: float,
             smooth: bool = True) -> ErrorEstimate:
    """The estimate from the frame (H, W, 4) and its companion at sample distance d / ratio."""
    diff = np.abs(np.asarray(frame, dtype=np.float64) - np.asarray(companion, dtype=np.float64))
    diff *= richardson_factor(ratio, order, smooth)
    return ErrorEstimate(float(np.sqrt(np.mean(diff**2))), float(diff.max()))
