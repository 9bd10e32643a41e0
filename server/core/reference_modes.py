"""The reference renderer's integrators, one per mode, and the material they sample.

Each takes index-space rays cut into the march's segments (`Rays`, server/core/reference_rays.py) and returns
per-ray sums or hits by the rules of server/core/reference.py's docstring: composite (midpoint rule on the
optical depth and C, exact exponential attenuation), mip / minip (sampled extreme refined by golden-section
search), average (Simpson per segment), isosurface (first crossing, refined by bisection). `material` is what
composite samples: the TF or a piece's segment (`Look`), times gradient opacity, shaded when the scene says
so (with the light's transmittance when it casts shadows, server/core/reference_shadow.py).

`light` below is the tuple (L, H, shadow) of reference_tf.light_vectors plus the scene's Shadow (or None).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from server.core.reference_rays import Rays, split_at_faces
from server.core.reference_tf import (
    FieldRef,
    PiecewiseLinear,
    TransferFunctionRef,
    alpha_to_sigma,
    shade,
)
from server.core.scene import Scene

if TYPE_CHECKING:
    from server.core.reference_shadow import Shadow

    Light = tuple[np.ndarray, np.ndarray, Shadow | None]

TAU_DONE = 45.0  # optical depth after which a ray's remaining transmittance (< 3e-20) is dropped
GOLDEN_ITERS = 60
BISECT_ITERS = 64


class Look:
    """The material of each piece: a listed segment's colour and alpha (NaN where the TF applies) and the
    gradient-opacity function G (None: off)."""

    def __init__(self, scene: Scene, segment: np.ndarray) -> None:
        segs = scene.labels.segments if scene.labels is not None else ()
        table_c = np.array([list(sg.color) for sg in segs] + [[np.nan] * 3], dtype=np.float64)
        table_a = np.array([sg.opacity for sg in segs] + [np.nan], dtype=np.float64)
        self.color = table_c[segment]  # segment -1 picks the NaN row
        self.alpha = table_a[segment]
        self.listed = segment >= 0
        g = scene.gradient_opacity if scene.mode == "composite" else None
        self.gradient = PiecewiseLinear(g) if g is not None else None


def composite(field: FieldRef, tf: TransferFunctionRef, scene: Scene, ray: Rays, light: Light,
              bg: np.ndarray) -> np.ndarray:
    """RGBA (N, 4) of whole rays in composite mode."""
    col, tau = composite_sums(field, tf, scene, ray, light)
    return composite_finish(col, tau, scene.volume_model, bg)


def composite_finish(col: np.ndarray, tau: np.ndarray, model: str, bg: np.ndarray) -> np.ndarray:
    """RGBA (N, 4) from a ray's colour integral and optical depth, per volume model."""
    trans = np.exp(-tau)
    out = np.empty((len(tau), 4))
    if model == "emission_absorption":
        out[:, :3] = col + trans[:, None] * bg
    elif model == "emission":
        out[:, :3] = np.minimum(bg + col, 1.0)
    else:
        out[:, :3] = trans[:, None] * bg
    out[:, 3] = -np.expm1(-tau)  # 1 - T_end without cancellation
    return out


def material(field: FieldRef, tf: TransferFunctionRef, scene: Scene, p: np.ndarray, idx: np.ndarray,
             look: Look | None, need_color: bool, light: Light | None
             ) -> tuple[np.ndarray, np.ndarray | None]:
    """(sigma, colour or None) at index points p (R, K, 3) of rays idx: the TF or the piece's segment,
    times gradient opacity, shaded when the scene says so."""
    shaded = scene.shading is not None and need_color
    gop = look.gradient if look is not None else None
    if shaded or gop is not None:
        v, g = field.value_and_gradient(p, scene.interpolation)
    else:
        v, g = field.value(p, scene.interpolation), None
    alpha = tf.alpha(v)
    c = tf.color(v) if need_color else None
    if look is not None:
        listed = look.listed[idx][:, None]
        alpha = np.where(listed, look.alpha[idx][:, None], alpha)
        if c is not None:
            c = np.where(listed[..., None], look.color[idx][:, None, :], c)
        if gop is not None:
            alpha = alpha * gop(np.sqrt(np.sum(g * g, axis=-1)))[..., 0]
    sigma = alpha_to_sigma(alpha, tf.unit_distance)
    if shaded:
        t_l = None
        if light[2] is not None:  # shadows: T_L where the sample adds anything (sigma > 0)
            t_l = np.ones(sigma.shape)
            seen = sigma > 0
            if seen.any():
                t_l[seen] = light[2].transmittance(p[seen])
        c = shade(c, g, light[:2], scene.shading, field.gradient_threshold(), t_l)
    return sigma, c


def composite_sums(field: FieldRef, tf: TransferFunctionRef, scene: Scene, ray: Rays, light: Light | None,
                   look: Look | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per ray: the colour integral (C, or the emission-only integral) and the optical depth."""
    n = len(ray.t0)
    tau = np.zeros(n)  # optical depth so far
    col = np.zeros((n, 3))  # emission-absorption C, or the emission-only integral
    model = scene.volume_model
    keep = None if model == "emission" else (lambda idx: tau[idx] < TAU_DONE)
    need_color = model != "absorption"
    # where the material depends on the gradient, it jumps at cell faces: integrate the parts between them
    split = scene.interpolation == "linear" and (
        (scene.shading is not None and need_color) or (look is not None and look.gradient is not None))
    for idx, _k, a, b, _valid in ray.blocks(keep):
        if split:
            a, b = split_at_faces(ray, idx, a, b)
        dl = np.maximum(b - a, 0.0)
        seg = dl > 0
        p = ray.points(idx, 0.5 * (a + b))
        if split:  # most parts are empty (a segment crosses a face now and then): sample the others only
            sigma, c = np.zeros(seg.shape), np.zeros((*seg.shape, 3)) if need_color else None
            rows = np.broadcast_to(idx[:, None], seg.shape)[seg]
            s_in, c_in = material(field, tf, scene, p[seg][:, None, :], rows, look, need_color, light)
            sigma[seg] = s_in[:, 0]
            if c is not None:
                c[seg] = c_in[:, 0]
        else:
            sigma, c = material(field, tf, scene, p, idx, look, need_color, light)
        with np.errstate(invalid="ignore"):
            dtau = np.where(seg, sigma * dl, 0.0)  # inf * 0 never reaches the sums
        if model != "absorption":
            if model == "emission":
                with np.errstate(invalid="ignore"):
                    e = np.where((c > 0) & seg[..., None], c * dtau[..., None], 0.0)
                col[idx] += e.sum(axis=1)
            else:
                before = np.concatenate([np.zeros((len(idx), 1)), np.cumsum(dtau[:, :-1], axis=1)], axis=1)
                weight = np.exp(-(tau[idx, None] + before)) * -np.expm1(-dtau)
                col[idx] += np.einsum("rk,rkc->rc", weight, c)
        tau[idx] += dtau.sum(axis=1)
    return col, tau


def node_values(field: FieldRef, scene: Scene, ray: Rays) -> Iterator[tuple[np.ndarray, ...]]:
    """Yield (idx, t, v, t_prev, valid) at segment starts in ray order, then once at t1 for every ray.

    t_prev is the node before each node (NaN for the first node, t0); nodes where `valid` is False are
    padding beyond the ray's end and must be ignored.
    """
    for idx, k, a, _b, valid in ray.blocks():
        prev = np.where(k > 0, a - ray.step, np.nan)
        yield idx, a, field.value(ray.points(idx, a), scene.interpolation), prev, valid
    idx = np.arange(len(ray.t0))
    t = ray.t1[:, None]
    last_start = ray.t0 + (ray.nseg - 1) * ray.step
    prev = np.where(ray.nseg > 0, last_start, np.nan)[:, None]
    yield idx, t, field.value(ray.points(idx, t), scene.interpolation), prev, np.ones(t.shape, bool)


def extreme(field: FieldRef, scene: Scene, ray: Rays, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Per ray: (the extreme value, the first t found where it is taken)."""
    sign = 1.0 if mode == "mip" else -1.0  # minimise -v for minip
    n = len(ray.t0)
    best = np.full(n, -np.inf)
    best_t = ray.t0.copy()
    for idx, t, v, _prev, valid in node_values(field, scene, ray):
        sv = np.where(valid, sign * v, -np.inf)
        j = np.argmax(sv, axis=1)
        cand = sv[np.arange(len(idx)), j]
        better = cand > best[idx]
        best[idx[better]] = cand[better]
        best_t[idx[better]] = t[better, j[better]]
    # Golden-section search in [t* - step, t* + step]: only ever raises `best`, so it cannot do harm when
    # the bracket holds no interior maximum; it makes smooth maxima exact to float64.
    lo = np.maximum(best_t - ray.step, ray.t0)
    hi = np.minimum(best_t + ray.step, ray.t1)
    idx = np.arange(n)

    def f(t):
        return sign * field.value(ray.points(idx, t[:, None])[:, 0], scene.interpolation)

    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(GOLDEN_ITERS):
        best, best_t = _raise(best, best_t, f1, f2, x1, x2)
        left = f1 > f2  # maximum in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + g * (hi - lo))
        x1n = np.where(left, hi - g * (hi - lo), x2)
        new = np.where(left, x1n, x2n)
        fn = f(new)
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        x1, x2 = x1n, x2n
    best, best_t = _raise(best, best_t, f1, f2, x1, x2)
    return sign * best, best_t


def _raise(best, best_t, f1, f2, x1, x2):
    """The golden search's update: a strictly better value moves the best point (ties keep the first)."""
    cand = np.maximum(f1, f2)
    at = np.where(f1 >= f2, x1, x2)
    up = cand > best
    return np.where(up, cand, best), np.where(up, at, best_t)


def average(field: FieldRef, scene: Scene, ray: Rays) -> np.ndarray:
    """Per ray: the mean of v over [t0, t1] (the value at t0 for a zero-length chord)."""
    n = len(ray.t0)
    total, length = average_sums(field, scene, ray)
    at_point = field.value(ray.points(np.arange(n), ray.t0[:, None])[:, 0], scene.interpolation)
    return np.where(length > 0, total / np.where(length > 0, length, 1.0), at_point)


def average_sums(field: FieldRef, scene: Scene, ray: Rays) -> tuple[np.ndarray, np.ndarray]:
    """Per ray: Simpson's integral of v over [t0, t1], and the length t1 - t0."""
    n = len(ray.t0)
    total = np.zeros(n)
    for idx, _k, a, b, _valid in ray.blocks():
        dl = np.maximum(b - a, 0.0)
        va = field.value(ray.points(idx, a), scene.interpolation)
        vm = field.value(ray.points(idx, 0.5 * (a + b)), scene.interpolation)
        vb = field.value(ray.points(idx, b), scene.interpolation)
        total[idx] += np.sum(np.where(dl > 0, dl * (va + 4.0 * vm + vb) / 6.0, 0.0), axis=1)
    return total, ray.t1 - ray.t0


def isosurface(field: FieldRef, tf: TransferFunctionRef, scene: Scene, ray: Rays, light: Light,
               bg: np.ndarray) -> np.ndarray:
    """RGBA (N, 4) of whole rays in isosurface mode (background where there is no hit)."""
    t = iso_hits(field, scene, ray)
    out = np.zeros((len(ray.t0), 4))
    out[:, :3] = bg
    r = np.flatnonzero(np.isfinite(t))
    if len(r):
        out[r, :3] = iso_color(field, tf, scene, ray, r, t[r], light)
        out[r, 3] = 1.0
    return out


def iso_hits(field: FieldRef, scene: Scene, ray: Rays) -> np.ndarray:
    """Per ray: t of the first point with v >= iso_value (NaN: no hit); entering above hits at t0."""
    iso = float(scene.iso_value)
    n = len(ray.t0)
    hit_hi = np.full(n, np.nan)  # first node with v >= iso
    hit_lo = np.full(n, np.nan)  # the node before it (NaN: entered above -> hit at that node)
    for idx, t, v, prev, valid in node_values(field, scene, ray):
        todo = np.isnan(hit_hi[idx])
        above = (v >= iso) & valid & todo[:, None]
        rows = np.flatnonzero(above.any(axis=1))
        if not len(rows):
            continue
        j = np.argmax(above[rows], axis=1)
        hit_hi[idx[rows]] = t[rows, j]
        hit_lo[idx[rows]] = prev[rows, j]
    r = np.flatnonzero(~np.isnan(hit_hi))
    lo, hi = hit_lo[r], hit_hi[r]
    refine = ~np.isnan(lo)
    lo = np.where(refine, lo, hi)
    for _ in range(BISECT_ITERS):  # invariant: v(lo) < iso <= v(hi) where refine
        mid = 0.5 * (lo + hi)
        above = field.value(ray.points(r, mid[:, None])[:, 0], scene.interpolation) >= iso
        hi = np.where(refine & above, mid, hi)
        lo = np.where(refine & ~above, mid, lo)
    hit_hi[r] = hi
    return hit_hi


def iso_color(field: FieldRef, tf: TransferFunctionRef, scene: Scene, ray: Rays, r: np.ndarray, t: np.ndarray,
              light: Light, look: Look | None = None) -> np.ndarray:
    """The surface colour at the hits t of rays r: c(iso_value), or the piece's segment colour; shaded."""
    c = np.broadcast_to(tf.color(np.array(float(scene.iso_value))), (len(r), 3))
    if look is not None:
        c = np.where(look.listed[r][:, None], look.color[r], c)
    if scene.shading is not None:
        p = ray.points(r, t[:, None])[:, 0]
        _v, g = field.value_and_gradient(p, scene.interpolation)
        t_l = light[2].visibility(p) if light[2] is not None and len(p) else None
        c = shade(c, g, light[:2], scene.shading, field.gradient_threshold(), t_l)
    return c
