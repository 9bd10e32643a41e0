"""A frame's error estimate (the Scene's `estimate_error`, the X-Error-Estimate header): pure NumPy.

About this technique
--------------------
The exact frame of a scene is its ray casting with the integrals exact (sample distance to 0), no early
termination and no reduced resolution. The service cannot render that, but its error as a function of
the sample distance d is, asymptotically, E(d) ~ K d^p for an integrator of order p. A COMPANION frame F2
of the same scene at d2 = d / r (r > 1: a finer step; r = 1/2, twice the step, when no finer one fits the
service's limits), at full resolution and without early termination, has the error ~ E(d) r^-p. Per pixel
and channel, F - F2 = E(d) - E(d2), and how that difference relates to E(d) depends on the error's KIND:

    smooth   the same sign and shape at both steps (Richardson):
                 |F - exact| ~ |F - F2| / |1 - r^-p|            (4/3 |F - F2| for p = 2, r = 2)
    noise    noise in the sample phase, independent between the two grids:
                 |F - exact| ~ |F - F2| / sqrt(1 + r^-2p)
    nested   whole pixels wrong at d and right at d2, or wrong at both by the same (a surface thinner than
             the step, missed): the finer frame's wrong pixels are among the coarser one's, so
             E(d)^2 = |F - F2|^2 + E(d2)^2 and
                 |F - exact| ~ |F - F2| / sqrt(|1 - r^-2p|)

The estimate's RMSE and max are those of that over R, G, B and A of every pixel. The parts of the error
that do not shrink with the step (reduced resolution, early termination: absent from F2) are in F - F2
whole and get the same factor; what both frames share (float32 rounding of the same ray, a surface thinner
than even d2) no difference between them can see.

Which integrator errs how was measured (`voxcast-bench`'s estimate-vs-true rows and the step sweeps of
docs/accuracy.md), and sets the error model of each mode (`error_model`):

    unshaded composite (trapezoid and exact segments), average   smooth, p = 2, r = 2
    shaded composite (the contract's normal jumps at every cell
      face, so the error depends on where the samples fall)       noise,  p = 1, r = 2
    MIP / MinIP (the refinement's bracket follows the grid)       noise,  p = 2, r = 2
    isosurface                                                    nested, p = 1/2, r = 8

Isosurfaces: the refined hit converges far faster than the step (alternating secant / bisection), so a
pixel that hits in both frames differs by float32 rounding only; the error is pixels whose ray crosses a
part of the surface thinner than the step (a chord c < d is missed with probability 1 - c / d), so the
squared error is linear in d (p = 1/2 for the RMSE) and the misses of the finer frame are, mostly, among
the coarser one's. A companion at half the step often misses what the frame misses (|F - F2| was 0.0-1.0
of the true error on the bench's CT bone and MRI skin, 0.0 where both step over the same thin bone); at
d / 8 it finds the thin parts (0.9-1.0; `python -m bench.iso_companion`), for about 8x the frame's
samples. Where d / 8 is over the service's limits the companion takes the finest
step that fits (d / 4, d / 2, else 2 d).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HALF_STEP = 2.0  # the companion frame's step is d / HALF_STEP (every mode but the isosurface)
ISO_STEP_RATIO = 8.0  # the isosurface's companion: d / 8 (finds surface parts thinner than d)
KINDS = ("smooth", "noise", "nested")


@dataclass(frozen=True)
class ErrorModel:
    """How a mode's error depends on the sample distance d (module docstring): E(d) ~ K d^order."""

    order: float
    kind: str  # one of KINDS
    ratio: float = HALF_STEP  # the preferred companion step is d / ratio

    def ratios(self) -> tuple[float, ...]:
        """The companion's d / d2 to try, best first: the preferred one, coarser halvings of it, then twice
        the step (for a frame already at the finest step the service allows)."""
        out, r = [], self.ratio
        while r >= HALF_STEP:
            out.append(r)
            r /= 2.0
        return (*out, 1.0 / HALF_STEP)


@dataclass(frozen=True)
class ErrorEstimate:
    rmse: float
    max: float

    def header(self) -> str:
        """The X-Error-Estimate header's value."""
        return f"rmse={self.rmse:.4g}; max={self.max:.4g}"


def error_model(mode: str, shaded: bool) -> ErrorModel:
    """The measured error model of a mode's frames (module docstring)."""
    if mode == "composite":
        return ErrorModel(1.0, "noise") if shaded else ErrorModel(2.0, "smooth")
    if mode == "average":
        return ErrorModel(2.0, "smooth")
    if mode == "isosurface":
        return ErrorModel(0.5, "nested", ISO_STEP_RATIO)
    return ErrorModel(2.0, "noise")  # mip, minip


def richardson_factor(ratio: float, order: float, kind: str = "smooth") -> float:
    """|F - exact| ~ factor |F - F2| for a companion frame F2 at d / ratio (module docstring)."""
    q = ratio ** -order
    if kind == "smooth":
        return 1.0 / abs(1.0 - q)
    if kind == "noise":
        return 1.0 / (1.0 + q * q) ** 0.5
    if kind == "nested":
        return 1.0 / abs(1.0 - q * q) ** 0.5
    raise ValueError(f"unknown error kind {kind!r} (one of {KINDS})")


def estimate(frame: np.ndarray, companion: np.ndarray, ratio: float, model: ErrorModel) -> ErrorEstimate:
    """The estimate from the frame (H, W, 4) and its companion at sample distance d / ratio."""
    diff = np.abs(np.asarray(frame, dtype=np.float64) - np.asarray(companion, dtype=np.float64))
    diff *= richardson_factor(ratio, model.order, model.kind)
    return ErrorEstimate(float(np.sqrt(np.mean(diff**2))), float(diff.max()))


def meets_aim(estimate_value: float, true_value: float) -> bool:
    """The contract's aim for an estimate: within a factor of 2 of the true error, or both below 1e-4."""
    return (true_value / 2 <= estimate_value <= 2 * true_value) or max(estimate_value, true_value) < 1e-4
