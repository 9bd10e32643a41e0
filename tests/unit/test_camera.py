"""The contract's camera formulas (pixel rays, row 0 at the top, degenerate cameras, sub-pixel pattern)."""

import math

import numpy as np
import pytest

from server.core.camera import camera_basis, image_rays, pixel_xy, subpixel_offsets


def test_basis_is_right_handed_and_orthonormal():
    cam = camera_basis([0, -10, 0], [0, 0, 0], [0, 0, 1])
    np.testing.assert_allclose(cam.forward, [0, 1, 0])
    np.testing.assert_allclose(cam.right, np.cross([0, 1, 0], [0, 0, 1]))  # forward x up = +x
    np.testing.assert_allclose(cam.up, [0, 0, 1])


def test_up_is_orthogonalised():
    cam = camera_basis([0, 0, 0], [0, 0, -5], [0, 1, 1])
    np.testing.assert_allclose(cam.up, [0, 1, 0], atol=1e-15)


@pytest.mark.parametrize(
    "pos, tgt, up",
    [([1, 2, 3], [1, 2, 3], [0, 0, 1]), ([0, 0, 0], [0, 0, 1], [0, 0, 2]), ([0, 0, 0], [1, 0, 0], [0, 0, 0])],
)
def test_degenerate_cameras_are_refused(pos, tgt, up):
    with pytest.raises(ValueError, match="camera"):
        camera_basis(pos, tgt, up)


@pytest.mark.parametrize("scale", [1e-300, 1e300])
def test_tiny_and_huge_vectors_give_the_same_basis(scale):
    # the norm of (0, 0, 1e-300) underflows to 0: a valid camera must not divide by it (the fuzz test found
    # a 500 from exactly this up vector)
    want = camera_basis([2, 40, 3], [3.5, 6, 2], [0, 0, 1])
    got = camera_basis([2, 40, 3], [3.5, 6, 2], [0, 0, scale])
    for a, b in ((got.forward, want.forward), (got.right, want.right), (got.up, want.up)):
        np.testing.assert_allclose(a, b, atol=1e-15)
    near = camera_basis([0, 0, 0], [0, 1e-300, 0], [0, 0, 1])
    np.testing.assert_allclose(near.forward, [0, 1, 0])


def test_pixel_coordinates_row0_top_col0_left():
    x, y = pixel_xy(np.array([0, 3]), np.array([0, 7]), width=8, height=4)
    # x = (2(col+0.5)/W - 1) W/H, y = 1 - 2(row+0.5)/H
    np.testing.assert_allclose(x, [(2 * 0.5 / 8 - 1) * 2, (2 * 7.5 / 8 - 1) * 2])
    np.testing.assert_allclose(y, [1 - 2 * 0.5 / 4, 1 - 2 * 3.5 / 4])


def test_perspective_corner_ray_direction():
    cam = camera_basis([0, 0, 10], [0, 0, 0], [0, 1, 0], fov_deg=90.0)
    o, d = image_rays(cam, 2, 2)
    np.testing.assert_allclose(o[0, 0], [0, 0, 10])
    # top-left pixel: x = -0.5, y = +0.5; right = forward x up = (0,0,-1)x(0,1,0) = (1,0,0)
    want = np.array([-0.5 * math.tan(math.pi / 4), 0.5, -1.0])
    np.testing.assert_allclose(d[0, 0], want / np.linalg.norm(want), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)


def test_orthographic_origins_spread_over_ortho_height():
    cam = camera_basis([0, 0, 10], [0, 0, 0], [0, 1, 0], projection="orthographic", ortho_height=4.0)
    o, d = image_rays(cam, 4, 2)
    np.testing.assert_allclose(d, np.broadcast_to([0, 0, -1], d.shape))
    # row 0 (top) has y = +0.5 -> world y = +1; col 0 has x = -1.5 -> world x = -3
    np.testing.assert_allclose(o[0, 0], [-3.0, 1.0, 10.0])
    np.testing.assert_allclose(o[1, 3], [3.0, -1.0, 10.0])


def test_orthographic_needs_height():
    with pytest.raises(ValueError, match="ortho_height"):
        camera_basis([0, 0, 1], [0, 0, 0], [0, 1, 0], projection="orthographic")


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 8, 13, 16, 64])
def test_subpixel_pattern_is_stratified_and_deterministic(n):
    p = subpixel_offsets(n)
    assert p.shape == (n, 2)
    assert np.all((p > 0) & (p < 1))
    # n-rooks: one sample in each of the n columns and n rows
    assert sorted(np.floor(p[:, 0] * n).astype(int)) == list(range(n))
    assert sorted(np.floor(p[:, 1] * n).astype(int)) == list(range(n))
    np.testing.assert_array_equal(p, subpixel_offsets(n))
    if n == 1:
        np.testing.assert_array_equal(p, [[0.5, 0.5]])
    else:  # the mean is the pixel centre (no bias to one side)
        np.testing.assert_allclose(p.mean(axis=0), [0.5, 0.5])


@pytest.mark.parametrize("seed", range(6))
def test_covered_pixels_bounds_the_pixels_that_hit_the_volume(seed):
    """plan.covered_pixels (the frame limit's pixel count) never undercounts the rays that meet the box."""
    from server.api.schemas import Scene
    from server.render.plan import covered_pixels
    from server.volumes.model import Geometry, Volume

    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    geom = Geometry(
        spacing=tuple(rng.uniform(0.5, 2, 3)),
        origin=tuple(rng.uniform(-5, 5, 3)),
        direction=tuple(map(tuple, q)),
    )
    vol = Volume("v", "v", np.zeros((6, 7, 8), np.uint8), geom)
    lo, hi = vol.world_bounds()
    c = (lo + hi) / 2
    pos = c + rng.normal(size=3) * 30
    cam = {
        "position": pos.tolist(),
        "target": (c + rng.normal(size=3)).tolist(),
        "up": [0, 0, 1],
        "fov_deg": float(rng.uniform(10, 60)),
    }
    if seed % 2:
        cam.update(projection="orthographic", ortho_height=float(rng.uniform(5, 40)))
    sc = Scene.model_validate(
        {
            "width": 40,
            "height": 30,
            "camera": cam,
            "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 1]]},
        }
    ).to_core()
    o, d = image_rays(
        camera_basis(
            **{k: cam.get(k) for k in ("position", "target", "up")},
            projection=cam.get("projection", "perspective"),
            fov_deg=cam["fov_deg"],
            ortho_height=cam.get("ortho_height"),
        ),
        40,
        30,
    )
    oi = geom.world_to_index(o)
    di = d @ np.linalg.inv(geom.index_to_world_matrix()[:3, :3]).T
    n = np.array(vol.dims) - 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = -oi / di, (n - oi) / di
    t0 = np.maximum(np.nanmax(np.minimum(ta, tb), -1), 0)
    t1 = np.nanmin(np.maximum(ta, tb), -1)
    hits = int(np.sum(t1 >= t0))
    covered = covered_pixels(sc, vol)
    assert 0 < hits <= covered <= 40 * 30


@pytest.mark.parametrize("seed", range(8))
def test_pixel_rect_holds_every_pixel_whose_rays_meet_the_box(seed):
    """camera.pixel_rect (the pixels the fragment path draws; the rest stay the background): no ray, at any
    offset inside its pixel, from a pixel outside it meets the box, and the rectangle is not the whole frame
    when the box is small in it."""
    from server.core.camera import pixel_rect
    from server.volumes.model import box_corners

    rng = np.random.default_rng(seed)
    lo = rng.uniform(-5, 0, 3)
    hi = lo + rng.uniform(1, 6, 3)
    c = (lo + hi) / 2
    pos = c + rng.normal(size=3) * rng.uniform(8, 40)
    ortho = seed % 2 == 1
    cam = camera_basis(pos, c + rng.normal(size=3), [0, 0, 1], "orthographic" if ortho else "perspective",
                       fov_deg=float(rng.uniform(10, 60)), ortho_height=float(rng.uniform(10, 40)))
    w, h = 37, 29
    rect = pixel_rect(cam, box_corners(lo, hi), w, h)
    assert rect is not None
    col0, row0, col1, row1 = rect
    inside = np.zeros((h, w), bool)
    inside[row0:row1, col0:col1] = True
    for offset in [(0.0, 0.0), (0.999, 0.999), (0.5, 0.5), *rng.uniform(0, 1, (5, 2))]:
        o, d = image_rays(cam, w, h, tuple(offset))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - o) / d, (hi - o) / d
        t0 = np.maximum(np.nanmax(np.minimum(ta, tb), -1), 0)
        t1 = np.nanmin(np.maximum(ta, tb), -1)
        hits = t1 >= t0
        assert hits.any() and not np.any(hits & ~inside), f"a ray at {offset} outside the rectangle hits"
    assert inside.sum() < w * h


def test_pixel_rect_is_every_pixel_when_the_eye_is_inside_or_beside_the_box():
    from server.core.camera import pixel_rect
    from server.volumes.model import box_corners

    cam = camera_basis([0.5, 0.5, 0.5], [3, 2, 1], [0, 0, 1])
    assert pixel_rect(cam, box_corners((0, 0, 0), (1, 1, 1)), 16, 16) is None
    beside = camera_basis([-1, 0.5, 0.5], [-1, 5, 0.5], [0, 0, 1])  # the box half behind the eye plane
    assert pixel_rect(beside, box_corners((0, 0, 0), (1, 1, 1)), 16, 16) is None
