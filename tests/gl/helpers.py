"""Analytic-scene helpers for GL tests: volumes, scenes, renders, and exact chord lengths in float64."""

from __future__ import annotations

import itertools

import numpy as np

from server.api.schemas import Scene as SceneBody
from server.config import Settings
from server.core.camera import basis_of, pixel_xy, rays
from server.core.scene import Scene
from server.render.plan import build_plan
from server.volumes.model import Geometry, Volume

_ids = itertools.count()


def volume(data: np.ndarray, spacing=(1, 1, 1), origin=(0, 0, 0), direction=None) -> Volume:
    geometry = Geometry(
        spacing=tuple(float(s) for s in spacing),
        origin=tuple(float(o) for o in origin),
        direction=tuple(tuple(float(v) for v in r) for r in (np.eye(3) if direction is None else direction)),
    )
    return Volume(f"test{next(_ids):012d}", "test", np.ascontiguousarray(data), geometry)


def scene(**kw) -> Scene:
    """A scene validated as a request body is, then converted to the core type the renderer takes."""
    kw.setdefault("width", 32)
    kw.setdefault("height", 32)
    kw.setdefault("format", "npy")
    return SceneBody.model_validate(kw).to_core()


def render(gl, renderer, vol: Volume, sc: Scene, settings: Settings | None = None) -> np.ndarray:
    plan = build_plan(sc, vol, settings or renderer.settings)
    image, _ = gl.call(lambda ctx: renderer.render(vol, plan), timeout=120)
    assert image.shape == (sc.height, sc.width, 4) and image.dtype == np.float32
    assert np.all(np.isfinite(image))
    return image.astype(np.float64)


def pixel_rays(sc: Scene, offset=(0.5, 0.5)):
    """World origins and unit directions of every pixel's ray (H, W, 3), from the contract's formulas."""
    rows, cols = np.meshgrid(np.arange(sc.height), np.arange(sc.width), indexing="ij")
    return rays(basis_of(sc.camera), *pixel_xy(rows, cols, sc.width, sc.height, offset))


def to_index(vol: Volume, origins, dirs):
    """Rays in index space: origin indices and index displacement per WORLD unit."""
    g = vol.geometry
    lin = np.linalg.inv(g.index_to_world_matrix()[:3, :3])
    return g.world_to_index(origins), dirs @ lin.T


def chord(vol: Volume, origins, dirs, grow: float = 0.0):
    """World parameters (t0, t1, hit) of the rays through the box [-grow, n-1+grow] (index units),
    t0 clamped to 0 (the eye may be inside)."""
    o, d = to_index(vol, origins, dirs)
    hi = np.asarray(vol.dims, dtype=np.float64) - 1.0
    t0 = np.zeros(o.shape[:-1])
    t1 = np.full(o.shape[:-1], np.inf)
    inside = np.ones(o.shape[:-1], dtype=bool)
    for a in range(3):
        par = np.abs(d[..., a]) < 1e-12
        inside &= ~par | ((o[..., a] >= -grow) & (o[..., a] <= hi[a] + grow))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (-grow - o[..., a]) / d[..., a]
            tb = (hi[a] + grow - o[..., a]) / d[..., a]
        t0 = np.where(par, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(par, t1, np.minimum(t1, np.maximum(ta, tb)))
    hit = inside & (t1 >= t0)
    return t0, np.where(hit, t1, t0), hit


def envelope(fn, vol, origins, dirs, delta: float = 2e-3):
    """(lo, hi) of fn(t0, t1, hit) over the box shrunk/grown by delta voxels: the float32 ray set-up on
    the GPU places a ray within ~1e-5 voxels of where float64 does, so near the silhouette the right
    answer lies between these bounds; away from it they coincide to ~delta * |d fn / d box|."""
    outs = [fn(*chord(vol, origins, dirs, g)) for g in (-delta, 0.0, delta)]
    return np.minimum.reduce(outs), np.maximum.reduce(outs)


def assert_within(image, lo, hi, tol: float, what: str = ""):
    below = lo - tol - image
    above = image - (hi + tol)
    err = np.maximum(below, above)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= 0, (
        f"{what}: {int((err > 0).sum())} values outside [lo - {tol}, hi + {tol}]; worst at {worst}: "
        f"got {image[worst]}, expected [{lo[worst]}, {hi[worst]}]"
    )
