"""Exact integration of composite segments over the piecewise-linear transfer function ("preintegration").

About this technique
--------------------
The march sees a ray as segments of world length d whose reconstructed value runs from v0 (front) to v1
(back). Point-sampling the TF at segment ends misses whatever the TF does between v0 and v1: a thin
opacity spike narrower than one step's value change aliases into missing or striped layers. Pre-
integration (Engel, Kraus & Ertl 2001) integrates the segment assuming the value runs LINEARLY along it.
Their 2D table over (v0, v1) has a resolution, and a spike narrower than a few of its nodes is smeared or
lost whatever the step (256 nodes over 65535 units of uint16 data are 257 units apart). So the TF is not
tabulated at all: the segment is split where its value crosses a TF point, and each part is integrated
in closed form where one exists:

* The TF is a list of PIECES between consecutive distinct points of the colour and opacity lists; on a
  piece both alpha and c are linear in v, and the two ends carry the one-sided limits (so a step is two
  pieces meeting with different values, and the value exactly at a step is the piece above it: the
  contract's "last point"). The first and last pieces are the constant extensions.
* Along a part of a segment inside one piece, alpha runs linearly from a0 to a1 over world length l, so
  its optical depth is exact: tau = l / unit_distance * mean(-ln(1 - alpha)), and the mean of -ln(b) for
  b = 1 - alpha linear from b0 to b1 is 1 - (b0 ln b0 - b1 ln b1) / (b0 - b1) (a series near b0 = b1;
  finite when one end is alpha = 1, infinite only for alpha = 1 on the whole part: opaque at once).
* Its colour: c is linear too, so C = c0 alpha + (c1 - c0) (integral_0^1 T(t) dt - T(1)), T the
  transmittance inside the part. That integral is taken from the exact depths of the part and of its
  first half (`colour_weight`): exact when c is constant (every TF with constant colour under each
  opacity feature) or the extinction is, second order for small depth, and otherwise within 0.11 of
  the colour change across the part (2.8e-4 on average where alpha < 0.9 and the depth < 3; measured
  over random parts, tests/unit/test_preintegration.py). The change shrinks with the step.
* The parts are composited front to back, exact exponentials throughout.

So the only approximation is the value's linearity between the two samples (exact on fields linear along
the ray), plus that colour rule; nothing depends on the data range or the TF's narrowest feature. The
shader (shaders/modes/composite.glsl) walks the pieces from the one holding v0 to the one holding v1,
carrying the piece index along the ray (a binary search only at the ray's entry), so a segment that
crosses no TF point costs one part. `integrate_segments` is the same arithmetic in float64 NumPy, for
tests and measurements. Values on the GPU are scaled by the plan's u_value_norm (a power of two: exact).

The last (and a jittered first) segment is shorter than d: it is integrated with its true length, no
scaling needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from server.core.transfer import piecewise

# The service integrates this way by default only where it lowers the error (docs/accuracy.md): when the
# TF's opacity has a feature (a step, or a piece between two different opacities) narrower than this
# fraction of the data range. It is exact for values varying linearly along a segment; the point-sampled
# trapezoid is exact for extinction varying linearly, and on a smooth TF over smooth data its errors cancel
# along the ray (measured: Colin27 MRI, TF pieces >= 16 % of the range), while narrow features alias.
SHARP_FEATURE_FRACTION = 0.1
SENTINEL = 1e30  # the unbounded ends of the first and last piece, in normalised values (|v| <= 4 there)
SERIES_RATIO = 0.1  # |b0 - b1| / (b0 + b1) below which mean(-ln b) takes its series (float32 cancellation)


@dataclass(frozen=True)
class Pieces:
    """The TF as pieces: piece p spans [lo[p], hi[p]) in data values (the first from -inf, the last to
    +inf); rgba_lo[p] is the TF at lo[p] from above, rgba_hi[p] at hi[p] from below; linear between."""

    lo: np.ndarray  # (P,)
    hi: np.ndarray  # (P,)
    rgba_lo: np.ndarray  # (P, 4)
    rgba_hi: np.ndarray  # (P, 4)

    @property
    def count(self) -> int:
        return len(self.lo)

    def texture(self, value_scale: float) -> np.ndarray:
        """(3, P, 4) float32 for the GPU: row 0 (lo, hi, 0, 0) in values times value_scale (+-SENTINEL at
        the unbounded ends), row 1 rgba_lo, row 2 rgba_hi."""
        bounds = np.zeros((self.count, 4))
        bounds[:, 0] = np.where(np.isfinite(self.lo), self.lo * value_scale, -SENTINEL)
        bounds[:, 1] = np.where(np.isfinite(self.hi), self.hi * value_scale, SENTINEL)
        return np.stack([bounds, self.rgba_lo, self.rgba_hi]).astype(np.float32)

    def piece_of(self, v) -> np.ndarray:
        """Index of the piece holding v (the piece above at a point: the contract's value at a step)."""
        return np.searchsorted(self.lo[1:], np.asarray(v, dtype=np.float64), side="right")

    def at(self, p, v) -> np.ndarray:
        """rgba of piece p (array) at v, linear between its ends (constant on the unbounded ones)."""
        lo, hi = self.lo[p], self.hi[p]
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(np.isfinite(lo) & np.isfinite(hi), (v - lo) / (hi - lo), 0.0)
        w = np.clip(w, 0.0, 1.0)[..., None]
        return self.rgba_lo[p] * (1 - w) + self.rgba_hi[p] * w


def _limit_from_below(points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One channel's limit from below at x: the FIRST point at a listed value, else linear interpolation;
    constant beyond the end points. (The limit from above is transfer.piecewise: the last point.)"""
    xs, ys = points[:, 0], points[:, 1]
    k = np.searchsorted(xs, x, side="left")  # the first point >= x
    j = np.clip(k - 1, 0, len(xs) - 1)
    kk = np.clip(k, 0, len(xs) - 1)
    inner = (k > 0) & (k < len(xs))  # xs[k - 1] < x <= xs[k], so the width is > 0
    w = np.where(inner, (x - xs[j]) / np.where(inner, xs[kk] - xs[j], 1.0), 0.0)
    y = ys[j] + w * (ys[kk] - ys[j])
    return np.where(k == 0, ys[0], np.where(k >= len(xs), ys[-1], y))


def tf_pieces(color, opacity) -> Pieces:
    """The pieces of a TF given as the contract's colour [[v, r, g, b]] and opacity [[v, a]] lists."""
    c = np.asarray(color, dtype=np.float64)
    o = np.asarray(opacity, dtype=np.float64)
    knots = np.unique(np.concatenate([c[:, 0], o[:, 0]]))
    lo = np.concatenate([[-np.inf], knots])
    hi = np.concatenate([knots, [np.inf]])
    chans = [c[:, [0, ch]] for ch in (1, 2, 3)] + [o]

    above = np.stack([piecewise(p, knots) for p in chans], axis=-1)
    below = np.stack([_limit_from_below(p, knots) for p in chans], axis=-1)
    rgba_lo = np.concatenate([below[:1], above])  # the first piece: the constant extension below
    rgba_hi = np.concatenate([below, above[-1:]])
    return Pieces(lo, hi, rgba_lo, rgba_hi)


def mean_extinction(a0, a1) -> np.ndarray:
    """mean of -ln(1 - alpha) for alpha linear from a0 to a1 (per unit_distance; inf only when both are 1).
    The same branches as the shader's, in float64."""
    b0 = 1.0 - np.minimum(np.asarray(a0, dtype=np.float64), 1.0)
    b1 = 1.0 - np.minimum(np.asarray(a1, dtype=np.float64), 1.0)
    bm = 0.5 * (b0 + b1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(bm > 0, 0.5 * (b0 - b1) / bm, 0.0)
        r2 = r * r
        series = -np.log(bm) + r2 * (1 / 6 + r2 * (1 / 20 + r2 / 42))
        xlogx0 = np.where(b0 > 0, b0 * np.log(b0), 0.0)
        xlogx1 = np.where(b1 > 0, b1 * np.log(b1), 0.0)
        direct = 1.0 - (xlogx0 - xlogx1) / (b0 - b1)
    out = np.where(np.abs(r) < SERIES_RATIO, series, direct)
    return np.where(bm > 0, out, np.inf)


def _w0(x: np.ndarray) -> np.ndarray:
    """Where emission is centred (fraction of the part's length) in a part of constant extinction and
    optical depth x: 1/x - 1/(e^x - 1), its series below 0.5."""
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        direct = 1.0 / x - 1.0 / np.expm1(x)
    return np.where(x < 0.5, 0.5 - x * (1 / 12 - x * x * (1 / 720 - x * x / 30240)), direct)


def _e12(x: np.ndarray) -> np.ndarray:
    """integral_0^1 t (1 - t) e^(-x t) dt = (x - 2 + (x + 2) e^-x) / x^3, its series below 1."""
    series = sum((-x) ** k / math.factorial(k) / ((k + 2) * (k + 3)) for k in range(8))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        direct = (x - 2.0 + (x + 2.0) * np.exp(-x)) / x**3
    return np.where(x < 1.0, series, direct)


def colour_weight(tau: np.ndarray, tau_half: np.ndarray) -> np.ndarray:
    """w such that a part's emission is (c0 + (c1 - c0) w) alpha when c is linear along it: w =
    (integral_0^1 T dt - T(1)) / alpha, from the exact depths of the whole part (tau) and of its first
    half (tau_half). T is exp(-tau t) times a correction R taken as the parabola through R(0) = R(1) = 1
    and R(1/2) = exp(tau / 2 - tau_half): exact for constant extinction, second order for small depth,
    and kept within what a decreasing T allows; when the halves differ by more than one in depth, the
    halves are taken with constant extinction each."""
    tau = np.asarray(tau, dtype=np.float64)
    tau_half = np.asarray(tau_half, dtype=np.float64)
    tau2 = tau - tau_half
    alpha = -np.expm1(-tau)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        q = np.exp(-tau_half) * -np.expm1(-tau2) / alpha  # the share absorbed in the second half
        kappa = np.expm1(0.5 * tau - tau_half)
        smooth = np.clip(_w0(tau) + 4.0 * kappa * _e12(tau) / alpha, 0.5 * q, 0.5 * (1.0 + q))
        halves = 0.5 * (1.0 - q) * _w0(tau_half) + q * (0.5 + 0.5 * _w0(tau2))
    w = np.where(np.abs(tau_half - 0.5 * tau) > 1.0, halves, smooth)
    return np.where(alpha > 0, np.nan_to_num(w, nan=0.0), 0.5)


def integrate_part(fa, fb, length, unit_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """(C (..., 3), alpha (...)) of a part of a segment inside one piece: the TF runs linearly from rgba fa
    (where the ray enters the part) to fb over world length `length` (module docstring)."""
    fa, fb = np.asarray(fa, dtype=np.float64), np.asarray(fb, dtype=np.float64)
    length = np.asarray(length, dtype=np.float64)
    a0, a1 = fa[..., 3], fb[..., 3]
    with np.errstate(invalid="ignore"):
        tau = np.where(length > 0, length * mean_extinction(a0, a1) / unit_distance, 0.0)
        tau_half = np.where(length > 0, 0.5 * length * mean_extinction(a0, 0.5 * (a0 + a1)) / unit_distance,
                            0.0)
    alpha = -np.expm1(-tau)
    w = colour_weight(np.where(np.isfinite(tau), tau, 1e30), np.where(np.isfinite(tau_half), tau_half, 1e30))
    c = fa[..., :3] + (fb[..., :3] - fa[..., :3]) * w[..., None]
    return c * alpha[..., None], alpha


def integrate_segments(pieces: Pieces, v0, v1, length, unit_distance: float) -> np.ndarray:
    """(..., 4): premultiplied colour and alpha of segments whose value runs linearly from v0 to v1 over
    world length `length`, split at the TF's points (what the shader computes, in float64)."""
    v0, v1 = np.broadcast_arrays(np.asarray(v0, dtype=np.float64), np.asarray(v1, dtype=np.float64))
    length = np.broadcast_to(np.asarray(length, dtype=np.float64), v0.shape)
    col = np.zeros(v0.shape + (3,))
    trans = np.ones(v0.shape)
    lo_v, hi_v = np.minimum(v0, v1), np.maximum(v0, v1)
    span = hi_v - lo_v
    up = v1 >= v0
    order = range(pieces.count)
    first = pieces.piece_of(v0)
    for direction in (True, False):
        for p in order if direction else reversed(order):
            a = np.maximum(lo_v, pieces.lo[p])
            b = np.minimum(hi_v, pieces.hi[p])
            flat = (span == 0) & (first == p)  # homogeneous: the piece holding the value
            part = (up == direction) & (((b > a) & (span > 0)) | flat)
            if not part.any():
                continue
            enter, leave = (a, b) if direction else (b, a)
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = np.where(span > 0, (b - a) / np.where(span > 0, span, 1.0), 1.0)
            pc = np.full(v0.shape, p)
            c, al = integrate_part(pieces.at(pc, enter), pieces.at(pc, leave), length * frac, unit_distance)
            col = np.where(part[..., None], col + trans[..., None] * c, col)
            trans = np.where(part, trans * (1.0 - al), trans)
    return np.concatenate([col, (1.0 - trans)[..., None]], axis=-1)


def tf_is_sharp(opacity, value_range: tuple[float, float]) -> bool:
    """Whether the opacity has a step or a piece narrower than SHARP_FEATURE_FRACTION of the data range,
    among the pieces that meet the data range (where the opacity changes)."""
    o = np.asarray(opacity, dtype=np.float64)
    lo, hi = float(value_range[0]), float(value_range[1])
    if len(o) < 2 or not hi > lo:
        return False
    x0, x1, a0, a1 = o[:-1, 0], o[1:, 0], o[:-1, 1], o[1:, 1]
    live = (a0 != a1) & (x1 >= lo) & (x0 <= hi)
    return bool(np.any((x1 - x0)[live] < SHARP_FEATURE_FRACTION * (hi - lo)))
