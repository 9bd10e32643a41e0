"""The reference renderer's rays: the camera's rays, the box clip, the march's segments and the v2 pieces.

Geometry only (no material): `camera_rays` turns pixels into world rays by the contract's camera formulae,
`clip_to_box` clips index-space rays to the volume's closed box, `Rays` cuts a clipped ray into the march's
segments of length `step`, and `domain_rays` cuts world rays into the pieces inside the scene's v2 domain
(server/core/domain.py). The integrators (server/core/reference_modes.py) march what these produce; the
conventions are those of server/core/reference.py's docstring.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from server.core.domain import LabelField, Pieces, clip_region, domain_pieces
from server.core.reference_tf import FieldRef
from server.core.scene import Camera, Scene
from server.volumes.model import Geometry

# voxels of slack for rays parallel to an axis (rounding of world->index), see reference_rays.clip_to_box
BOX_EPS = 1e-9
PARALLEL_EPS = 1e-13  # |index-space direction component| per world unit below which a ray is parallel
BLOCK = 1 << 18  # samples evaluated per vectorised block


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
    up = np.asarray(camera.up, dtype=np.float64)
    fwd, up = fwd / np.max(np.abs(fwd)), up / np.max(np.abs(up))  # no underflow in the norms: (0, 0, 1e-300)
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, up)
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


class Rays:
    """Clipped index-space rays and their segment counts.

    Segment k is [t0 + k step, min(t0 + (k+1) step, t1)].
    """

    def __init__(self, o: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray, step: float) -> None:
        self.o, self.d, self.t0, self.t1, self.step = o, d, t0, t1, step
        self.nseg = np.ceil((t1 - t0) / step).astype(np.int64)  # 0 for a zero-length chord

    def points(self, idx: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Index-space points at parameters t (R, K) of rays idx (R,)."""
        return self.o[idx, None, :] + t[..., None] * self.d[idx, None, :]

    def blocks(self, keep: Callable[[np.ndarray], np.ndarray] | None = None
               ) -> Iterator[tuple[np.ndarray, ...]]:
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


def split_at_faces(ray: Rays, idx: np.ndarray, a: np.ndarray, b: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Segments [a, b] (R, K) of rays idx cut where they cross a cell face (an integer index coordinate):
    (a', b') (R, K P), in ray order, the parts that cross no face of length 0. The trilinear gradient jumps
    at every face (only its tangential part is continuous), so shading and gradient opacity jump there too:
    the midpoint rule on a segment holding a jump is only first order; on the parts it is second order."""
    b = np.maximum(a, b)  # a block's segments beyond t1 (b < a) stay empty
    o, d = ray.o[idx][:, None, :], ray.d[idx][:, None, :]
    x = o + a[..., None] * d  # (R, K, 3) each segment's start
    per_axis = int(np.ceil(np.abs(ray.d[idx]).max(initial=0.0) * ray.step)) + 1  # faces a segment may cross
    cuts = [a, b]
    for ax in range(3):
        da = d[..., ax]
        first = np.where(da > 0, np.floor(x[..., ax]), np.ceil(x[..., ax]))
        for j in range(1, per_axis + 1):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (first + np.sign(da) * j - o[..., ax]) / da
            cuts.append(np.where((da != 0) & (t > a) & (t < b), t, b))
    edges = np.sort(np.stack(cuts, axis=-1), axis=-1)  # a, the crossings in order, then b repeated
    r, k = a.shape
    return edges[..., :-1].reshape(r, -1), edges[..., 1:].reshape(r, -1)


def domain_rays(field: FieldRef, geometry: Geometry, scene: Scene, o_world: np.ndarray, d_world: np.ndarray,
                step: float, label_field: LabelField | None) -> tuple[Pieces, Rays | None]:
    """The pieces of world rays inside the scene's domain, and the index-space rays of those pieces."""
    o = geometry.world_to_index(o_world)
    d = (d_world @ field.D) / field.spacing
    t0, t1, hit = clip_region(scene, field.hi, o, d, o_world, d_world)
    pieces = domain_pieces(scene, t0, t1, hit, o_world, d_world, label_field)
    if not len(pieces):
        return pieces, None
    return pieces, Rays(o[pieces.ray], d[pieces.ray], pieces.t0, pieces.t1, step)


def group_starts(ray_of: np.ndarray) -> np.ndarray:
    """For pieces sorted by ray: True at the first piece of each ray."""
    return np.concatenate([[True], ray_of[1:] != ray_of[:-1]]) if len(ray_of) else np.zeros(0, bool)


def before_in_ray(values: np.ndarray, ray_of: np.ndarray) -> np.ndarray:
    """Sum of `values` over the earlier pieces of the same ray (pieces sorted by ray)."""
    total = np.cumsum(values) - values
    starts = np.flatnonzero(group_starts(ray_of))
    counts = np.diff(np.append(starts, len(values)))
    return total - np.repeat(total[starts], counts)


def first_hit_piece(t_hit: np.ndarray, ray_of: np.ndarray) -> np.ndarray:
    """Indices of the first piece with a hit (finite t_hit) of each ray that has one."""
    hits = np.flatnonzero(np.isfinite(t_hit))
    if not len(hits):
        return hits
    return hits[group_starts(ray_of[hits])]
