"""Transfer function and reconstruction for the float64 reference renderer (no GL).

An independent reading of docs/api.md ("Render"), kept apart from the GL path on purpose:

* Transfer function: piecewise-linear colour and opacity over data values, constant beyond the end points.
  Points are in non-decreasing value order; at a repeated value the first point is the limit from below,
  the last the limit from above, and the value at exactly that value is the last point's.
  Extinction `sigma(v) = -ln(1 - alpha(v)) / unit_distance`; alpha = 1 gives +inf (opaque at once).
* Reconstruction on grid VERTICES over the closed box [0, n-1]: trilinear, or nearest (`floor(x + 0.5)`).
  The gradient used for shading is always the analytic gradient of the trilinear reconstruction, taken in
  the cell `floor(x)` clamped to [0, n-2] (so it is one-sided on the domain's faces), in world units.

Index space here means continuous (i, j, k); the data array is (nz, ny, nx), so sample (i, j, k) is
`data[k, j, i]`.
"""

from __future__ import annotations

import numpy as np

from server.core.scene import Scene, Shading, TransferFunction
from server.volumes.model import Geometry

GRADIENT_EPSILON_REL = 1e-6  # restated from the service's documentation, see FieldRef.gradient_threshold


class PiecewiseLinear:
    """A piecewise-linear function of the data value with steps at repeated values (contract semantics)."""

    def __init__(self, points) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or len(pts) < 1:
            raise ValueError("a transfer-function list needs at least one [value, ...] point")
        self.x = pts[:, 0].copy()
        self.y = pts[:, 1:].copy()
        if np.any(np.diff(self.x) < 0):
            raise ValueError("transfer-function points must be in non-decreasing value order")
        # Table indexed by j = searchsorted(x, v, "right") = 1 + the LAST point with x_i <= v. Entry 0 is
        # "below the first point", entry n "at or above the last"; both are constant. Entry j in 1..n-1 is the
        # interval [x_{j-1}, x_j) with x_j > x_{j-1} strictly (a repeated value is never an interval's left
        # end but the last of its run), so at a repeated value the last point's value is taken and the
        # first point is the limit from below.
        n = len(self.x)
        xs = np.concatenate([self.x[:1], self.x])
        ys = np.concatenate([self.y[:1], self.y])
        width = np.zeros(n + 1)
        width[1:n] = np.diff(self.x)
        dy = np.zeros_like(ys)
        dy[1:n] = np.diff(self.y, axis=0)
        flat = width <= 0  # only entries 0 and n (constant pieces)
        self._x0, self._w = xs, np.where(flat, 1.0, width)
        self._y0 = np.ascontiguousarray(ys.T)  # (channels, n + 1)
        self._dy = np.ascontiguousarray(np.where(flat[:, None], 0.0, dy).T)

    def __call__(self, v: np.ndarray) -> np.ndarray:
        """Values at data values v (any shape) -> shape v.shape + (channels,)."""
        v = np.asarray(v, dtype=np.float64)
        j = np.searchsorted(self.x, v, side="right")
        w = (v - self._x0.take(j)) / self._w.take(j)
        w = np.clip(w, 0.0, 1.0)  # constant pieces have dy = 0; this guards rounding only
        out = np.empty(v.shape + (self._y0.shape[0],))
        for c in range(self._y0.shape[0]):
            out[..., c] = self._y0[c].take(j) + w * self._dy[c].take(j)
        return out


class TransferFunctionRef:
    """colour(v) -> (..., 3), alpha(v) -> (...), sigma(v) -> (...) per world unit (inf where alpha = 1)."""

    def __init__(self, tf: TransferFunction) -> None:
        self._color = PiecewiseLinear(tf.color)
        self._alpha = PiecewiseLinear(tf.opacity)
        self.unit_distance = float(tf.unit_distance)

    def color(self, v: np.ndarray) -> np.ndarray:
        return self._color(v)

    def alpha(self, v: np.ndarray) -> np.ndarray:
        return self._alpha(v)[..., 0]

    def sigma(self, v: np.ndarray) -> np.ndarray:
        return alpha_to_sigma(self.alpha(v), self.unit_distance)


def alpha_to_sigma(alpha: np.ndarray, unit_distance: float) -> np.ndarray:
    """-ln(1 - alpha) / unit_distance, exactly +inf at alpha = 1 (no warning, no NaN)."""
    with np.errstate(divide="ignore"):
        return -np.log1p(-np.asarray(alpha, dtype=np.float64)) / unit_distance


class FieldRef:
    """The volume as a float64 field on grid vertices, sampled at continuous index-space points."""

    def __init__(self, data: np.ndarray, geometry: Geometry) -> None:
        if data.ndim != 3 or min(data.shape) < 2:
            raise ValueError(f"need a 3-D array with >= 2 samples per axis, got shape {data.shape}")
        nz, ny, nx = data.shape
        self.flat = np.ascontiguousarray(data, dtype=np.float64).ravel()
        self.n = np.array([nx, ny, nz], dtype=np.int64)
        self.hi = (self.n - 1).astype(np.float64)  # upper corner of the closed box
        self.stride = np.array([1, nx, nx * ny], dtype=np.int64)
        self.spacing = np.asarray(geometry.spacing, dtype=np.float64)
        self.D = geometry.matrix
        self.vmin = float(self.flat.min())
        self.vmax = float(self.flat.max())

    def _clamp(self, p: np.ndarray) -> np.ndarray:
        # Points handed in lie on clipped segments, so only rounding can take them out of the box.
        return np.clip(p, 0.0, self.hi)

    def value(self, p: np.ndarray, interpolation: str = "linear") -> np.ndarray:
        """Reconstructed values at index points p (..., 3) (clamped into the box)."""
        p = self._clamp(p)
        if interpolation == "nearest":
            idx = np.minimum(np.floor(p + 0.5).astype(np.int64), self.n - 1)
            return self.flat.take(idx[..., 0] + idx[..., 1] * self.stride[1] + idx[..., 2] * self.stride[2])
        return self._trilinear(p, gradient=False)[0]

    def value_and_gradient(self, p: np.ndarray,
                           interpolation: str = "linear") -> tuple[np.ndarray, np.ndarray]:
        """Values (per `interpolation`) and the WORLD-space gradient of the trilinear field at p."""
        p = self._clamp(p)
        v, g_idx = self._trilinear(p, gradient=True)
        if interpolation == "nearest":
            v = self.value(p, "nearest")
        # index = D^T (x - origin) / spacing  =>  d/dx = D diag(1/spacing) d/dindex
        g_world = (g_idx / self.spacing) @ self.D.T
        return v, g_world

    def _trilinear(self, p: np.ndarray, gradient: bool):
        i0 = np.minimum(np.floor(p).astype(np.int64), self.n - 2)
        f = p - i0
        sx, sy, sz = (int(s) for s in self.stride)
        base = i0[..., 0] + i0[..., 1] * sy + i0[..., 2] * sz  # (an integer matmul is slow in numpy)
        take = self.flat.take
        c000, c100 = take(base), take(base + sx)
        c010, c110 = take(base + sy), take(base + sy + sx)
        c001, c101 = take(base + sz), take(base + sz + sx)
        c011, c111 = take(base + sz + sy), take(base + sz + sy + sx)
        fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
        # lerp along x, then y, then z
        c00 = c000 + fx * (c100 - c000)
        c10 = c010 + fx * (c110 - c010)
        c01 = c001 + fx * (c101 - c001)
        c11 = c011 + fx * (c111 - c011)
        c0 = c00 + fy * (c10 - c00)
        c1 = c01 + fy * (c11 - c01)
        v = c0 + fz * (c1 - c0)
        if not gradient:
            return v, None
        gz = c1 - c0
        gy = (1 - fz) * (c10 - c00) + fz * (c11 - c01)
        dx00, dx10, dx01, dx11 = c100 - c000, c110 - c010, c101 - c001, c111 - c011
        gx = (1 - fz) * ((1 - fy) * dx00 + fy * dx10) + fz * ((1 - fy) * dx01 + fy * dx11)
        return v, np.stack([gx, gy, gz], axis=-1)

    def gradient_threshold(self) -> float:
        """|grad v| (world units) at or below which the gradient counts as vanishing.

        The service's documented threshold (server/render/plan.py, GRADIENT_EPSILON_REL): 1e-6 of the
        data's magnitude max|v| per largest spacing. A constant volume has every gradient exactly 0.
        """
        return GRADIENT_EPSILON_REL * max(abs(self.vmin), abs(self.vmax)) / float(self.spacing.max())


def light_vectors(scene: Scene, forward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(L, H) of the contract's shading: the headlight L = H = -forward, or with `light`
    L = -normalize(direction), V = -forward, H = normalize(L + V). Where L = -V exactly (a light shining
    straight at the camera) H is undefined; it is taken as L (the two-sided |N.H| = |N.L| = |N.V| there)."""
    v = -np.asarray(forward, dtype=np.float64)
    if scene.light is None:
        return v, v
    d = np.asarray(scene.light.direction, dtype=np.float64)
    light = -d / np.linalg.norm(d)
    h = light + v
    norm = float(np.linalg.norm(h))
    return light, (h / norm if norm > 1e-12 else light)


def shade(color: np.ndarray, grad: np.ndarray, light, shading: Shading, threshold: float,
          shadow: np.ndarray | None = None) -> np.ndarray:
    """Two-sided Blinn-Phong per the contract; `light` is (L, H) (light_vectors) or one vector for both
    (the headlight, L = V = H = -forward); `shadow` the light's transmittance T_L per point (None: 1).

    `min(c (a + d T_L |N.L|) + s T_L |N.H|^p, 1)` with N = -grad/|grad|;
    where |grad| <= threshold: `min(c (a + d T_L), 1)`.
    """
    lvec, hvec = light if isinstance(light, tuple) else (light, light)
    a, d, s, p = (float(shading.ambient), float(shading.diffuse), float(shading.specular),
                  float(shading.shininess))
    norm = np.sqrt(np.sum(grad * grad, axis=-1))
    ok = norm > threshold
    safe = np.where(ok, norm, 1.0)
    cos = np.minimum(np.abs(grad @ lvec) / safe, 1.0)
    cos_h = np.minimum(np.abs(grad @ hvec) / safe, 1.0)
    t_l = np.ones(norm.shape) if shadow is None else np.asarray(shadow, dtype=np.float64)
    lit = color * (a + d * t_l * cos)[..., None] + (s * t_l * cos_h**p)[..., None]
    flat = color * (a + d * t_l)[..., None]
    return np.minimum(np.where(ok[..., None], lit, flat), 1.0)
