"""Per-brick adaptive steps (server/core/adaptive.py, the plan's `error_target`): the statistics bound what
they claim to bound, the level grid keeps its promises, and a distance the client gives is never changed."""

from __future__ import annotations

import numpy as np
import pytest

from server.config import Settings
from server.core import adaptive
from server.core.camera import Camera
from server.core.scene import Scene, TransferFunction
from server.render.bricks import BRICK, brick_dims, brick_ranges
from server.render.plan import build_plan, default_sample_distance
from server.volumes.model import Geometry, Volume

RNG = np.random.default_rng(7)


def trilinear(data: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The trilinear reconstruction of data (nz, ny, nx) at index points p (..., 3) = (x, y, z)."""
    i0 = np.clip(np.floor(p).astype(int), 0, np.array(data.shape[::-1]) - 2)
    f = p - i0
    out = 0.0
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                w = ((f[..., 0] if dx else 1 - f[..., 0]) * (f[..., 1] if dy else 1 - f[..., 1])
                     * (f[..., 2] if dz else 1 - f[..., 2]))
                out = out + w * data[i0[..., 2] + dz, i0[..., 1] + dy, i0[..., 0] + dx]
    return out


def test_the_bricks_are_the_skipping_grid_and_their_ranges_agree():
    data = RNG.normal(size=(19, 26, 33)).astype(np.float32)
    stats = adaptive.brick_stats(data, (1.0, 1.0, 1.0))
    lo, hi = brick_ranges(data)
    assert adaptive.BRICK == BRICK
    assert stats.lo.shape[::-1] == brick_dims(data.shape[::-1])
    np.testing.assert_array_equal(stats.lo, lo)
    np.testing.assert_array_equal(stats.hi, hi)


def test_the_gradient_bounds_the_reconstruction_along_any_ray_in_the_brick():
    spacing = (0.8, 1.0, 1.7)
    data = (RNG.normal(size=(17, 17, 17)) * 30 + np.arange(17)[None, None, :] * 5).astype(np.float32)
    stats = adaptive.brick_stats(data, spacing)
    s = np.asarray(spacing)
    checked = 0
    for b in np.ndindex(*stats.lo.shape):
        bz, by, bx = b
        lo = np.array([bx, by, bz]) * BRICK
        for _ in range(40):
            start = lo + RNG.uniform(0.05, BRICK - 0.05, 3)
            d_world = RNG.normal(size=3)
            d_world /= np.linalg.norm(d_world)
            h = 1e-4
            pts = start[None, :] + np.array([-h, h])[:, None] * (d_world / s)[None, :]  # world parameter
            if np.any(np.floor(pts[0]) != np.floor(pts[1])):  # stay inside one cell
                continue
            v = trilinear(data.astype(np.float64), pts)
            assert abs(v[1] - v[0]) / (2 * h) <= stats.gradient[b] * (1 + 1e-4) + 1e-6
            assert stats.lo[b] <= v.min() and v.max() <= stats.hi[b]
            checked += 1
    assert checked > 200


def test_levels_are_eroded_and_invisible_bricks_take_the_largest():
    c2 = np.zeros((5, 6, 7))
    c2[2, 3, 4] = 1.0  # one hard brick
    model = adaptive.ErrorModel(c2, np.zeros_like(c2), "trapezoid")
    exps = adaptive.step_exponents(model, 1.0, budget=1e-2, j_lo=-3, j_hi=4)
    # the hard brick needs h^2 <= 1e-2: h = 2^-4 is not on the ladder, so it takes the finest (-3)
    assert exps[2, 3, 4] == -3
    assert np.all(exps[1:4, 2:5, 3:6] == -3)  # and so do its 26 neighbours
    far = np.ones_like(exps, dtype=bool)
    far[1:4, 2:5, 3:6] = False
    assert np.all(exps[far] == 4)  # error 0 elsewhere: the largest step


def test_a_smaller_target_never_takes_a_larger_step():
    model = adaptive.ErrorModel(RNG.uniform(0, 1, (6, 6, 6)), RNG.uniform(0, 0.1, (6, 6, 6)), "shaded")
    prev = None
    for budget in (1.0, 0.3, 0.1, 0.03, 0.01):
        exps = adaptive.step_exponents(model, 0.5, budget, -3, 4)
        if prev is not None:
            assert np.all(exps <= prev)
        prev = exps
        h = 0.5 * 2.0 ** exps.astype(float)
        un = adaptive.step_exponents(model, 0.5, budget, -3, 4)  # deterministic
        np.testing.assert_array_equal(un, exps)
        ok = (model.c2 * h * h + model.c1 * h <= budget) | (exps == -3)
        assert ok.all()


def _volume(n=40) -> Volume:
    k, j, i = (np.mgrid[0:n, 0:n, 0:n] - (n - 1) / 2) / (n / 2)
    data = (1000 * np.exp(-4 * (i**2 + j**2 + k**2))).astype(np.int16)
    return Volume("adaptive-test", "t", data, Geometry(spacing=(1.0, 1.0, 1.5)))


def _scene(**kw) -> Scene:
    return Scene(camera=Camera((20.0, -90.0, 30.0), (20.0, 20.0, 30.0), (0.0, 0.0, 1.0)),
                 transfer_function=TransferFunction(((0, 1, 0.8, 0.6), (1000, 1, 1, 1)),
                                                    ((0, 0), (200, 0), (600, 0.2), (1000, 0.6))),
                 width=16, height=16, **kw)


@pytest.mark.parametrize("mode", ["composite", "mip", "isosurface", "average"])
def test_a_distance_the_client_gives_is_never_changed(mode):
    vol, settings = _volume(), Settings(demo_volume=False)
    extra = {"iso_value": 500.0} if mode == "isosurface" else {}
    for kw in ({}, {"quality": "interactive"}, {"shading": None}):
        plan = build_plan(_scene(mode=mode, sample_distance=0.37, error_target=1e-3, **extra, **kw), vol,
                          settings)
        assert plan.sample_distance == plan.sample_distance_max == 0.37
        assert plan.step_levels is None


def test_error_target_chooses_per_brick_steps_on_a_nested_ladder():
    vol, settings = _volume(), Settings(demo_volume=False)
    d = default_sample_distance(vol, settings.max_samples_per_ray)
    fixed = build_plan(_scene(), vol, settings)
    assert fixed.step_levels is None and fixed.sample_distance == fixed.sample_distance_max == d
    loose = build_plan(_scene(error_target=3e-2), vol, settings)
    tight = build_plan(_scene(error_target=1e-4), vol, settings)
    for plan in (loose, tight):
        assert plan.step_levels.shape[::-1] == brick_dims(vol.dims)
        assert plan.step_levels.dtype == np.uint8
        ratio = plan.sample_distance / d  # a power of two of the default step
        assert ratio == 2.0 ** round(np.log2(ratio)) and ratio >= 2.0**adaptive.FINEST
        assert plan.sample_distance_max == plan.sample_distance * 2.0 ** int(plan.step_levels.max())
        assert plan.sample_distance_max <= BRICK * min(vol.geometry.spacing) * (1 + 1e-12)
    assert tight.sample_distance <= loose.sample_distance
    assert np.all(tight.sample_distance * 2.0 ** tight.step_levels.astype(float)
                  <= loose.sample_distance * 2.0 ** loose.step_levels.astype(float))
    # modes the model does not cover keep the fixed default step
    iso = build_plan(_scene(mode="isosurface", iso_value=500.0, error_target=1e-3), vol, settings)
    assert iso.step_levels is None and iso.sample_distance == d


def test_reduced_resolution_with_a_target_is_refined():
    vol, settings = _volume(), Settings(demo_volume=False)
    assert build_plan(_scene(quality="interactive"), vol, settings).refine_threshold is None  # v1: upscaled
    assert build_plan(_scene(error_target=1e-3), vol, settings).refine_threshold is None  # every ray cast
    inter = build_plan(_scene(quality="interactive", error_target=1e-3), vol, settings)
    assert inter.output_size == (16, 16) and (inter.width, inter.height) == (8, 8)
    assert inter.refine_threshold == pytest.approx(1e-3)
    given = build_plan(_scene(quality="interactive", error_target=1e-3, sample_distance=0.5), vol, settings)
    assert given.refine_threshold is None and given.sample_distance == 0.5  # the client chose the sampling


def test_error_target_is_range_checked():
    with pytest.raises(ValueError, match="error_target"):
        _scene(error_target=5e-5)
    with pytest.raises(ValueError, match="error_target"):
        _scene(error_target=0.6)
