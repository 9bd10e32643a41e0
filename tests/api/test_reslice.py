"""GET /volumes/{id}/reslice: anatomical slices of the RAS world, whatever the stored index order.

The same object (two smooth blobs on a pedestal, defined in world coordinates) is stored axially, coronally,
sagittally, in LPS order and obliquely with anisotropic spacing; every reslice must show the same values at
the same world points and the same patient sides at the image edges.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image

from tests.conftest import upload_array

# The object: world box x in [-20, 20], y in [-16, 16], z in [-12, 12] (different extents, so a swapped
# axis shows), a blob at right-anterior-superior and a weaker one at left-posterior-inferior.
BLOB_A, BLOB_B = np.array([10.0, 6.0, 4.0]), np.array([-8.0, -5.0, -3.0])
SIGMA = 5.0


def field(p: np.ndarray) -> np.ndarray:
    """Values in [0.2, 1.1) at world points p (..., 3): a pedestal of 0.2, so inside is never black."""
    a = np.exp(-np.sum((p - BLOB_A) ** 2, axis=-1) / (2 * SIGMA**2))
    b = np.exp(-np.sum((p - BLOB_B) ** 2, axis=-1) / (2 * SIGMA**2))
    return 0.2 + 0.6 * a + 0.3 * b


def stored(dims, spacing, origin, direction) -> dict:
    """The object sampled on a grid: the .npy array (nz, ny, nx) and its geometry fields."""
    nx, ny, nz = dims
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    ijk = np.stack([i, j, k], axis=-1).astype(np.float64) * np.asarray(spacing)
    world = np.asarray(origin) + ijk @ np.asarray(direction, dtype=np.float64).T
    return {"arr": field(world).astype(np.float32), "spacing": list(spacing), "origin": list(origin),
            "direction": [list(map(float, r)) for r in direction]}  # fmt: skip


def rotation(deg_z: float, deg_x: float) -> np.ndarray:
    cz, sz = np.cos(np.radians(deg_z)), np.sin(np.radians(deg_z))
    cx, sx = np.cos(np.radians(deg_x)), np.sin(np.radians(deg_x))
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ rx


def _oblique() -> dict:
    spacing, dims = np.array([0.8, 1.1, 1.5]), np.array([64, 48, 30])
    d = rotation(30, 20)
    origin = -d @ (spacing * (dims - 1) / 2)  # the grid's centre at the world origin
    return stored(dims.tolist(), spacing.tolist(), origin.tolist(), d.tolist())


STORAGES = {
    # i -> +x, j -> +y, k -> +z
    "axial": lambda: stored([41, 33, 25], [1, 1, 1], [-20, -16, -12], np.eye(3)),
    # i -> +x, j -> -z (rows from the top of the head down), k -> +y
    "coronal": lambda: stored([41, 25, 33], [1, 1, 1], [-20, -16, 12], [[1, 0, 0], [0, 0, 1], [0, -1, 0]]),
    # i -> +y, j -> -z, k -> +x
    "sagittal": lambda: stored([33, 25, 41], [1, 1, 1], [-20, -16, 12], [[0, 0, 1], [1, 0, 0], [0, -1, 0]]),
    # LPS order, as DICOM writes it: i -> -x (towards the patient's left), j -> -y (posterior), k -> +z
    "lps": lambda: stored([41, 33, 25], [1, 1, 1], [20, 16, -12], np.diag([-1.0, -1.0, 1.0])),
    "oblique": _oblique,
}
ALIGNED = ("axial", "coronal", "sagittal", "lps")
PLANE_POSITIONS = {"axial": 4.0, "coronal": 6.0, "sagittal": 10.0}  # through blob A


@pytest.fixture
def volumes(client) -> dict[str, str]:
    ids = {}
    for name, make in STORAGES.items():
        s = make()
        r = upload_array(client, s["arr"], name=name, spacing=s["spacing"], origin=s["origin"],
                         direction=s["direction"])  # fmt: skip
        assert r.status_code == 201, r.text
        ids[name] = r.json()["id"]
    return ids


def reslice(client, volume_id: str, **params):
    r = client.get(f"/volumes/{volume_id}/reslice", params={"window": 1.0, "level": 0.5, **params})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    img = np.asarray(Image.open(io.BytesIO(r.content)), dtype=np.float64)
    return img, r.headers


def pixel_points(headers, shape) -> np.ndarray:
    """World points of the pixel centres, from the headers (corner + col * column + row * row)."""
    corner = np.asarray(json.loads(headers["x-slice-corner"]))
    axes = json.loads(headers["x-slice-axes"])
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    return corner + cols[..., None] * np.asarray(axes["column"]) + rows[..., None] * np.asarray(axes["row"])


@pytest.mark.parametrize("convention", ["radiological", "neurological"])
@pytest.mark.parametrize("plane", ["axial", "coronal", "sagittal"])
def test_every_storage_gives_the_same_reslice(client, volumes, plane, convention):
    params = {"plane": plane, "position": PLANE_POSITIONS[plane], "convention": convention}
    ref, ref_headers = reslice(client, volumes["axial"], **params)
    # the reference itself is the object: values at its pixel centres, quantised as the PNG is
    expected = np.round(np.clip(field(pixel_points(ref_headers, ref.shape)), 0, 1) * 255)
    assert np.max(np.abs(ref - expected)) <= 1
    for name in ALIGNED[1:]:
        img, headers = reslice(client, volumes[name], **params)
        assert img.shape == ref.shape, name  # the same bounding box: the same grid
        assert headers["x-orientation"] == ref_headers["x-orientation"], name
        assert headers["x-pixel-size"] == ref_headers["x-pixel-size"], name
        assert np.allclose(pixel_points(headers, img.shape), pixel_points(ref_headers, ref.shape)), name
        assert np.max(np.abs(img - ref)) <= 1, name
    # oblique, anisotropic: another grid (its bounding box), the same values wherever it is inside
    img, headers = reslice(client, volumes["oblique"], **params)
    assert headers["x-orientation"] == ref_headers["x-orientation"]
    inside = img > 0
    assert inside.mean() > 0.3
    want = np.clip(field(pixel_points(headers, img.shape)), 0, 1) * 255
    err = np.abs(img - want)[inside]
    assert err.max() <= 8 and err.mean() <= 1.5  # trilinear on 0.8-1.5 mm steps of a sigma-5 mm blob


@pytest.mark.parametrize(
    ("plane", "convention", "letters"),
    [
        ("axial", "radiological", {"left": "R", "right": "L", "top": "A", "bottom": "P"}),
        ("axial", "neurological", {"left": "L", "right": "R", "top": "A", "bottom": "P"}),
        ("coronal", "radiological", {"left": "R", "right": "L", "top": "S", "bottom": "I"}),
        ("coronal", "neurological", {"left": "L", "right": "R", "top": "S", "bottom": "I"}),
        ("sagittal", "radiological", {"left": "A", "right": "P", "top": "S", "bottom": "I"}),
        ("sagittal", "neurological", {"left": "A", "right": "P", "top": "S", "bottom": "I"}),
    ],
)
def test_display_orientation(client, volumes, plane, convention, letters):
    """Blob A lies at right-anterior-superior: it must show on the side the letters say, in every storage."""
    for name in STORAGES:
        img, headers = reslice(client, volumes[name], plane=plane, position=PLANE_POSITIONS[plane],
                               convention=convention)  # fmt: skip
        assert json.loads(headers["x-orientation"]) == letters
        row, col = np.unravel_index(np.argmax(img), img.shape)
        # blob A is the brightest point: + on each world axis it sits on
        a_sides = {"R", "A", "S"}
        on_left = col < img.shape[1] / 2
        on_top = row < img.shape[0] / 2
        assert (letters["left"] in a_sides) == on_left, (name, col, img.shape)
        assert (letters["top"] in a_sides) == on_top, (name, row, img.shape)


def test_grid_and_corner_closed_form(client):
    # box: x [10, 18], y [20, 23], z [30, 36]
    meta = upload_array(client, np.arange(60, dtype=np.float32).reshape(3, 4, 5), spacing=[2, 1, 3],
                        origin=[10, 20, 30]).json()  # fmt: skip
    vid = meta["id"]
    r = client.get(f"/volumes/{vid}/reslice", params={"plane": "axial", "pixel_size": 1.5})
    assert r.status_code == 200
    img = Image.open(io.BytesIO(r.content))
    # floor(8 / 1.5 + 1e-6) + 1 = 6 columns, floor(3 / 1.5 + 1e-6) + 1 = 3 rows
    assert img.size == (6, 3)
    assert float(r.headers["x-pixel-size"]) == 1.5
    # radiological: left = +x, top = +y: the top-left centre is the largest x and y of the lattice lo + n ps
    assert json.loads(r.headers["x-slice-corner"]) == pytest.approx([10 + 5 * 1.5, 20 + 2 * 1.5, 33.0])
    assert json.loads(r.headers["x-slice-axes"]) == {"column": [-1.5, 0, 0], "row": [0, -1.5, 0]}
    r = client.get(f"/volumes/{vid}/reslice", params={"plane": "axial", "pixel_size": 1.5,
                                                      "convention": "neurological"})  # fmt: skip
    assert json.loads(r.headers["x-slice-corner"]) == pytest.approx([10.0, 23.0, 33.0])
    # default pixel size: the smallest spacing (1): 9 x 7 sagittal (y across, z down) at x = 14
    r = client.get(f"/volumes/{vid}/reslice", params={"plane": "sagittal"})
    assert Image.open(io.BytesIO(r.content)).size == (4, 7)
    assert float(r.headers["x-pixel-size"]) == 1.0
    assert json.loads(r.headers["x-slice-corner"]) == pytest.approx([14.0, 23.0, 36.0])
    # coronal at y = 21 through the middle of the volume: exact trilinear of v = i + 5 j + 20 k
    r = client.get(f"/volumes/{vid}/reslice", params={"plane": "coronal", "position": 21, "pixel_size": 2,
                                                      "interpolation": "nearest", "window": 60, "level": 30})
    img = np.asarray(Image.open(io.BytesIO(r.content)))
    assert img.shape == (4, 5)  # z: floor(6 / 2) + 1 rows, x: floor(8 / 2) + 1 columns
    # row 0 = z 36 (k = 2), column 0 = x 18 (i = 4); y 21 -> j 1
    i = (18 - 2 * np.arange(5) - 10) / 2
    k = np.round((36 - 2 * np.arange(4) - 30) / 3)
    want = i[None, :] + 5 * 1 + 20 * k[:, None]
    assert np.array_equal(img, np.round(np.clip(want / 60, 0, 1) * 255).astype(np.uint8))


def test_outside_the_domain_is_black_and_never_tinted(client):
    s = _oblique()
    vid = upload_array(client, s["arr"], spacing=s["spacing"], origin=s["origin"],
                       direction=s["direction"]).json()["id"]
    r = client.get(f"/volumes/{vid}/reslice", params={"plane": "axial", "threshold": 0.0})
    img = np.asarray(Image.open(io.BytesIO(r.content)))
    assert img.ndim == 3
    black = np.all(img == 0, axis=-1)
    tinted = (img[..., 0] > img[..., 1])
    assert black.any() and tinted.any()
    assert np.all(black | tinted)  # every sample is >= 0: inside is tinted, outside black


@pytest.mark.parametrize(
    ("params", "field_name"),
    [
        ({}, "plane"),
        ({"plane": "transverse"}, "plane"),
        ({"plane": "axial", "position": 100}, "position"),
        ({"plane": "sagittal", "position": -0.01}, "position"),
        ({"plane": "axial", "pixel_size": 0}, "pixel_size"),
        ({"plane": "axial", "pixel_size": -1}, "pixel_size"),
        ({"plane": "axial", "pixel_size": 1e-5}, "pixel_size"),
        ({"plane": "axial", "convention": "left"}, "convention"),
        ({"plane": "axial", "interpolation": "cubic"}, "interpolation"),
        ({"plane": "axial", "window": 0}, "window"),
    ],
)
def test_bad_params_are_422(client, params, field_name):
    vid = upload_array(client, np.zeros((3, 4, 5), dtype=np.uint8)).json()["id"]
    r = client.get(f"/volumes/{vid}/reslice", params=params)
    assert r.status_code == 422, r.text
    assert field_name in r.json()["detail"]


def test_unknown_volume_is_404(client):
    assert client.get("/volumes/0123456789abcdef/reslice", params={"plane": "axial"}).status_code == 404
