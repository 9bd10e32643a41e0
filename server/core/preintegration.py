"""Pre-integrated transfer functions for composite mode (Engel, Kraus & Ertl 2001), exact exponential.

About this technique
--------------------
The march sees a ray as segments of world length d whose reconstructed value runs from sf (front) to sb
(back). Point-sampling the TF at segment ends misses whatever the TF does between sf and sb: a thin
opacity spike narrower than one step's value change aliases into missing or striped layers. A
pre-integrated table holds, for every (sf, sb), the exact emission-absorption integral of the segment
assuming the value varies LINEARLY along it:

    tau(sf, sb)   = d / (sb - sf) * integral_sf^sb sigma(v) dv            (optical depth)
    alpha(sf, sb) = 1 - exp(-tau)                                         (the exact exponential)
    C(sf, sb)     = integral_0^d c(v(x)) sigma(v(x)) exp(-integral_0^x sigma) dx   (premultiplied colour,
                                                                            self-attenuation included)

C is NOT the additive approximation d/(sb - sf) * integral c sigma dv: the segment attenuates its own
emission. On the diagonal (sf = sb, homogeneous material) the entry is exactly the TF's opacity
corrected for d: alpha = 1 - (1 - alpha_tf(s))^(d / unit_distance), C = c(s) alpha.

How it is built (vectorised NumPy, ~0.1 s for 256 x 256): the value axis is cut into SUBCELLS fine
cells per table cell; on each fine cell, integral sigma and integral c sigma are integrated exactly
piecewise (Simpson on every sub-interval between fine-grid points and TF points, where alpha and c are
linear, each evaluated on its own linear piece, so steps are one-sided limits and a spike of any width
keeps its full integral). For one segment of Delta table cells the world length per value unit is
k = d / (Delta h); each fine cell becomes (c_mean (1 - exp(-k I_sigma)), exp(-k I_sigma)), the fine
cells are composited front to back into table cells, and windows of Delta table cells are composited by
binary lifting (associativity of "over"), both directions (sf < sb and sf > sb). Exact exponentials
throughout; the only approximation is c constant within one fine cell (its sigma-weighted mean).

Table layout and resolution
---------------------------
Entry [j, i] (row = back value s_j, column = front value s_i), nodes s_i = lo + i h over the DATA range
(not the TF's span: a segment that runs partly through constant TF must keep its true value change).
Integer data spanning at most TABLE_NODES - 1 units gets h = 1 (nodes ARE the integers, so the 8-bit
MRI's [0, 255] is exactly 256 x 256 and every integer TF point and step is a node); other data gets
TABLE_NODES uniform nodes from min to max. RGBA32F, 1 MiB at 256^2. Between nodes the GPU interpolates
bilinearly: the table's error is that interpolation's (measured in tests/unit/test_preintegration.py and
docs/accuracy.md). A TF step at a node is exact for homogeneous material at the step value and for
segments crossing it; a step between nodes blends over the one cell holding it for segments whose both
ends lie in that cell.

The last (and a jittered first) segment is shorter than d: the shader scales the table entry by its true
length, tau' = tau len / d (exact for the linear ramp), alpha' = 1 - exp(-tau'), C' = C alpha' / alpha
(the segment's mean colour kept; exact when c is constant over the segment).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from server.core.transfer import ValueTable, evaluate, opacity_correct

# The service pre-integrates by default only where it lowers the error (docs/accuracy.md): when the TF's
# opacity has a feature (a step, or a piece between two different opacities) narrower than this fraction
# of the data range. Pre-integration is exact for values varying linearly along a segment; the point-
# sampled trapezoid is exact for extinction varying linearly, and on a smooth TF over smooth data its
# errors cancel along the ray (measured: Colin27 MRI, TF pieces >= 16 % of the range, RMSE 1.9e-4
# trapezoid vs 2.7e-4 pre-integrated at 0.5 voxel), while narrow features alias (CT phantom, 2 %:
# 3.6e-4 vs 4.5e-5; a spike: the layer is lost).
SHARP_FEATURE_FRACTION = 0.1
TABLE_NODES = 256  # per axis (data with a wider integer range, and float data, get exactly this many)
SUBCELLS = 16  # fine cells per table cell for the integration in value
OPACITY_DEPTH = 50.0  # optical depth an alpha = 1 fine cell gets at least (exp(-50) ~ 2e-22)
CACHE_SIZE = 16  # tables kept (per TF, sample distance and data range)


@dataclass(frozen=True)
class PreintegratedTable(ValueTable):
    """alpha and premultiplied colour of a segment of world length `length` from s_i (front) to s_j (back);
    rgba is (N, N, 4) float32, [back j, front i] -> (C r, C g, C b, alpha), the same value axis twice."""

    length: float = 0.0

    def lookup(self, front, back) -> np.ndarray:
        """What the GPU's bilinear filter returns (for tests and the bench): (..., 4) float64."""
        f = np.clip((np.asarray(front, dtype=np.float64) - self.lo) / self.resolution, 0, self.size - 1)
        b = np.clip((np.asarray(back, dtype=np.float64) - self.lo) / self.resolution, 0, self.size - 1)
        i0 = np.minimum(np.floor(f).astype(int), self.size - 2)
        j0 = np.minimum(np.floor(b).astype(int), self.size - 2)
        wf, wb = (f - i0)[..., None], (b - j0)[..., None]
        t = self.rgba.astype(np.float64)
        top = t[j0, i0] * (1 - wf) + t[j0, i0 + 1] * wf
        bot = t[j0 + 1, i0] * (1 - wf) + t[j0 + 1, i0 + 1] * wf
        return top * (1 - wb) + bot * wb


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


def table_grid(value_range: tuple[float, float], integer_data: bool,
               nodes: int = TABLE_NODES) -> tuple[float, float, int]:
    """(lo, hi, N) of the table's nodes for data in value_range (see the module docstring)."""
    dmin, dmax = float(value_range[0]), float(value_range[1])
    if integer_data and dmax - dmin <= nodes - 1:
        n = int(round(dmax - dmin)) + 1
        if n < 2:
            return dmin, dmin + 1.0, 2
        return dmin, dmax, n
    if not dmax > dmin:
        return dmin - 0.5, dmin + 0.5, 2
    return dmin, dmax, nodes


def _on_piece(points: np.ndarray, mid: np.ndarray, xs_eval: list[np.ndarray]) -> list[np.ndarray]:
    """One channel given as (n, 2) points, evaluated at each array of xs_eval using the LINEAR PIECE that
    holds `mid` (so the ends of a sub-interval get the one-sided limits of that piece; constant beyond)."""
    xs, ys = points[:, 0], points[:, 1]
    i = np.searchsorted(xs, mid, side="right") - 1
    inner = (i >= 0) & (i < len(xs) - 1)
    j = np.clip(i, 0, len(xs) - 1)
    k = np.clip(i + 1, 0, len(xs) - 1)
    width = np.where(inner, xs[k] - xs[j], 1.0)
    out = []
    for x in xs_eval:
        y = ys[j] + np.where(inner, (x - xs[j]) / width, 0.0) * (ys[k] - ys[j])
        out.append(np.where(i < 0, ys[0], np.where(i >= len(xs) - 1, ys[-1], y)))
    return out


def fine_cell_integrals(color, opacity, unit_distance: float, u: np.ndarray,
                        sigma_cap: float) -> tuple[np.ndarray, np.ndarray]:
    """integral sigma dv (M,) and integral c sigma dv (M, 3) over the fine cells [u_m, u_m+1]; sigma
    (per world unit) capped at sigma_cap so opaque material stays finite."""
    c = np.asarray(color, dtype=np.float64)
    o = np.asarray(opacity, dtype=np.float64)
    pts = np.concatenate([c[:, 0], o[:, 0]])
    pts = pts[(pts > u[0]) & (pts < u[-1])]
    b = np.unique(np.concatenate([u, pts]))
    a, b = b[:-1], b[1:]
    mid = 0.5 * (a + b)
    cell = np.clip(np.searchsorted(u, mid, side="right") - 1, 0, len(u) - 2)
    xs = [a, mid, b]
    alpha = _on_piece(o, mid, xs)
    cols = [_on_piece(c[:, [0, ch]], mid, xs) for ch in (1, 2, 3)]
    w = (b - a) / 6.0
    with np.errstate(divide="ignore", invalid="ignore"):
        sig = [np.minimum(-np.log1p(-np.minimum(al, 1.0)) / unit_distance, sigma_cap) for al in alpha]
    simpson = (1.0, 4.0, 1.0)
    s_sigma = sum(f * s for f, s in zip(simpson, sig)) * w
    s_cs = np.stack([sum(f * ch[q] * sig[q] for q, f in enumerate(simpson)) * w for ch in cols], axis=-1)
    # integral sigma exactly: alpha is linear here and G(a) = (1 - a) ln(1 - a) + a is an antiderivative of
    # -ln(1 - a) (finite at a = 1); Simpson where the two ends are too close for the difference quotient.
    a0, a1 = np.minimum(alpha[0], 1.0), np.minimum(alpha[2], 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        g0 = np.where(a0 < 1, (1 - a0) * np.log1p(-np.minimum(a0, 1 - 1e-300)) + a0, 1.0)
        g1 = np.where(a1 < 1, (1 - a1) * np.log1p(-np.minimum(a1, 1 - 1e-300)) + a1, 1.0)
        exact = (b - a) * (g1 - g0) / (a1 - a0) / unit_distance
    use = np.abs(a1 - a0) > 1e-3
    i_sigma = np.where(use, np.minimum(exact, sigma_cap * (b - a)), s_sigma)
    # colour: Simpson's sigma-weighted mean, carried by the exact integral
    with np.errstate(divide="ignore", invalid="ignore"):
        i_cs = np.where(s_sigma[:, None] > 0, s_cs / s_sigma[:, None], 0.0) * i_sigma[:, None]
    m = len(u) - 1
    out_s = np.bincount(cell, weights=i_sigma, minlength=m)
    out_cs = np.stack([np.bincount(cell, weights=i_cs[:, ch], minlength=m) for ch in range(3)], axis=-1)
    return out_s, out_cs


def _over(front, back):
    """Front-to-back "over" of (C (..., 3), T (...)) pairs."""
    (c1, t1), (c2, t2) = front, back
    return c1 + t1[..., None] * c2, t1 * t2


def _windows(cells, delta: int):
    """For cells (C (K, 3), T (K,)) in ray order: the composite of every window of `delta` consecutive
    cells, (C (K - delta + 1, 3), T (...)), by binary lifting."""
    level = cells  # windows of length 2^p
    acc = None
    offset = 0
    p = 0
    while True:
        if delta >> p & 1:
            n = len(cells[1]) - delta + 1
            piece = (level[0][offset : offset + n], level[1][offset : offset + n])
            acc = piece if acc is None else _over(acc, piece)
            offset += 1 << p
        if delta >> (p + 1) == 0:
            return acc
        step = 1 << p
        level = _over((level[0][:-step], level[1][:-step]), (level[0][step:], level[1][step:]))
        p += 1


def build_preintegrated(color, opacity, unit_distance: float, length: float,
                        value_range: tuple[float, float], integer_data: bool,
                        nodes: int = TABLE_NODES, subcells: int = SUBCELLS) -> PreintegratedTable:
    """The pre-integrated table of a TF for segments of world length `length` through data in value_range."""
    lo, hi, n = table_grid(value_range, integer_data, nodes)
    h = (hi - lo) / (n - 1)
    s = lo + np.arange(n) * h
    s[-1] = hi
    u = lo + np.arange((n - 1) * subcells + 1) * (h / subcells)
    u[-1] = hi
    sigma_cap = OPACITY_DEPTH * n * subcells / length
    i_sigma, i_cs = fine_cell_integrals(color, opacity, unit_distance, u, sigma_cap)
    with np.errstate(invalid="ignore", divide="ignore"):
        c_mean = np.where(i_sigma[:, None] > 0, i_cs / i_sigma[:, None], 0.0)

    rgba = np.zeros((n, n, 4))
    diag = evaluate(color, opacity, s)
    a_diag = opacity_correct(diag[:, 3], length, unit_distance)
    idx = np.arange(n)
    rgba[idx, idx, :3] = diag[:, :3] * a_diag[:, None]
    rgba[idx, idx, 3] = a_diag
    for delta in range(1, n):
        k = length / (delta * h)  # world length per value unit along this segment
        t_fine = np.exp(-k * i_sigma)
        c_fine = c_mean * -np.expm1(-k * i_sigma)[:, None]
        fc = c_fine.reshape(n - 1, subcells, 3)
        ft = t_fine.reshape(n - 1, subcells)
        cells = {}
        for name, order in (("up", slice(None)), ("down", slice(None, None, -1))):
            cc, tt = fc[:, order], ft[:, order]
            before = np.concatenate([np.ones((n - 1, 1)), np.cumprod(tt[:, :-1], axis=1)], axis=1)
            cells[name] = (np.einsum("ks,ksc->kc", before, cc), np.prod(tt, axis=1))
        up = _windows(cells["up"], delta)  # front s_i, back s_{i+delta}
        down_cells = (cells["down"][0][::-1], cells["down"][1][::-1])  # ray order: high value to low
        down = _windows(down_cells, delta)  # window q covers cells q' = n-2-q ... going down
        i = np.arange(n - delta)
        rgba[i + delta, i, :3] = up[0]
        rgba[i + delta, i, 3] = 1.0 - up[1]
        # reversed cells: window q starts at original cell n-2-q and goes down delta cells,
        # i.e. front s_{n-1-q}, back s_{n-1-q-delta}
        q = np.arange(n - delta)
        rgba[n - 1 - q - delta, n - 1 - q, :3] = down[0]
        rgba[n - 1 - q - delta, n - 1 - q, 3] = 1.0 - down[1]
    return PreintegratedTable(float(lo), float(hi), rgba.astype(np.float32), length=float(length))


_cache: OrderedDict[tuple, PreintegratedTable] = OrderedDict()
_lock = threading.Lock()


def cached_table(key: str, color, opacity, unit_distance: float, length: float,
                 value_range: tuple[float, float], integer_data: bool) -> PreintegratedTable:
    """build_preintegrated, cached by (TF key, length, range): plans are built on handler threads."""
    k = (key, float(length), float(value_range[0]), float(value_range[1]), bool(integer_data),
         float(unit_distance))
    with _lock:
        hit = _cache.get(k)
        if hit is not None:
            _cache.move_to_end(k)
            return hit
    table = build_preintegrated(color, opacity, unit_distance, length, value_range, integer_data)
    with _lock:
        _cache[k] = table
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return table


def table_key(key: str, length: float, unit_distance: float) -> str:
    """A texture-cache key for the renderer (the TF key does not hold unit_distance)."""
    return f"{key}:{length!r}:{unit_distance!r}"
