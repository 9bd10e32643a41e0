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
    Where the material depends on the gradient (shading, gradient opacity; trilinear), a segment is cut
    at the cell faces it crosses (the gradient jumps there) and each part gets its own midpoint, so those
    stay second order too (reference_rays.split_at_faces).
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

The code is split by idea: server/core/reference_rays.py (camera rays, the box clip, the march's segments,
the v2 pieces), server/core/reference_modes.py (the integrator of each mode and the material),
server/core/reference_shadow.py (the light's transmittance); this module puts them together per frame.
"""

from __future__ import annotations

import numpy as np

from server.core.domain import LabelField
from server.core.reference_modes import (
    Look,
    average,
    average_sums,
    composite,
    composite_finish,
    composite_sums,
    extreme,
    iso_color,
    iso_hits,
    isosurface,
)
from server.core.reference_rays import (
    Rays,
    before_in_ray,
    camera_basis,
    camera_rays,
    clip_to_box,
    domain_rays,
    first_hit_piece,
    subpixel_offsets,
)
from server.core.reference_shadow import Shadow
from server.core.reference_tf import FieldRef, TransferFunctionRef, light_vectors
from server.core.scene import Scene
from server.volumes.model import Geometry

DEFAULT_STEP_VOXELS = 0.125  # default step as a fraction of the smallest spacing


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
    ray = Rays(o[sel], d[sel], t0[sel], t1[sel], step)
    light = (*light_vectors(scene, camera_basis(scene.camera)[0]), shadow)
    mode = scene.mode
    if mode == "composite":
        rgba[sel] = composite(field, tf, scene, ray, light, bg)
    elif mode in ("mip", "minip", "average"):
        m = extreme(field, scene, ray, mode)[0] if mode != "average" else average(field, scene, ray)
        a = tf.alpha(m)
        rgba[sel, :3] = a[:, None] * tf.color(m) + (1.0 - a[:, None]) * bg
        rgba[sel, 3] = a
    elif mode == "isosurface":
        rgba[sel] = isosurface(field, tf, scene, ray, light, bg)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    return rgba


def uses_v2(scene: Scene) -> bool:
    """Whether the scene restricts the domain or changes the material (crop, planes, labels, gradient
    opacity in composite): v1 scenes keep the v1 path, so their pixels do not change at all."""
    return (scene.crop is not None or bool(scene.clip_planes) or scene.labels is not None
            or (scene.gradient_opacity is not None and scene.mode == "composite"))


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
        col, tau = composite_sums(field, tf, scene, ray, light, look)
        tau_ray = np.zeros(n)
        np.add.at(tau_ray, r, tau)
        if scene.volume_model == "emission_absorption":  # front to back: each piece behind the earlier
            col = col * np.exp(-before_in_ray(tau, r))[:, None]
        col_ray = np.zeros((n, 3))
        np.add.at(col_ray, r, col)
        hit = np.zeros(n, bool)
        hit[r] = True
        rgba[hit] = composite_finish(col_ray[hit], tau_ray[hit], scene.volume_model, bg)
    elif mode in ("mip", "minip"):
        m = np.full(n, -np.inf if mode == "mip" else np.inf)
        (np.maximum if mode == "mip" else np.minimum).at(m, r, extreme(field, scene, ray, mode)[0])
        sel = np.unique(r)
        a = tf.alpha(m[sel])
        rgba[sel, :3] = a[:, None] * tf.color(m[sel]) + (1.0 - a[:, None]) * bg
        rgba[sel, 3] = a
    elif mode == "average":
        total, length = average_sums(field, scene, ray)
        tot, ln = np.zeros(n), np.zeros(n)
        np.add.at(tot, r, total)
        np.add.at(ln, r, length)
        sel = np.unique(r)
        m = tot[sel] / ln[sel]
        a = tf.alpha(m)
        rgba[sel, :3] = a[:, None] * tf.color(m) + (1.0 - a[:, None]) * bg
        rgba[sel, 3] = a
    elif mode == "isosurface":
        t_hit = iso_hits(field, scene, ray)
        first = first_hit_piece(t_hit, r)
        out = iso_color(field, tf, scene, ray, first, t_hit[first], light, look)
        rgba[r[first], :3] = out
        rgba[r[first], 3] = 1.0
    return rgba


