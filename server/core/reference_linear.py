"""Exact composite frames of LINEAR fields: the truth for sharp transfer functions (no GL).

About this technique
--------------------
When a volume's samples are a linear function of the index, v = v0 + g . (i, j, k), its trilinear
reconstruction is that function everywhere, so the value is linear along every ray and the contract's
emission-absorption integral splits at the transfer function's points into parts where alpha and c are
linear in the ray parameter. Each part is integrated on `parts` equal sub-intervals, each with its exact
optical depth (tau = l / unit_distance * (H(a1) - H(a0)) / (a1 - a0), H(a) = (1 - a) ln(1 - a) + a the
antiderivative of -ln(1 - a), finite at a = 1) and the colour at its midpoint, composited with exact
exponentials: the colour rule's error falls as parts^-2 and nothing else is approximated (an alpha = 1
stretch is opaque at once). The general reference renderer (reference.py) samples the TF at a step and
cannot resolve a spike narrower than it; this one has no step. It shares the camera and clipping
formulas of reference.py and nothing of the GL renderer's integrator.
"""

from __future__ import annotations

import numpy as np

from server.core.reference_rays import camera_basis, camera_rays, clip_to_box, subpixel_offsets
from server.core.transfer import evaluate
from server.volumes.model import Geometry

PARTS = 400  # sub-intervals per part of a ray between two TF points


def _depth(a0: np.ndarray, a1: np.ndarray, length: np.ndarray, unit_distance: float) -> np.ndarray:
    """Exact optical depth of alpha linear from a0 to a1 over `length`."""
    def h(a):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a < 1, (1 - a) * np.log1p(-np.minimum(a, 1 - 1e-300)) + a, 1.0)

    with np.errstate(divide="ignore", invalid="ignore"):
        quotient = (h(a1) - h(a0)) / (a1 - a0)
        mid = -np.log1p(-np.minimum(0.5 * (a0 + a1), 1.0))
    mean = np.where(np.abs(a1 - a0) > 1e-7, quotient, mid)
    mean = np.where((a0 >= 1) & (a1 >= 1), np.inf, mean)
    with np.errstate(invalid="ignore"):  # 0 * inf where length is 0: not used
        return np.where(length > 0, length * mean / unit_distance, 0.0)


def composite_linear(color, opacity, unit_distance: float, v_enter, v_exit, length,
                     parts: int = PARTS) -> np.ndarray:
    """(N, 4): premultiplied colour C and alpha of rays along which the value runs linearly from v_enter
    to v_exit over world length `length` (arrays of N)."""
    v_enter, v_exit, length = (np.asarray(x, dtype=np.float64) for x in (v_enter, v_exit, length))
    knots = np.unique(np.concatenate([np.asarray(color, float)[:, 0], np.asarray(opacity, float)[:, 0]]))
    n = len(v_enter)
    col = np.zeros((n, 3))
    tau = np.zeros(n)
    span = v_exit - v_enter
    # ray-parameter fractions where the value crosses a TF point, in ray order, per ray
    with np.errstate(divide="ignore", invalid="ignore"):
        cuts = (knots[None, :] - v_enter[:, None]) / span[:, None]
    cuts = np.where((cuts > 0) & (cuts < 1), cuts, np.nan)
    bounds = np.sort(np.concatenate([np.zeros((n, 1)), cuts, np.ones((n, 1))], axis=1), axis=1)
    k = (np.arange(parts) + 0.5) / parts
    edges = np.arange(parts + 1) / parts
    for q in range(bounds.shape[1] - 1):
        f0, f1 = bounds[:, q], bounds[:, q + 1]
        ok = np.isfinite(f0) & np.isfinite(f1) & (f1 > f0)
        f0, f1 = np.where(ok, f0, 0.0), np.where(ok, f1, 0.0)
        # the part lies between two consecutive TF points (the one-sided limits at a step belong to it):
        # its values are taken strictly inside that interval, so a value that rounds onto a point (a part
        # 1e-5 of the ray long ends there to within float64 rounding) still gets the part's own side
        mid = v_enter + span * 0.5 * (f0 + f1)
        j = np.searchsorted(knots, mid, side="right")
        lo_k = np.nextafter(np.where(j > 0, knots[np.maximum(j - 1, 0)], -np.inf), np.inf)
        hi_k = np.nextafter(np.where(j < len(knots), knots[np.minimum(j, len(knots) - 1)], np.inf), -np.inf)
        # alpha is linear on a part: 0 at both of its ends is 0 all along, which adds nothing (weight 0,
        # depth 0); only the other rays are integrated (most of a spike TF's parts are empty)
        ends = np.clip(v_enter[:, None] + span[:, None] * np.stack([f0, f1], axis=1), lo_k[:, None],
                       hi_k[:, None])
        a_ends = evaluate(color, opacity, ends)[..., 3]
        (r,) = np.nonzero(ok & (a_ends.max(axis=1) > 0))
        if not len(r):
            continue
        f0, f1, ve, sp = f0[r], f1[r], v_enter[r], span[r]
        # the part's sub-interval edges and midpoints as ray fractions (R, parts(+1))
        e = f0[:, None] + (f1 - f0)[:, None] * edges[None, :]
        m = f0[:, None] + (f1 - f0)[:, None] * k[None, :]
        inside = np.clip(ve[:, None] + sp[:, None] * e, lo_k[r, None], hi_k[r, None])
        a_e = evaluate(color, opacity, inside)[..., 3]
        c_m = evaluate(color, opacity, ve[:, None] + sp[:, None] * m)[..., :3]
        dl = (length[r] * (f1 - f0))[:, None] / parts * np.ones((1, parts))
        dtau = _depth(a_e[:, :-1], a_e[:, 1:], dl, unit_distance)
        before = tau[r, None] + np.concatenate([np.zeros((len(r), 1)), np.cumsum(dtau[:, :-1], axis=1)],
                                               axis=1)
        with np.errstate(invalid="ignore"):
            weight = np.exp(-before) * -np.expm1(-dtau)
        col[r] += np.einsum("rk,rkc->rc", np.nan_to_num(weight), c_m)
        tau[r] += dtau.sum(axis=1)
    # a ray of constant value (span 0): homogeneous material
    flat = (span == 0) & (length > 0)
    if flat.any():
        rgba = evaluate(color, opacity, v_enter[flat])
        t = _depth(rgba[:, 3], rgba[:, 3], length[flat], unit_distance)
        col[flat] = rgba[:, :3] * -np.expm1(-t)[:, None]
        tau[flat] = t
    return np.concatenate([col, -np.expm1(-tau)[:, None]], axis=1)


def render_linear(v0: float, gradient, dims, geometry: Geometry, scene, parts: int = PARTS) -> np.ndarray:
    """The exact frame (H, W, 4) of `scene` (composite, emission_absorption or absorption) of a volume of
    `dims` = (nx, ny, nz) whose sample (i, j, k) is v0 + gradient . (i, j, k): rows top to bottom,
    the contract's pixel = C + T_end background, alpha = 1 - T_end, rays missing the domain background
    with alpha 0; the mean over the scene's samples_per_pixel rays."""
    tf = scene.transfer_function
    g = np.asarray(gradient, dtype=np.float64)
    hi = np.asarray(dims, dtype=np.float64) - 1.0
    h, w = scene.height, scene.width
    bg = np.asarray(scene.background, dtype=np.float64)
    rows, cols = np.divmod(np.arange(h * w), w)
    out = np.zeros((h * w, 4))
    camera_basis(scene.camera)  # the same checks as the reference renderer
    for off in subpixel_offsets(scene.samples_per_pixel):
        o_world, d_world = camera_rays(scene, rows, cols, off)
        o = geometry.world_to_index(o_world)
        d = (d_world @ np.asarray(geometry.direction, dtype=np.float64)) / np.asarray(geometry.spacing)
        t0, t1, hit = clip_to_box(o, d, hi)
        va = v0 + (o + t0[:, None] * d) @ g
        vb = v0 + (o + t1[:, None] * d) @ g
        rgba = composite_linear(tf.color, tf.opacity, float(tf.unit_distance), va, vb,
                                np.where(hit, t1 - t0, 0.0), parts)
        t_end = 1.0 - rgba[:, 3]
        if scene.volume_model == "absorption":
            rgba[:, :3] = 0.0
        px = np.concatenate([rgba[:, :3] + t_end[:, None] * bg, rgba[:, 3:]], axis=1)
        px[~hit] = np.append(bg, 0.0)
        out += px
    return (out / len(subpixel_offsets(scene.samples_per_pixel))).reshape(h, w, 4)
