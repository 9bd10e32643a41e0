"""The v2 domain along rays: the clip region (box, crop, clip planes) and the label volume's stretches.

About this technique
--------------------
The clip region is convex (the volume's box, the crop box in the rendered volume's index space, and up to
six half-spaces), so a ray meets it in one interval [t0, t1]: the slab test against the crop box, then
one bound per plane, `(o - q).n + t (d.n) >= 0`. A ray parallel to a plane (|d.n| <= PARALLEL_EPS |n|)
is kept or dropped whole by the sign of `(o - q).n`.

A label volume makes the domain piecewise: the label at a world point is the label volume's nearest
sample (`floor(x + 0.5)` in ITS index space), 0 outside its box, so along a ray it is constant between
the ray's crossings of the planes x_a = m + 1/2 and of the box faces x_a = 0, n_a - 1. The interval is cut
at those crossings, each stretch takes the look of its label (a listed segment, or the TF), neighbours of
the same look merge, and masked stretches (segments of opacity 0) are dropped. What is left are
`Pieces`: sub-intervals of rays, in ray order and along each ray, that a renderer integrates one by one
and combines per ray (front to back). Every number here is exact in float64: no sampling decides where a
mask begins.

`t` is world distance along unit world directions; index-space rays share it (d_index = D^T d / spacing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.core.scene import Scene
from server.volumes.model import Geometry

PARALLEL_EPS = 1e-13  # |d . n| / |n| below which a ray is parallel to a plane (or |d_a| to an index axis)
BOX_EPS = 1e-9  # voxels of slack for rays parallel to an index axis (the reference's rule, reference_rays.py)
LABEL_BOX_EPS = 1e-9  # voxels: a stretch midpoint this close outside the label box counts as inside


def clip_slab(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              t0: np.ndarray, t1: np.ndarray, hit: np.ndarray) -> None:
    """Narrow [t0, t1] (in place) to the index-space box [lo, hi]; clear `hit` where the ray misses it."""
    for a in range(3):
        da, oa = d[:, a], o[:, a]
        par = np.abs(da) <= PARALLEL_EPS
        hit &= ~par | ((oa >= lo[a] - BOX_EPS) & (oa <= hi[a] + BOX_EPS))
        safe = np.where(par, 1.0, da)
        ta, tb = (lo[a] - oa) / safe, (hi[a] - oa) / safe
        t0[:] = np.where(par, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1[:] = np.where(par, t1, np.minimum(t1, np.maximum(ta, tb)))
    hit &= t0 <= t1


def clip_planes(scene: Scene, o_w: np.ndarray, d_w: np.ndarray,
                t0: np.ndarray, t1: np.ndarray, hit: np.ndarray) -> None:
    """Narrow [t0, t1] (in place) to the scene's half-spaces (p - point) . normal >= 0."""
    for plane in scene.clip_planes:
        n = np.asarray(plane.normal, dtype=np.float64)
        s0 = (o_w - np.asarray(plane.point, dtype=np.float64)) @ n
        dn = d_w @ n
        par = np.abs(dn) <= PARALLEL_EPS * float(np.linalg.norm(n))
        hit &= ~par | (s0 >= 0)
        tc = -s0 / np.where(par, 1.0, dn)
        t0[:] = np.where(~par & (dn > 0), np.maximum(t0, tc), t0)
        t1[:] = np.where(~par & (dn < 0), np.minimum(t1, tc), t1)
    hit &= t0 <= t1


def clip_region(scene: Scene, hi: np.ndarray, o: np.ndarray, d: np.ndarray,
                o_w: np.ndarray, d_w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t0, t1, hit) of rays (index space o, d; world o_w, d_w) in the clip region, t >= 0."""
    t0 = np.zeros(len(o))
    t1 = np.full(len(o), np.inf)
    hit = np.ones(len(o), dtype=bool)
    lo, top = np.zeros(3), np.asarray(hi, dtype=np.float64)
    if scene.crop is not None:
        lo = np.maximum(lo, np.asarray(scene.crop.min, dtype=np.float64))
        top = np.minimum(top, np.asarray(scene.crop.max, dtype=np.float64))
    clip_slab(o, d, lo, top, t0, t1, hit)
    clip_planes(scene, o_w, d_w, t0, t1, hit)
    return t0, np.where(hit, t1, t0), hit


class LabelField:
    """A label volume as the renderers read it: the raw label at world points (0 outside its box)."""

    def __init__(self, data: np.ndarray, geometry: Geometry) -> None:
        nz, ny, nx = data.shape
        self.data = np.asarray(data)
        self.geometry = geometry
        self.n = np.array([nx, ny, nz], dtype=np.int64)
        self.D = geometry.matrix
        self.spacing = np.asarray(geometry.spacing, dtype=np.float64)

    def to_index(self, p_w: np.ndarray) -> np.ndarray:
        return self.geometry.world_to_index(p_w)

    def labels_at(self, p_w: np.ndarray) -> np.ndarray:
        """Raw labels (float64) at world points (..., 3): the nearest sample's, 0 outside the box."""
        x = self.to_index(p_w)
        hi = (self.n - 1).astype(np.float64)
        inside = np.all((x >= -LABEL_BOX_EPS) & (x <= hi + LABEL_BOX_EPS), axis=-1)
        idx = np.clip(np.floor(x + 0.5), 0, hi).astype(np.int64)
        vals = self.data[idx[..., 2], idx[..., 1], idx[..., 0]].astype(np.float64)
        return np.where(inside, vals, 0.0)

    def crossings(self, o_w: np.ndarray, d_w: np.ndarray) -> np.ndarray:
        """t of every crossing of each ray with the planes where the nearest label can change: (R, M)."""
        o = self.to_index(o_w)
        d = (d_w @ self.D) / self.spacing
        cols = []
        for a in range(3):
            planes = np.concatenate([[0.0], np.arange(int(self.n[a]) - 1) + 0.5, [float(self.n[a] - 1)]])
            da = d[:, a:a + 1]
            par = np.abs(da) <= PARALLEL_EPS
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (planes[None, :] - o[:, a:a + 1]) / np.where(par, 1.0, da)
            cols.append(np.where(par, np.nan, t))
        return np.concatenate(cols, axis=1)


@dataclass
class Pieces:
    """Sub-intervals of rays inside the domain, ordered by ray and along it.

    `ray` indexes the rays they came from; `segment` is the index of the scene's label segment whose look
    the piece takes, or -1 where the transfer function applies.
    """

    ray: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    segment: np.ndarray

    def __len__(self) -> int:
        return len(self.ray)


def segment_lookup(scene: Scene, raw: np.ndarray) -> np.ndarray:
    """Index of each raw label's listed segment, -1 where the label is not listed."""
    out = np.full(raw.shape, -1, dtype=np.int64)
    if scene.labels is not None:
        for s, seg in enumerate(scene.labels.segments):
            out[raw == seg.label] = s
    return out


def domain_pieces(scene: Scene, t0: np.ndarray, t1: np.ndarray, hit: np.ndarray, o_w: np.ndarray,
                  d_w: np.ndarray, labels: LabelField | None) -> Pieces:
    """The pieces of rays inside the domain: the clip interval cut where the look changes, masks dropped.

    A piece of zero length is no piece: a ray whose part in the domain has zero length misses.
    """
    keep = hit & (t1 > t0)
    rows = np.flatnonzero(keep)
    if scene.labels is None or labels is None or not len(rows):
        return Pieces(rows, t0[rows], t1[rows], np.full(len(rows), -1, dtype=np.int64))
    a0, a1 = t0[rows, None], t1[rows, None]
    cuts = labels.crossings(o_w[rows], d_w[rows])
    cuts = np.where((cuts > a0) & (cuts < a1), cuts, np.nan)
    bounds = np.sort(np.concatenate([a0, cuts, a1], axis=1), axis=1)  # NaN sort last
    a, b = bounds[:, :-1], bounds[:, 1:]
    valid = np.isfinite(b) & (b > a)
    mid = np.where(valid, 0.5 * (a + b), a0)
    pts = o_w[rows, None, :] + mid[..., None] * d_w[rows, None, :]
    look = segment_lookup(scene, labels.labels_at(pts))
    # runs of one look: a new piece starts at a valid stretch whose look differs from the last valid one
    k = np.arange(look.shape[1])
    last_valid = np.maximum.accumulate(np.where(valid, k, -1), axis=1)
    before = np.concatenate([np.full((len(rows), 1), -1), last_valid[:, :-1]], axis=1)
    prev_look = np.where(before >= 0, np.take_along_axis(look, np.maximum(before, 0), axis=1), -2)
    start = valid & (look != prev_look)
    run = np.cumsum(start, axis=1) - 1
    r, c = np.nonzero(valid)
    key = r * look.shape[1] + run[r, c]
    _, first_at = np.unique(key, return_index=True)
    last_at = len(key) - 1 - np.unique(key[::-1], return_index=True)[1]
    piece_rows = r[first_at]
    seg = look[piece_rows, c[first_at]]
    p_t0 = a[piece_rows, c[first_at]]
    p_t1 = b[r[last_at], c[last_at]]
    masked = np.array([s.opacity == 0 for s in scene.labels.segments] + [False])[seg]  # seg -1 -> False
    ok = ~masked
    return Pieces(rows[piece_rows[ok]], p_t0[ok], p_t1[ok], seg[ok])


def check_domain(scene: Scene, dims, label_volume=None) -> None:
    """The v2 checks that need the volumes (422 naming the field): crop within the rendered volume's
    index box, and a label volume of integer labels (`label_volume`: the stored volume scene.labels names)."""
    from server.errors import InvalidRequest
    from server.volumes.labels import holds_integers_cached

    if scene.crop is not None:
        for a in range(3):
            top = int(dims[a]) - 1
            if scene.crop.max[a] > top:
                raise InvalidRequest(
                    f"crop.max[{a}] must be <= {top} (the volume's dims[{a}] - 1: crop is in continuous "
                    f"index coordinates, 0 <= min < max <= n - 1); got {scene.crop.max[a]}"
                )
    if scene.labels is not None and label_volume is not None:
        if not holds_integers_cached(label_volume):
            raise InvalidRequest(
                f"labels.volume_id: volume {label_volume.id!r} ({label_volume.data.dtype.name}) does not "
                f"hold integer labels; a label volume is uint8, int8, uint16, int16, or float32 of integral "
                f"values"
            )
        frames = int(label_volume.frames)
        if not 0 <= scene.labels.frame < frames:
            raise InvalidRequest(
                f"labels.frame must be in [0, {frames - 1}] (the label volume has {frames} frame(s)); "
                f"got {scene.labels.frame}"
            )
