"""Transfer functions: exact evaluation, the lookup table the GPU samples, and opacity correction.

The contract's TF is piecewise linear over data values, constant beyond the end points; at a repeated value
the first point is the limit from below and the last the limit from above (a step), and the function takes
the last point's value at exactly that value. `alpha` is the opacity of a path of length `unit_distance`:
extinction `sigma = -ln(1 - alpha) / unit_distance`, so a step of length d has opacity
`1 - (1 - alpha)^(d / unit_distance)` (alpha = 1 is opaque at once).

About the lookup table (what the shader samples with linear filtering):
- It spans the data range narrowed to the span of the TF's points (the TF is constant beyond them),
  widened by one cell on each side so a step at an end point keeps its limit from below / above.
- Its entries sit on a DYADIC grid when the range's ends allow it: value = e * h for integers e, with h
  a power of two, so every TF point at a multiple of h (every integer point whenever h <= 1) is an entry
  exactly, and the entry AT a step holds the last point's value, as the contract says. When an end of
  the range is not a multiple of h (e.g. full-range 16-bit data), a uniform grid whose first and last
  inner entries are exactly the ends is used instead.
- Size: a budget of max(8192, 4 per data unit) entries for integer data, 8192 for float data, never more
  than 16384 (the GL_MAX_TEXTURE_SIZE every GL 4.5 driver has); h is the smallest power of two within
  the budget (dyadic grid) or exactly the budget (uniform grid). A TF over the full range of uint8
  data: h = 1/32; 12-bit data [0, 4095]: h = 4095/16379 (uniform; [0, 4096] would be dyadic with h = 1/2);
  full-range 16-bit data: h = 65535/16379 ~ 4.
- Error: entries are the exact TF, and between entries the table is linear, so it is EXACT on every
  piece whose end points are entries (always, for integer points when h <= 1); a point between entries
  costs at most |slope change| * h / 4 within that cell, and a step at a non-entry value becomes a ramp
  over the one cell holding it. A step at an entry s ramps over [s - h, s): values there blend the two
  limits. On NVIDIA the filter weights are 8-bit (1/256 of a cell), adding at most |slope| * h / 512."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

TABLE_BUDGET = 8192  # entries at most for float data (the dyadic grid then has 4096 to 8192)
MAX_TABLE_SIZE = 16384  # GL 4.5's minimum GL_MAX_TEXTURE_SIZE: portable to every driver
ENTRIES_PER_UNIT_INTEGER = 4


def piecewise(points: np.ndarray, x) -> np.ndarray:
    """Evaluate one piecewise-linear channel given as (n, 2) [value, y] points, with the contract's steps."""
    pts = np.asarray(points, dtype=np.float64)
    xs, ys = pts[:, 0], pts[:, 1]
    x = np.asarray(x, dtype=np.float64)
    i = np.searchsorted(xs, x, side="right") - 1  # the LAST point at or below x: right limit at a step
    inner = (i >= 0) & (i < len(xs) - 1)
    j = np.clip(i, 0, len(xs) - 1)
    k = np.clip(i + 1, 0, len(xs) - 1)
    x0, x1 = xs[j], xs[k]
    # inner points have x0 <= x < x1, so x1 > x0 (a step's points never bracket x)
    w = np.where(inner, (x - x0) / np.where(inner, x1 - x0, 1.0), 0.0)
    y = ys[j] + w * (ys[k] - ys[j])
    return np.where(i < 0, ys[0], np.where(i >= len(xs) - 1, ys[-1], y))


def evaluate(color, opacity, x) -> np.ndarray:
    """RGBA of the TF at data values x (float64, shape x.shape + (4,))."""
    c = np.asarray(color, dtype=np.float64)
    o = np.asarray(opacity, dtype=np.float64)
    chans = [piecewise(c[:, [0, ch]], x) for ch in (1, 2, 3)] + [piecewise(o, x)]
    return np.stack(chans, axis=-1)


@dataclass(frozen=True)
class ValueTable:
    """A table over data values: entry e (along each table axis) sits at lo + e (hi - lo) / (N - 1)."""

    lo: float
    hi: float
    rgba: np.ndarray  # (N, 4) or (N, N, 4) float32

    @property
    def size(self) -> int:
        return int(self.rgba.shape[0])

    @property
    def resolution(self) -> float:
        return (self.hi - self.lo) / (self.size - 1)

    def coord_affine(self) -> tuple[float, float]:
        """(a, b) such that the texture coordinate of value v is a v + b (texel centres at (e + 0.5) / N)."""
        n = self.size
        a = (n - 1) / (n * (self.hi - self.lo))
        return a, 0.5 / n - self.lo * a


@dataclass(frozen=True)
class TransferTable(ValueTable):
    """The sampled TF: entry e holds the exact TF at lo + e (hi - lo) / (N - 1); rgba (N, 4) is straight
    (not premultiplied) colour + alpha."""

    def lookup(self, x) -> np.ndarray:
        """What the GPU's linear filter returns (for tests): linear interpolation between entries."""
        e = np.clip((np.asarray(x, dtype=np.float64) - self.lo) / self.resolution, 0, self.size - 1)
        return np.stack([np.interp(e, np.arange(self.size), self.rgba[:, ch]) for ch in range(4)], axis=-1)

    @functools.cached_property  # the tables are cached per TF (render/plan.py): once per TF, not per frame
    def constant_ends(self) -> tuple[float, float]:
        """(v_lo, v_hi): the table, linearly filtered and clamped at its ends, returns its first entry for
        every value <= v_lo and its last for every value >= v_hi (MIP / MinIP: an extreme past them gives
        the same pixel). Each is one entry inside the run of entries equal to the end's, so that no float32
        rounding of a texture coordinate reaches an entry outside it (v_lo > v_hi: a constant table)."""
        rgba = self.rgba
        n = self.size
        last = np.all(rgba == rgba[-1], axis=1)[::-1]  # from the top entry down: equal to the last one
        first = np.all(rgba == rgba[0], axis=1)
        top = n - (int(np.argmin(last)) if not last.all() else n)  # the run equal to the last: top .. n-1
        bottom = (int(np.argmin(first)) if not first.all() else n) - 1  # equal to the first: 0 .. bottom
        return self.lo + (bottom - 1) * self.resolution, self.lo + (top + 1) * self.resolution


def table_size(lo: float, hi: float, integer_data: bool) -> int:
    """The most entries the table may have for data spanning [lo, hi] (before the dyadic rounding)."""
    if not integer_data:
        return TABLE_BUDGET
    want = int(np.ceil(ENTRIES_PER_UNIT_INTEGER * (hi - lo))) + 1
    return int(np.clip(want, TABLE_BUDGET, MAX_TABLE_SIZE - 2))


def build_table(color, opacity, value_range: tuple[float, float], integer_data: bool) -> TransferTable:
    """The lookup table of a TF for data whose values lie in value_range."""
    c = np.asarray(color, dtype=np.float64)
    o = np.asarray(opacity, dtype=np.float64)
    dmin, dmax = float(value_range[0]), float(value_range[1])
    kmin = min(c[0, 0], o[0, 0])
    kmax = max(c[-1, 0], o[-1, 0])
    lo, hi = max(kmin, dmin), min(kmax, dmax)
    if not hi > lo:  # the TF is constant over the data, or has only steps in it: sample the data range
        lo, hi = dmin, dmax
    if not hi > lo:  # constant volume
        lo, hi = dmin - 0.5, dmin + 0.5
    budget = table_size(lo, hi, integer_data)
    # (A) a dyadic grid, entries at multiples of a power of two h: every TF point that is a multiple of
    # h (every integer point when h <= 1) is an entry, so steps there are exact. Used when both ends are
    # entries too; otherwise (B) a uniform grid from lo to hi, exact at both ends.
    h = 2.0 ** math.ceil(math.log2((hi - lo) / (budget - 5)))
    if lo % h == 0 and hi % h == 0:
        x = np.arange(round(lo / h) - 1, round(hi / h) + 2, dtype=np.float64) * h
    else:
        h = (hi - lo) / (budget - 3)
        x = lo + (np.arange(budget, dtype=np.float64) - 1) * h
        x[1], x[-2] = lo, hi  # exactly, whatever the rounding of the products
    return TransferTable(float(x[0]), float(x[-1]), evaluate(c, o, x).astype(np.float32))


def extinction(alpha, unit_distance: float) -> np.ndarray:
    """sigma(alpha) = -ln(1 - alpha) / unit_distance (inf where alpha = 1)."""
    a = np.asarray(alpha, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return -np.log1p(-a) / unit_distance


def opacity_correct(alpha, length, unit_distance: float) -> np.ndarray:
    """Opacity of a path of `length` through material of TF opacity alpha: 1 - (1 - alpha)^(length/unit)."""
    a = np.asarray(alpha, dtype=np.float64)
    with np.errstate(divide="ignore"):  # alpha = 1: log1p(-1) = -inf, giving opacity 1 as the contract says
        return -np.expm1(np.asarray(length, dtype=np.float64) / unit_distance * np.log1p(-np.minimum(a, 1.0)))
