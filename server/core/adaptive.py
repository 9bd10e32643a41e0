"""Error-controlled adaptive sampling (the Scene's `error_target`): which step each brick is marched with.

About this technique
--------------------
A fixed step d makes every part of the volume pay for the hardest one. Here the frame's error target eps
(an RMSE over the frame's R, G, B and A against the converged frame, as docs/accuracy.md measures) is
spent per BRICK of the empty-space grid (8^3 cells, the bricks of server/render/bricks.py): each brick is
marched with the largest step h_b = d 2^j of a ladder (d the service's default step, j from FINEST up to
one brick's length: the sample grids stay nested) whose modelled error fits the brick's share of eps.

The model, per brick crossing of a ray (docs/accuracy.md, "Adaptive sampling", has the derivation):
- Composite integrates g(v(s)) for g in {sigma, c_r sigma, c_g sigma, c_b sigma}. The trapezoid's error
  over a run of segments is, by Euler-Maclaurin, h^2 / 12 (f'(exit) - f'(entry)) + O(h^4): it telescopes
  inside a brick, and |f'| = |g'(v) v'| <= S1 G, with S1 the TF's steepest slope over the brick's value
  range and G the largest gradient of the trilinear reconstruction in the brick. A TF point (a kink of g)
  adds its slope change times |v'|: S2 (the total slope change over the range) G h^2 / 12. So
  e_b(h) = (2 S1 + S2) G h^2 / 12. Pre-integrated segments are exact over the TF's pieces; what is left is
  v's chord error, of the same telescoping form: S1 G h^2 / 6.
- A shaded composite also carries the contract's normal, which jumps at every cell face (up to 2): a
  first-order error, per crossing ~BRICK faces times h / 2 sigma_max (diffuse + specular shininess).
- MIP / MinIP: the extreme between two samples is missed by at most G h / 2 and the pixel moves by the
  TF's slope S1 times that (once per ray: an extreme, not a sum).
- The budget: every brick's modelled error per crossing must stay within eps / ATTENUATION[kind]. A ray
  crosses several bricks and adds their errors, but what it adds is weighted by the transmittance in
  front and cancels along the ray (errors of both signs); the strict sum (T = 1, every crossing, the
  frame's worst pixel) is 10^3 - 10^5 times the measured RMSE, and it grows with the volume's size where
  the measured error does not. ATTENUATION is therefore measured: the largest ratio of the measured RMSE
  to one brick's bound per kind of error, times 1.4 - 3, over the benchmark's CT-like phantom (48^3 -
  128^3), the Colin27 MRI and a smooth blob (tests/gl/test_adaptive.py holds every one under its
  targets). It is a calibration on these scenes, not a proof: a scene unlike them can miss its target.

A brick's exponent is the largest j whose modelled error is within budget, and the grid is eroded (each
brick takes the smallest exponent of itself and its 26 neighbours): the march's chunks (at most a brick
long, shaders/common/march.glsl) then stay inside bricks that all allow their step. Bricks the TF makes
transparent have error 0 and take the largest step (the march skips them anyway).

Pure NumPy; the per-volume statistics take 0.08 s for the 128 x 128 x 96 phantom, 0.22 s for the
181 x 217 x 181 MRI and 0.78 s for 256 x 256 x 192 (load ~2; once per volume, a slab of bricks at a time),
the grid per (TF, target) milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BRICK = 8  # cells per brick edge: server/render/bricks.py's grid (tests/unit/test_adaptive.py checks)
FINEST = -3  # the finest step is the service's default step times 2^FINEST (an eighth of it); the
# coarsest is at most one brick of the smallest spacing (a segment then reaches one neighbouring brick)
# What one brick's bound is divided by, per kind of error: the largest measured RMSE / bound over the
# calibration scenes times 1.4 - 3 (module docstring; docs/accuracy.md, "Adaptive sampling")
ATTENUATION = {"trapezoid": 1e-2, "preintegrated": 3.3e-3, "shaded": 3.3e-4, "extremum": 2e-2}
ALPHA_CAP = 1.0 - 1e-4  # alpha = 1 has infinite extinction: the model stops at optical depth ~9 per unit


@dataclass(frozen=True, eq=False)
class BrickStats:
    """Per brick (bz, by, bx): the value range of its samples and a bound of the reconstruction's
    derivative along any direction (world units)."""

    lo: np.ndarray
    hi: np.ndarray
    gradient: np.ndarray  # max |grad v| of the trilinear reconstruction in the brick
    spacing: float  # the smallest spacing


def _starts(n: int, brick: int) -> np.ndarray:
    return np.arange(max(1, -(-(n - 1) // brick))) * brick


def _over_samples(a: np.ndarray, axis: int, brick: int) -> np.ndarray:
    """max over samples [b brick, (b + 1) brick] along `axis`, both ends (neighbours share a sample)."""
    n = a.shape[axis]
    starts = _starts(n, brick)
    blocks = np.maximum.reduceat(a, starts, axis=axis)
    return np.maximum(blocks, np.take(a, np.minimum(starts + brick, n - 1), axis=axis))


def _over_cells(a: np.ndarray, axis: int, brick: int, n: int) -> np.ndarray:
    """max over cells [b brick, (b + 1) brick) along `axis` (a has n - 1 cells there; n samples)."""
    if a.shape[axis] == 0:  # a single sample along this axis: no cell, nothing changes along it
        shape = list(a.shape)
        shape[axis] = len(_starts(n, brick))
        return np.zeros(shape, dtype=a.dtype)
    return np.maximum.reduceat(a, _starts(n, brick), axis=axis)


def _reduce(a: np.ndarray, cell_axes: tuple[int, ...], dims: tuple[int, int, int], brick: int) -> np.ndarray:
    """Per-brick max of an array over the volume's (z, y, x) axes: cells along cell_axes,
    samples elsewhere."""
    for axis in (0, 1, 2):
        a = _over_cells(a, axis, brick, dims[axis]) if axis in cell_axes else _over_samples(a, axis, brick)
    return a


def brick_stats(data: np.ndarray, spacing: tuple[float, float, float], brick: int = BRICK) -> BrickStats:
    """The statistics of a (nz, ny, nx) volume with `spacing` (x, y, z), one slab of bricks at a time (a
    slab's float32 copy and differences instead of the whole volume's: 512^3 would need ~2 GB at once)."""
    s = np.asarray(spacing, dtype=np.float64)[::-1]  # (z, y, x) like the array
    nz = data.shape[0]
    slabs = [_slab_stats(data[z:min(z + brick + 1, nz)], s, brick) for z in _starts(nz, brick)]
    lo, hi, grad = (np.concatenate([slab[i] for slab in slabs], axis=0) for i in range(3))
    return BrickStats(lo, hi, grad, float(s.min()))


def _slab_stats(data: np.ndarray, s: np.ndarray, brick: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, gradient) of one slab of bricks: at most brick + 1 samples along z (the next slab's first
    sample shared)."""
    dims = data.shape
    f = data.astype(np.float32)
    lo, hi = -f, f
    for axis in (0, 1, 2):
        lo = _over_samples(lo, axis, brick)
        hi = _over_samples(hi, axis, brick)
    grad2 = 0.0
    for axis in (0, 1, 2):  # the trilinear gradient's component along an axis is an edge difference
        d = np.abs(np.diff(f, axis=axis)) / np.float32(s[axis])
        grad2 = grad2 + _reduce(d, (axis,), dims, brick).astype(np.float64) ** 2
    return -lo.astype(np.float64), hi.astype(np.float64), np.sqrt(grad2)


@dataclass(frozen=True)
class TFSlopes:
    """The TF's integrands g over a value grid x (uniform, step dx): max |g'| and the total variation of
    g' between grid points, queried per brick range."""

    x0: float
    dx: float
    slope: np.ndarray  # (N - 1,) max over the channels of |g'| on each grid cell
    variation: np.ndarray  # (N,) cumulative total variation of g' (max over channels) up to each point
    sigma: np.ndarray  # (N,) extinction at each point (shaded composite's face-jump term)


def tf_slopes(rgba: np.ndarray, x0: float, dx: float, unit_distance: float, mode: str) -> TFSlopes:
    """The composite integrands (sigma, c sigma) or the MIP pixel (alpha c, alpha) of a TF sampled at
    x0 + e dx (e.g. the service's TF table, exact at its entries)."""
    rgba = np.asarray(rgba, dtype=np.float64)
    alpha = np.minimum(rgba[:, 3], ALPHA_CAP)
    sigma = -np.log1p(-alpha) / unit_distance
    if mode == "composite":
        g = np.stack([sigma] + [rgba[:, c] * sigma for c in range(3)], axis=1)
    else:  # mip / minip: the pixel alpha c + (1 - alpha) bg; its change is bounded by alpha's and (alpha c)'s
        g = np.stack([rgba[:, 3]] + [rgba[:, c] * rgba[:, 3] for c in range(3)], axis=1)
    d1 = np.diff(g, axis=0) / dx  # (N - 1, 4) slope per cell
    slope = np.abs(d1).max(axis=1)
    dv = np.abs(np.diff(d1, axis=0)).max(axis=1) if len(d1) > 1 else np.zeros(0)  # slope change at points
    variation = np.concatenate([[0.0, 0.0], np.cumsum(dv)]) if len(d1) > 1 else np.zeros(len(g))
    return TFSlopes(float(x0), float(dx), slope, variation, sigma)


def _range_max(values: np.ndarray, i0: np.ndarray, i1: np.ndarray) -> np.ndarray:
    """max(values[i0 .. i1]) per query (inclusive; i0 <= i1), by a sparse table."""
    levels = [values]
    n = len(values)
    while (1 << len(levels)) <= n:
        prev, half = levels[-1], 1 << (len(levels) - 1)
        levels.append(np.maximum(prev[:-half], prev[half:]))
    span = i1 - i0 + 1
    k = np.floor(np.log2(np.maximum(span, 1))).astype(np.int64)
    out = np.empty(i0.shape, dtype=np.float64)
    for lev in np.unique(k):
        sel = k == lev
        table = levels[lev]
        out[sel] = np.maximum(table[i0[sel]], table[i1[sel] - (1 << lev) + 1])
    return out


def brick_tf_bounds(stats: BrickStats, tf: TFSlopes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S1, S2, sigma_max) per brick: the steepest |g'| over its value range, the total change of g' over
    it divided by its width, and the largest extinction there."""
    n = len(tf.variation)
    lo = np.clip(np.floor((stats.lo - tf.x0) / tf.dx), 0, n - 1).astype(np.int64)
    hi = np.clip(np.ceil((stats.hi - tf.x0) / tf.dx), 0, n - 1).astype(np.int64)
    hi = np.maximum(hi, lo)
    cells_hi = np.maximum(np.minimum(hi - 1, len(tf.slope) - 1), np.minimum(lo, len(tf.slope) - 1))
    s1 = _range_max(tf.slope, np.minimum(lo, len(tf.slope) - 1).ravel(), cells_hi.ravel()).reshape(lo.shape)
    width = np.maximum((hi - lo) * tf.dx, tf.dx)
    s2 = (tf.variation[hi] - tf.variation[lo]) / width
    smax = _range_max(tf.sigma, lo.ravel(), hi.ravel()).reshape(lo.shape)
    return s1, s2, smax


@dataclass(frozen=True)
class ErrorModel:
    """Per brick, the modelled error per unit length at step h: c2 h^2 + c1 h (composite), or of the
    pixel's extreme (MIP / MinIP: per ray, not per length)."""

    c2: np.ndarray
    c1: np.ndarray
    kind: str  # the ATTENUATION entry: trapezoid, preintegrated, shaded (composite), extremum (MIP, MinIP)



def error_model(stats: BrickStats, tf: TFSlopes, mode: str, integrator: str,
                shading: tuple[float, float, float] | None) -> ErrorModel:
    """The model of the module docstring, per brick crossing. shading: (diffuse, specular, shininess) of a
    shaded composite."""
    s1, s2, smax = brick_tf_bounds(stats, tf)
    g = stats.gradient
    if mode in ("mip", "minip"):  # the extreme moves by at most G h / 2, the pixel by S1 times that
        return ErrorModel(np.zeros_like(s1), s1 * g / 2.0, "extremum")
    # Euler-Maclaurin: the trapezoid's error telescopes to h^2 / 12 (f'(exit) - f'(entry)) inside the
    # brick, |f'| = |g'(v) v'| <= S1 G; a TF point adds its slope change times |v'| (not telescoping)
    width = np.maximum(stats.hi - stats.lo, tf.dx)
    if integrator == "preintegrated":  # exact over the TF's pieces: only v's chord error, the same form
        c2 = s1 * g / 6.0
    else:
        c2 = (2.0 * s1 + s2 * width) * g / 12.0
    c1 = np.zeros_like(c2)
    kind = integrator
    if shading is not None:  # the normal jumps (by up to 2) at each of ~BRICK cell faces per crossing
        kind = "shaded"
        diffuse, specular, shininess = shading
        c1 = 0.5 * smax * (diffuse + specular * shininess) * 2.0 * BRICK
    return ErrorModel(c2, c1, kind)


def budget(error_target: float, model: ErrorModel) -> float:
    """The modelled error a brick may have (per crossing in composite, per ray in MIP / MinIP): the target
    over the kind's measured ATTENUATION (module docstring)."""
    return error_target / ATTENUATION[model.kind]


def step_exponents(model: ErrorModel, d: float, budget: float, j_lo: int, j_hi: int) -> np.ndarray:
    """int (bz, by, bx): per brick the largest j in [j_lo, j_hi] with error(d 2^j) <= budget (j_lo where
    none is), eroded over the 26 neighbours (each brick takes the smallest j of itself and them)."""
    exp = np.full(model.c2.shape, j_lo, dtype=np.int64)
    for j in range(j_lo + 1, j_hi + 1):
        h = d * 2.0**j
        exp[model.c2 * h * h + model.c1 * h <= budget] = j
    out = exp.copy()
    pad = np.pad(exp, 1, mode="edge")
    bz, by, bx = exp.shape
    for dz in (0, 1, 2):
        for dy in (0, 1, 2):
            for dx in (0, 1, 2):
                np.minimum(out, pad[dz:dz + bz, dy:dy + by, dx:dx + bx], out=out)
    return out
