"""The scene's camera (server/core/scene.py; docs/api.md, "Scene" / Camera) as pure numpy math.

Conventions: world units; `forward = normalize(target - position)`, `right = normalize(forward x up)`,
`true_up = right x forward`. Pixel (row, col) has `x = (2(col + 0.5)/W - 1) * W/H`, `y = 1 - 2(row + 0.5)/H`:
row 0 is the TOP of the image, column 0 the LEFT. Perspective rays leave `position` along
`forward + tan(fov/2) (x right + y true_up)`; orthographic rays leave
`position + (ortho_height/2)(x right + y true_up)` along `forward`. No near/far clipping.

The renderer evaluates the same formulas per fragment; this module is the reference the tests use and the
source of the per-frame uniforms (basis vectors, sub-pixel offsets).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from server.core.scene import Camera

# The contract's degeneracy threshold: |forward x up| < 1e-6 |up| is refused.
UP_PARALLEL_TOL = 1e-6


@dataclass(frozen=True)
class CameraBasis:
    position: np.ndarray  # (3,) float64, world
    forward: np.ndarray  # unit
    right: np.ndarray  # unit
    up: np.ndarray  # unit (true_up)
    projection: str  # "perspective" | "orthographic"
    tan_half_fov: float  # perspective only
    half_height: float  # orthographic only: ortho_height / 2


def camera_basis(
    position,
    target,
    up,
    projection: str = "perspective",
    fov_deg: float = 30.0,
    ortho_height: float | None = None,
) -> CameraBasis:
    """The camera frame; ValueError (naming the field) on a degenerate camera. In plain floats: numpy's
    cost per call on 3-vectors made this 0.16 ms, once a request (the schema checks a scene's camera with
    it, basis_of keeps it for the plan)."""
    pos = tuple(float(v) for v in position)
    fwd = [float(t) - p for t, p in zip(target, pos, strict=True)]
    upv = [float(v) for v in up]
    if not any(fwd):
        raise ValueError("camera.position must differ from camera.target")
    if not any(upv):
        raise ValueError("camera.up must not be zero or parallel to the view direction (target - position)")
    # scaled by the largest component first: the norm of a vector like (0, 0, 1e-300) underflows to 0
    fwd = _scaled(fwd, max(map(abs, fwd)))
    fwd = _scaled(fwd, _norm(fwd))
    upv = _scaled(upv, max(map(abs, upv)))
    cross = _cross(fwd, upv)
    if _norm(cross) < UP_PARALLEL_TOL * _norm(upv):
        raise ValueError("camera.up must not be zero or parallel to the view direction (target - position)")
    right = _scaled(cross, _norm(cross))
    true_up = _cross(right, fwd)
    pos, fwd, right, true_up = (np.array(v, dtype=np.float64) for v in (pos, fwd, right, true_up))
    if projection == "orthographic":
        if ortho_height is None or not ortho_height > 0:
            raise ValueError("camera.ortho_height (> 0, world units) is required for an orthographic camera")
        return CameraBasis(pos, fwd, right, true_up, projection, 0.0, 0.5 * float(ortho_height))
    return CameraBasis(pos, fwd, right, true_up, "perspective", math.tan(math.radians(fov_deg) / 2.0), 0.0)


def _scaled(v: list[float], d: float) -> list[float]:
    return [c / d for c in v]


def _norm(v: list[float]) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _cross(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def basis_of(camera: Camera) -> CameraBasis:
    """CameraBasis of a scene's camera (server/core/scene.py). The same camera gives the same (shared,
    read-only) basis: a plan asks twice (the frame limit's pixel count, then the plan)."""
    try:
        return _basis(camera)
    except TypeError:  # built by hand with lists (unhashable): no cache
        return _basis.__wrapped__(camera)


@functools.lru_cache(maxsize=16)
def _basis(camera: Camera) -> CameraBasis:
    basis = camera_basis(
        camera.position, camera.target, camera.up, camera.projection, camera.fov_deg, camera.ortho_height
    )
    for v in (basis.position, basis.forward, basis.right, basis.up):
        v.setflags(write=False)
    return basis


def pixel_xy(rows, cols, width: int, height: int, offset=(0.5, 0.5)) -> tuple[np.ndarray, np.ndarray]:
    """Screen coordinates (x, y) of points inside pixels; offset (dx, dy) in [0, 1) from the pixel's
    top-left corner ((0.5, 0.5) = the centre, as the contract defines)."""
    cols = np.asarray(cols, dtype=np.float64)
    rows = np.asarray(rows, dtype=np.float64)
    x = (2.0 * (cols + offset[0]) / width - 1.0) * (width / height)
    y = 1.0 - 2.0 * (rows + offset[1]) / height
    return x, y


def rays(cam: CameraBasis, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origins and UNIT directions (world) of the rays through screen points (x, y); shape (..., 3)."""
    x = np.asarray(x, dtype=np.float64)[..., None]
    y = np.asarray(y, dtype=np.float64)[..., None]
    if cam.projection == "orthographic":
        origins = cam.position + cam.half_height * (x * cam.right + y * cam.up)
        dirs = np.broadcast_to(cam.forward, origins.shape).copy()
        return origins, dirs
    d = cam.forward + cam.tan_half_fov * (x * cam.right + y * cam.up)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(cam.position, d.shape).copy(), d


def image_rays(cam: CameraBasis, width: int, height: int, offset=(0.5, 0.5)) -> tuple[np.ndarray, np.ndarray]:
    """Rays of every pixel, arrays of shape (height, width, 3), row 0 at the top."""
    rows, cols = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    return rays(cam, *pixel_xy(rows, cols, width, height, offset))


def pixel_rect(cam: CameraBasis, points, width: int, height: int,
               margin: int = 1) -> tuple[int, int, int, int] | None:
    """The pixels holding every ray (at any offset inside its pixel) that meets the convex hull of the
    world `points` ((n, 3)): (col0, row0, col1, row1), columns [col0, col1) and rows [row0, row1) from the
    top, cut to the image (col0 == col1 when none), widened by `margin` pixels on each side for rounding.
    A convex set in front of the eye projects inside the hull of its points' projections, so the
    bounding rectangle of those holds it. None (every pixel may) where a perspective camera has a point
    at or behind its eye plane. It runs per frame on the GL thread for 8 corners: the products in numpy,
    the rest in plain floats (numpy's cost per call made it 0.1 ms a frame; now ~0.04 ms)."""
    v = np.asarray(points, dtype=np.float64) - cam.position
    r, u = (v @ cam.right).tolist(), (v @ cam.up).tolist()
    if cam.projection == "orthographic":
        xs, ys = [a / cam.half_height for a in r], [a / cam.half_height for a in u]
    else:
        f = (v @ cam.forward).tolist()
        if not min(f) > 0:
            return None
        xs = [a / (d * cam.tan_half_fov) for a, d in zip(r, f)]
        ys = [a / (d * cam.tan_half_fov) for a, d in zip(u, f)]
    if not all(map(math.isfinite, xs + ys)):
        return None
    # pixel_xy inverted: col + dx = (x H / W + 1) W / 2 and row + dy = (1 - y) H / 2 for offsets in [0, 1)
    col0 = max(math.floor((min(xs) * height / width + 1.0) * width / 2.0) - margin, 0)
    col1 = min(math.floor((max(xs) * height / width + 1.0) * width / 2.0) + 1 + margin, width)
    row0 = max(math.floor((1.0 - max(ys)) * height / 2.0) - margin, 0)
    row1 = min(math.floor((1.0 - min(ys)) * height / 2.0) + 1 + margin, height)
    if col0 >= col1 or row0 >= row1:
        return (0, 0, 0, 0)
    return (col0, row0, col1, row1)


def subpixel_offsets(n: int) -> np.ndarray:
    """The documented, deterministic pattern of `samples_per_pixel` rays inside a pixel: (n, 2) offsets
    (dx, dy) in (0, 1) from the pixel's top-left corner.

    n = 1 is the pixel centre. Otherwise a rank-1 lattice (a Fibonacci lattice when n is a Fibonacci
    number): sample k sits at ((k + 0.5)/n, (k g mod n + 0.5)/n), with g the integer nearest to n/phi that
    is coprime with n. Every one of the n columns and n rows of an n x n subdivision holds exactly one
    sample (stratified in x and in y, "n-rooks"), and the lattice spreads the samples evenly in 2-D.
    """
    if n < 1:
        raise ValueError("samples_per_pixel must be >= 1")
    if n == 1:
        return np.array([[0.5, 0.5]])
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    target = n / phi
    g = min((c for c in range(1, n) if math.gcd(c, n) == 1), key=lambda c: (abs(c - target), c))
    k = np.arange(n)
    return np.stack([(k + 0.5) / n, ((k * g) % n + 0.5) / n], axis=1)
