"""Picking: what lies under an image point, by the reference's float64 march (no GL).

The contract's rule per mode, on the single ray through the image point (the camera formulas with
`col + 0.5 -> col`; no sub-pixel pattern, jitter or reduced resolution), over the scene's domain:
- composite: the first point where `1 - T(s)` reaches 1/2, i.e. the optical depth reaches ln 2. Each
  segment of the march (length `step`) carries the extinction at its midpoint, as in the reference
  renderer, and the crossing is placed exactly inside the segment for that constant extinction, so the
  distance is off by less than `step` (the contract allows the sample distance);
- isosurface: the hit, refined by bisection to float64 precision;
- mip / minip: the first point where v equals the extreme, to the golden-section search's precision;
- average: no point (`hit` false).
Rays retire as soon as they are decided, so a pick costs one march to the picked point, not the frame's.
"""

from __future__ import annotations

import math

import numpy as np

from server.core.domain import LabelField
from server.core.reference_modes import Look, extreme, iso_hits, material
from server.core.reference_rays import (
    Rays,
    camera_basis,
    camera_rays,
    domain_rays,
    first_hit_piece,
    group_starts,
)
from server.core.reference_tf import FieldRef, TransferFunctionRef
from server.core.scene import Scene
from server.volumes.model import Geometry

LN2 = math.log(2.0)
CHUNK = 2048  # rays per pass (the label crossings take rays x label planes of memory)


def pick(data: np.ndarray, geometry: Geometry, scene: Scene, pixels, step: float,
         labels: tuple[np.ndarray, Geometry] | None = None) -> list[dict]:
    """One {"hit", "world", "distance", "value", "label"} per image point [col, row] (pixel units)."""
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    field = FieldRef(data, geometry)
    tf = TransferFunctionRef(scene.transfer_function)
    label_field = LabelField(*labels) if scene.labels is not None and labels is not None else None
    out: list[dict] = []
    for s in range(0, len(pts), CHUNK):
        part = pts[s:s + CHUNK]
        o_w, d_w = camera_rays(scene, part[:, 1], part[:, 0], offset=(0.0, 0.0))
        t = _pick_t(field, geometry, tf, scene, o_w, d_w, step, label_field)
        hit = np.isfinite(t)
        world = o_w + np.where(hit, t, 0.0)[:, None] * d_w
        values = field.value(geometry.world_to_index(world), scene.interpolation)
        raw = label_field.labels_at(world) if label_field is not None else None
        for n in range(len(part)):
            if not hit[n]:
                out.append({"hit": False, "world": None, "distance": None, "value": None, "label": None})
                continue
            out.append({
                "hit": True,
                "world": [float(v) for v in world[n]],
                "distance": float(t[n]),
                "value": float(values[n]),
                "label": float(raw[n]) if raw is not None else None,
            })
    return out


def _pick_t(field, geometry, tf, scene, o_w, d_w, step, label_field) -> np.ndarray:
    """Per ray: the picked point's distance t, NaN where nothing is picked."""
    n = len(o_w)
    t = np.full(n, np.nan)
    if scene.mode == "average":
        return t
    pieces, ray = domain_rays(field, geometry, scene, o_w, d_w, step, label_field)
    if ray is None:
        return t
    r = pieces.ray
    if scene.mode == "isosurface":
        t_hit = iso_hits(field, scene, ray)
        first = first_hit_piece(t_hit, r)
        t[r[first]] = t_hit[first]
    elif scene.mode in ("mip", "minip"):
        m, at = extreme(field, scene, ray, scene.mode)
        best = np.full(n, -np.inf if scene.mode == "mip" else np.inf)
        (np.maximum if scene.mode == "mip" else np.minimum).at(best, r, m)
        on = np.flatnonzero(m == best[r])  # pieces taking their ray's extreme; the first one per ray wins
        on = on[group_starts(r[on])]
        t[r[on]] = at[on]
    else:
        _composite_pick(field, tf, scene, pieces, ray, t)
    return t


def _composite_pick(field, tf, scene, pieces, ray: Rays, t: np.ndarray) -> None:
    """Fill t with the distance where each ray's optical depth reaches ln 2, piece after piece."""
    r = pieces.ray
    starts = np.flatnonzero(group_starts(r))
    rank = np.arange(len(r)) - np.repeat(starts, np.diff(np.append(starts, len(r))))
    tau = np.zeros(len(t))
    light = -camera_basis(scene.camera)[0]
    for k in range(int(rank.max()) + 1 if len(rank) else 0):
        sel = np.flatnonzero((rank == k) & np.isnan(t[r]))
        if not len(sel):
            break
        sub = Rays(ray.o[sel], ray.d[sel], ray.t0[sel], ray.t1[sel], ray.step)
        look = Look(scene, pieces.segment[sel])
        t_sel, tau_sel = _crossing(field, tf, scene, sub, LN2 - tau[r[sel]], look, light)
        t[r[sel]] = t_sel
        tau[r[sel]] += tau_sel


def _crossing(field, tf, scene, ray: Rays, target: np.ndarray, look: Look, light):
    """Per ray: (t where the optical depth from t0 reaches target, NaN if it does not; depth marched)."""
    n = len(ray.t0)
    tau = np.zeros(n)
    t_hit = np.full(n, np.nan)
    for idx, _k, a, b, _valid in ray.blocks(lambda idx: np.isnan(t_hit[idx])):
        dl = np.maximum(b - a, 0.0)
        sigma, _ = material(field, tf, scene, ray.points(idx, 0.5 * (a + b)), idx, look, False, light)
        with np.errstate(invalid="ignore"):
            dtau = np.where(dl > 0, sigma * dl, 0.0)
        cum = tau[idx, None] + np.cumsum(dtau, axis=1)
        crossed = cum >= target[idx, None]
        rows = np.flatnonzero(crossed.any(axis=1))
        if len(rows):
            j = np.argmax(crossed[rows], axis=1)
            before = np.where(j > 0, cum[rows, np.maximum(j - 1, 0)], tau[idx[rows]])
            s = sigma[rows, j]
            with np.errstate(invalid="ignore", divide="ignore"):
                inside = np.where(np.isinf(s), 0.0, (target[idx[rows]] - before) / s)
            t_hit[idx[rows]] = a[rows, j] + np.clip(inside, 0.0, dl[rows, j])
        tau[idx] = cum[:, -1]
    return t_hit, tau
