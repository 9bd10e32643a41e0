"""Reference renderer: float64 NumPy ray casting of the contract's render semantics, no GL.

About this technique
--------------------
It is the truth that golden tests and the speed-vs-error benchmark compare the GL renderer with, so it
follows the render semantics of docs/api.md ("Render") sentence by sentence and trades speed for accuracy:

* Rays: the contract's camera formulae in float64. The ray at position (dx, dy) inside pixel (row, col)
  (see `subpixel_offsets`; (0.5, 0.5) is the centre) has `x = (2(col + dx)/W - 1) W/H`,
  `y = 1 - 2(row + dy)/H`; row 0 is the top.
  Directions are normalised, so the ray parameter t is world distance from the ray origin (no near plane:
  a camera inside the volume integrates from the eye).
* Clipping: in index space against the CLOSED box [0, n-1] per axis (slab method; a ray parallel to an axis
  is inside iff its coordinate is in [0, n-1]). For a parallel axis, `BOX_EPS` voxels of slack absorb
  world->index rounding through a rotation, so a ray lying exactly in a face counts as inside.
* Integration along [t0, t1] uses segments of the given `step` (world units) from t0, the last one partial
  and exactly ending at t1:
  - composite: each segment contributes with c and sigma at its MIDPOINT and exact exponential
    attenuation (`alpha = 1 - exp(-sigma dl)`), i.e. the midpoint rule on the optical depth and on C.
    It is exact for piecewise-constant material and second order where the integrand is smooth
    (tests/unit/test_reference.py fits the order). sigma = inf (alpha = 1) is opaque at once, no NaN.
  - mip / minip: the extreme of the samples at segment ends (t0 ... t1 included), refined by a
    golden-section search in the bracket around the best sample.
  - average: Simpson's rule per segment (ends + midpoint), divided by the length; a zero-length chord
    (a ray grazing an edge) takes the value at its point.
  - isosurface: the first segment end with v >= iso; the crossing in the bracket before it is refined by
    bisection to float64 precision (entering above: hit at t0). A feature thinner than `step` between two
    samples can be missed; it converges as step shrinks.
* v2 domain (crop, clip_planes, labels) and gradient opacity: server/core/domain.py cuts each ray into
  pieces inside the domain, exactly (no sampling decides where a clip or a mask begins); each piece is
  integrated by the rules above from its own start, and the pieces of a ray are combined front to back
  (composite: each behind the optical depth of the earlier ones; mip/minip: the extreme over pieces;
  average: summed integrals over the summed length; isosurface: the first piece with a hit, a piece
  entering above the level hitting at its start: a cut face or the end of a masked stretch). A segment
  with opacity > 0 replaces the TF's colour and alpha on its pieces; gradient opacity multiplies alpha
  by G(|grad v|) at each sample. Scenes without these fields take the v1 path, unchanged.
* Shading: see reference_tf.shade (the headlight L = V = H = -camera forward, or v2 `light`:
  L = -normalize(direction), H = normalize(L + V); gradient of the trilinear field).

Output: float64 (H, W, 4), RGB as the contract defines the pixel, alpha per the contract; rays missing the
domain give the background with alpha 0. The mean over `samples_per_pixel` rays is taken for all channels.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from server.core.domain import LabelField, Pieces, clip_region, domain_pieces
from server.core.reference_tf import (
    FieldRef,
    PiecewiseLinear,
    TransferFunctionRef,
    alpha_to_sigma,
    light_vectors,
    shade,
)
from server.core.scene import Camera, Scene
from server.volumes.model import Geometry

BOX_EPS = 1e-9  # voxels of slack for rays parallel to an axis (rounding of world->index), see clip_to_box
PARALLEL_EPS = 1e-13  # |index-space direction component| per world unit below which a ray is parallel
DEFAULT_STEP_VOXELS = 0.125  # default step as a fraction of the smallest spacing
TAU_DONE = 45.0  # optical depth after which a ray's remaining transmittance (< 3e-20) is dropped
BLOCK = 1 << 18  # samples evaluated per vectorised block
GOLDEN_ITERS = 60
BISECT_ITERS = 64


def subpixel_offsets(n: int) -> np.ndarray:
    """The deterministic sub-pixel pattern for `samples_per_pixel = n`: (n, 2) positions (dx, dy) in pixels.

    Positions are measured from the pixel's top-left corner, dx along columns (right), dy along rows (down),
    in (0, 1); n = 1 is the centre (0.5, 0.5). Otherwise the rank-1 lattice
    `((k + 0.5)/n, ((k g) mod n + 0.5)/n)`, k = 0..n-1, with g the integer in [1, n) coprime with n nearest
    to n/phi (ties: the smaller): one sample in each of the n columns and n rows of an n x n subdivision.
    This is the pattern the GL renderer documents (server/core/camera.py); it is restated here from its
    definition rather than imported, and tests check that the two agree.
    """
    if not 1 <= n <= 4096:
        raise ValueError(f"samples_per_pixel must be in [1, 4096], got {n}")
    if n == 1:
        return np.array([[0.5, 0.5]])
    target = n / ((1.0 + math.sqrt(5.0)) / 2.0)
    g = min((c for c in range(1, n) if math.gcd(c, n) == 1), key=lambda c: (abs(c - target), c))
    k = np.arange(n)
    return np.stack([(k + 0.5) / n, ((k * g) % n + 0.5) / n], axis=1)


def camera_basis(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, true_up) per the contract."""
    pos = np.asarray(camera.position, dtype=np.float64)
    fwd = np.asarray(camera.target, dtype=np.float64) - pos
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(camera.up, dtype=np.float64))
    right = right / np.linalg.norm(right)
    return fwd, right, np.cross(right, fwd)


def camera_rays(scene: Scene, rows: np.ndarray, cols: np.ndarray,
                offset=(0.5, 0.5)) -> tuple[np.ndarray, np.ndarray]:
    """World ray origins and UNIT directions (N, 3) for pixels (rows, cols) at a sub-pixel offset."""
    cam = scene.camera
    w, h = scene.width, scene.height
    fwd, right, up = camera_basis(cam)
    x = (2.0 * (cols + offset[0]) / w - 1.0) * (w / h)
    y = 1.0 - 2.0 * (rows + offset[1]) / h
    pos = np.asarray(cam.position, dtype=np.float64)
    plane = x[:, None] * right + y[:, None] * up
    if cam.projection == "orthographic":
        origins = pos + 0.5 * float(cam.ortho_height) * plane
        dirs = np.broadcast_to(fwd, origins.shape).copy()
    else:
        dirs = fwd + math.tan(math.radians(float(cam.fov_deg)) / 2.0) * plane
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        origins = np.broadcast_to(pos, dirs.shape).copy()
    return origins, dirs


def clip_to_box(o: np.ndarray, d: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slab test of index-space rays o + t d (t >= 0) with the closed box [0, hi]: (t0, t1, hit).

    An axis the ray is parallel to, up to rounding (|d_a| <= PARALLEL_EPS), is tested by position with
    BOX_EPS voxels of slack: a ray lying in a face of a rotated volume stays inside. Other axes clip exactly.
    """
    t_in = np.zeros(len(o))
    t_out = np.full(len(o), np.inf)
    inside = np.ones(len(o), dtype=bool)
    for a in range(3):
        da, oa = d[:, a], o[:, a]
        par = np.abs(da) <= PARALLEL_EPS
        inside &= ~par | ((oa >= -BOX_EPS) & (oa <= hi[a] + BOX_EPS))
        safe = np.where(par, 1.0, da)
        ta, tb = (0.0 - oa) / safe, (hi[a] - oa) / safe
        t_in = np.where(par, t_in, np.maximum(t_in, np.minimum(ta, tb)))
        t_out = np.where(par, t_out, np.minimum(t_out, np.maximum(ta, tb)))
    hit = inside & (t_in <= t_out)
    return t_in, np.where(hit, t_out, t_in), hit


def default_step(geometry: Geometry) -> float:
    return DEFAULT_STEP_VOXELS * float(min(geometry.spacing))


def render_reference(data: np.ndarray, geometry: Geometry, scene: Scene, step: float | None = None,
                     chunk: int = 8192, labels: tuple[np.ndarray, Geometry] | None = None,
                     shadow_step: float | None = None) -> np.ndarray:
    """Render `scene` of the volume (data (nz, ny, nx), geometry) -> float64 (H, W, 4), row 0 at the top.

    `step` is the integration step in world units (default: DEFAULT_STEP_VOXELS of the smallest spacing);
    results converge as it shrinks (see module docstring for the order per mode). `labels` is the label
    volume (data, geometry) of `scene.labels` (the frame it names), required when the scene has labels.
    `shadow_step` (world; default `step`) is the step of the light's transmittance integral (shadows).
    """
    if scene.labels is not None and labels is None:
        raise ValueError("the scene names a label volume: pass labels=(data, geometry)")
    step = default_step(geometry) if step is None else float(step)
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step}")
    field = FieldRef(data, geometry)
    tf = TransferFunctionRef(scene.transfer_function)
    label_field = LabelField(*labels) if scene.labels is not None else None
    shadow = (Shadow(field, geometry, tf, scene, step if shadow_step is None else float(shadow_step),
                     label_field) if scene.casts_shadows else None)
    h, w = scene.height, scene.width
    offsets = subpixel_offsets(scene.samples_per_pixel)
    flat = np.arange(h * w)
    out = np.zeros((h * w, 4))
    for off in offsets:
        for s in range(0, h * w, chunk):
            pix = flat[s:s + chunk]
            o, d = camera_rays(scene, pix // w, pix % w, off)
            if uses_v2(scene):
                out[pix] += _trace_domain(field, geometry, tf, scene, o, d, step, label_field, shadow)
            else:
                out[pix] += _trace(field, geometry, tf, scene, o, d, step, shadow)
    out /= len(offsets)
    return out.reshape(h, w, 4)


def _trace(field: FieldRef, geometry: Geometry, tf: TransferFunctionRef, scene, o_world, d_world, step,
           shadow: Shadow | None = None):
    """RGBA of world rays (unit directions) -> (N, 4)."""
    # index = D^T (x - origin) / spacing; t stays world distance because d_world is unit
    o = geometry.world_to_index(o_world)
    d = (d_world @ field.D) / field.spacing
    t0, t1, hit = clip_to_box(o, d, field.hi)
    bg = np.asarray(scene.background, dtype=np.float64)
    rgba = np.zeros((len(o), 4))
    rgba[:, :3] = bg
    if not hit.any():
        return rgba
    sel = np.flatnonzero(hit)
    ray = _Rays(o[sel], d[sel], t0[sel], t1[sel], step)
    light = (*light_vectors(scene, camera_basis(scene.camera)[0]), shadow)
    mode = scene.mode
    if mode == "composite":
        rgba[sel] = _composite(field, tf, scene, ray, light, bg)
    elif mode in ("mip", "minip", "average"):
        m = _extreme(field, scene, ray, mode)[0] if mode != "average" else _average(field, scene, ray)
        a = tf.alpha(m)
        rgba[sel, :3] = a[:, None] * tf.color(m) + (1.0 - a[:, None]) * bg
        rgba[sel, 3] = a
    elif mode == "isosurface":
        rgba[sel] = _isosurface(field, tf, scene, ray, light, bg)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    return rgba


def uses_v2(scene: Scene) -> bool:
    """Whether the scene restricts the domain or changes the material (crop, planes, labels, gradient
    opacity in composite): v1 scenes keep the v1 path, so their pixels do not change at all."""
    return (scene.crop is not None or bool(scene.clip_planes) or scene.labels is not None
            or (scene.gradient_opacity is not None and scene.mode == "composite"))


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


def domain_rays(field: FieldRef, geometry: Geometry, scene: Scene, o_world, d_world, step,
                label_field: LabelField | None) -> tuple[Pieces, _Rays | None]:
    """The pieces of world rays inside the scene's domain, and the index-space rays of those pieces."""
    o = geometry.world_to_index(o_world)
    d = (d_world @ field.D) / field.spacing
    t0, t1, hit = clip_region(scene, field.hi, o, d, o_world, d_world)
    pieces = domain_pieces(scene, t0, t1, hit, o_world, d_world, label_field)
    if not len(pieces):
        return pieces, None
    return pieces, _Rays(o[pieces.ray], d[pieces.ray], pieces.t0, pieces.t1, step)


def group_starts(ray_of: np.ndarray) -> np.ndarray:
    """For pieces sorted by ray: True at the first piece of each ray."""
    return np.concatenate([[True], ray_of[1:] != ray_of[:-1]]) if len(ray_of) else np.zeros(0, bool)


def before_in_ray(values: np.ndarray, ray_of: np.ndarray) -> np.ndarray:
    """Sum of `values` over the earlier pieces of the same ray (pieces sorted by ray)."""
    total = np.cumsum(values) - values
    starts = np.flatnonzero(group_starts(ray_of))
    counts = np.diff(np.append(starts, len(values)))
    return total - np.repeat(total[starts], counts)


def _trace_domain(field, geometry, tf, scene, o_world, d_world, step, label_field, shadow=None):
    """RGBA of world rays through the v2 domain: each piece integrated alone, combined per ray."""
    n = len(o_world)
    bg = np.asarray(scene.background, dtype=np.float64)
    rgba = np.zeros((n, 4))
    rgba[:, :3] = bg
    pieces, ray = domain_rays(field, geometry, scene, o_world, d_world, step, label_field)
    if ray is None:
        return rgba
    look = Look(scene, pieces.segment)
    light = (*light_vectors(scene, camera_basis(scene.camera)[0]), shadow)
    mode, r = scene.mode, pieces.ray
    if mode == "composite":
        col, tau = _composite_sums(field, tf, scene, ray, light, look)
        tau_ray = np.zeros(n)
        np.add.at(tau_ray, r, tau)
        if scene.volume_model == "emission_absorption":  # front to back: each piece behind the earlier
            col = col * np.exp(-before_in_ray(tau, r))[:, None]
        col_ray = np.zeros((n, 3))
        np.add.at(col_ray, r, col)
        hit = np.zeros(n, bool)
        hit[r] = True
        rgba[hit] = _composite_finish(col_ray[hit], tau_ray[hit], scene.volume_model, bg)
    elif mode in ("mip", "minip"):
        m = np.full(n, -np.inf if mode == "mip" else np.inf)
        (np.maximum if mode == "mip" else np.minimum).at(m, r, _extreme(field, scene, ray, mode)[0])
        sel = np.unique(r)
        a = tf.alpha(m[sel])
        rgba[sel, :3] = a[:, None] * tf.color(m[sel]) + (1.0 - a[:, None]) * bg
        rgba[sel, 3] = a
    elif mode == "average":
        total, length = _average_sums(field, scene, ray)
        tot, ln = np.zeros(n), np.zeros(n)
        np.add.at(tot, r, total)
        np.add.at(ln, r, length)
        sel = np.unique(r)
        m = tot[sel] / ln[sel]
        a = tf.alpha(m)
        rgba[sel, :3] = a[:, None] * tf.color(m) + (1.0 - a[:, None]) * bg
        rgba[sel, 3] = a
    elif mode == "isosurface":
        t_hit = _iso_hits(field, scene, ray)
        first = first_hit_piece(t_hit, r)
        out = _iso_color(field, tf, scene, ray, first, t_hit[first], light, look)
        rgba[r[first], :3] = out
        rgba[r[first], 3] = 1.0
    return rgba


def first_hit_piece(t_hit: np.ndarray, ray_of: np.ndarray) -> np.ndarray:
    """Indices of the first piece with a hit (finite t_hit) of each ray that has one."""
    hits = np.flatnonzero(np.isfinite(t_hit))
    if not len(hits):
        return hits
    return hits[group_starts(ray_of[hits])]


class _Rays:
    """Clipped index-space rays and their segment counts.

    Segment k is [t0 + k step, min(t0 + (k+1) step, t1)].
    """

    def __init__(self, o, d, t0, t1, step):
        self.o, self.d, self.t0, self.t1, self.step = o, d, t0, t1, step
        self.nseg = np.ceil((t1 - t0) / step).astype(np.int64)  # 0 for a zero-length chord

    def points(self, idx, t):
        """Index-space points at parameters t (R, K) of rays idx (R,)."""
        return self.o[idx, None, :] + t[..., None] * self.d[idx, None, :]

    def blocks(self, keep=None):
        """Yield (idx, k (K,), a, b, valid) segment blocks in ray order; `keep(idx)` may retire rays early.

        A block is rectangular: `valid` (R, K) marks the segments a ray really has (k < its nseg); the others
        lie beyond t1 and have b - a <= 0.
        """
        start = 0
        nmax = int(self.nseg.max()) if len(self.nseg) else 0
        idx = np.flatnonzero(self.nseg > 0)
        while start < nmax and len(idx):
            kk = min(max(1, BLOCK // len(idx)), int(self.nseg[idx].max()) - start)
            k = start + np.arange(kk)
            a = self.t0[idx, None] + k * self.step
            b = np.minimum(a + self.step, self.t1[idx, None])
            yield idx, k, a, b, k[None, :] < self.nseg[idx, None]
            start += kk
            idx = idx[self.nseg[idx] > start]
            if keep is not None and len(idx):
                idx = idx[keep(idx)]


def _composite(field, tf, scene, ray: _Rays, light, bg):
    col, tau = _composite_sums(field, tf, scene, ray, light)
    return _composite_finish(col, tau, scene.volume_model, bg)


def _composite_finish(col, tau, model, bg):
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


def _material(field, tf, scene, p, idx, look: Look | None, need_color: bool, light):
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


def _composite_sums(field, tf, scene, ray: _Rays, light, look: Look | None = None):
    """Per ray: the colour integral (C, or the emission-only integral) and the optical depth."""
    n = len(ray.t0)
    tau = np.zeros(n)  # optical depth so far
    col = np.zeros((n, 3))  # emission-absorption C, or the emission-only integral
    model = scene.volume_model
    keep = None if model == "emission" else (lambda idx: tau[idx] < TAU_DONE)
    for idx, _k, a, b, _valid in ray.blocks(keep):
        dl = np.maximum(b - a, 0.0)
        p = ray.points(idx, 0.5 * (a + b))
        sigma, c = _material(field, tf, scene, p, idx, look, model != "absorption", light)
        seg = dl > 0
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


def _node_values(field, scene, ray: _Rays):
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


def _extreme(field, scene, ray: _Rays, mode):
    """Per ray: (the extreme value, the first t found where it is taken)."""
    sign = 1.0 if mode == "mip" else -1.0  # minimise -v for minip
    n = len(ray.t0)
    best = np.full(n, -np.inf)
    best_t = ray.t0.copy()
    for idx, t, v, _prev, valid in _node_values(field, scene, ray):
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


def _average(field, scene, ray: _Rays):
    n = len(ray.t0)
    total, length = _average_sums(field, scene, ray)
    at_point = field.value(ray.points(np.arange(n), ray.t0[:, None])[:, 0], scene.interpolation)
    return np.where(length > 0, total / np.where(length > 0, length, 1.0), at_point)


def _average_sums(field, scene, ray: _Rays):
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


def _isosurface(field, tf, scene, ray: _Rays, light, bg):
    t = _iso_hits(field, scene, ray)
    out = np.zeros((len(ray.t0), 4))
    out[:, :3] = bg
    r = np.flatnonzero(np.isfinite(t))
    if len(r):
        out[r, :3] = _iso_color(field, tf, scene, ray, r, t[r], light)
        out[r, 3] = 1.0
    return out


def _iso_hits(field, scene, ray: _Rays) -> np.ndarray:
    """Per ray: t of the first point with v >= iso_value (NaN: no hit); entering above hits at t0."""
    iso = float(scene.iso_value)
    n = len(ray.t0)
    hit_hi = np.full(n, np.nan)  # first node with v >= iso
    hit_lo = np.full(n, np.nan)  # the node before it (NaN: entered above -> hit at that node)
    for idx, t, v, prev, valid in _node_values(field, scene, ray):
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


def _iso_color(field, tf, scene, ray: _Rays, r, t, light, look: Look | None = None) -> np.ndarray:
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


class Shadow:
    """The light's transmittance T_L(x) along the half-line x + s L, s > 0, through the scene's domain.

    Composite: exp(-integral sigma) with the scene's own extinction (TF, gradient opacity, segments; crop,
    clip planes and masks cut the half-line exactly, server/core/domain.py), by the same midpoint rule as
    the primary rays at `step` (second order; tests/unit/test_shadows.py shows it converge). Isosurface: 0
    when the half-line meets a domain point with v >= iso_value at s > 0 (the primary rays' search and
    bisection from s = START_EPS voxels), else 1.
    """

    START_EPS = 1e-6  # voxels (of the smallest spacing) past x where the isosurface's half-line starts

    def __init__(self, field, geometry, tf, scene, step, label_field) -> None:
        self.field, self.geometry, self.tf = field, geometry, tf
        self.step, self.label_field = step, label_field
        self.light = light_vectors(scene, camera_basis(scene.camera)[0])[0]
        # the extinction alone, with the scene's domain and looks: an unshaded absorption composite
        self.scene = dataclasses.replace(scene, volume_model="absorption", shading=None, light=None)
        self.eps = self.START_EPS * float(min(geometry.spacing))

    def _rays(self, p_index: np.ndarray, offset: float):
        flat = p_index.reshape(-1, 3)
        o_w = self.geometry.index_to_world(flat) + offset * self.light
        d_w = np.broadcast_to(self.light, o_w.shape).copy()
        return domain_rays(self.field, self.geometry, self.scene, o_w, d_w, self.step, self.label_field)

    def transmittance(self, p_index: np.ndarray) -> np.ndarray:
        """T_L at index points (..., 3) -> (...)."""
        pieces, ray = self._rays(p_index, 0.0)
        tau = np.zeros(int(np.prod(p_index.shape[:-1])))
        if ray is not None:
            look = Look(self.scene, pieces.segment)
            _col, t = _composite_sums(self.field, self.tf, self.scene, ray, None, look)
            np.add.at(tau, pieces.ray, t)
        return np.exp(-tau).reshape(p_index.shape[:-1])

    def visibility(self, p_index: np.ndarray) -> np.ndarray:
        """1 where the half-line from each index point (..., 3) towards L meets no v >= iso_value, else 0."""
        pieces, ray = self._rays(p_index, self.eps)
        vis = np.ones(int(np.prod(p_index.shape[:-1])))
        if ray is not None:
            blocked = np.isfinite(_iso_hits(self.field, self.scene, ray))
            vis[pieces.ray[blocked]] = 0.0
        return vis.reshape(p_index.shape[:-1])
