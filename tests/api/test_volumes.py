"""The volumes resource over HTTP: upload, metadata, queries, delete, persistence."""

from __future__ import annotations

import io

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from server.main import create_app
from tests.conftest import sphere_grid, upload_array


@pytest.mark.parametrize("dtype", ["uint8", "int8", "uint16", "int16", "float32"])
def test_stored_dtypes_round_trip(client, dtype):
    rng = np.random.default_rng(1)
    info = np.iinfo(dtype) if dtype != "float32" else None
    if info is not None:
        arr = rng.integers(info.min, info.max, size=(3, 4, 5), endpoint=True, dtype=dtype)
    else:
        arr = rng.normal(size=(3, 4, 5)).astype(dtype)
    r = upload_array(client, arr, name="x", spacing=[0.5, 2, 3], origin=[1, -2, 3])
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["dims"] == [5, 4, 3]
    assert meta["dtype"] == dtype
    assert meta["spacing"] == [0.5, 2, 3]
    assert meta["origin"] == [1, -2, 3]
    assert meta["direction"] == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    assert meta["range"] == [float(arr.min()), float(arr.max())]
    assert meta["bytes"] == arr.size * arr.dtype.itemsize
    assert client.get(f"/volumes/{meta['id']}").json() == meta
    # nearest-sample probes read the stored values back exactly
    ijk = np.array([[0, 0, 0], [4, 3, 2], [2, 1, 1]])
    world = np.array([1, -2, 3]) + ijk * np.array([0.5, 2, 3])
    got = client.post(f"/volumes/{meta['id']}/probe",
                      json={"points": world.tolist(), "interpolation": "nearest"})
    assert got.json()["values"] == [float(arr[k, j, i]) for i, j, k in ijk]


@pytest.mark.parametrize("dtype", ["float64", "int32", "uint32"])
def test_wide_dtypes_arrive_as_float32(client, dtype):
    arr = np.arange(2 * 3 * 4, dtype=dtype).reshape(2, 3, 4)
    meta = upload_array(client, arr).json()
    assert meta["dtype"] == "float32"
    assert meta["bytes"] == arr.size * 4
    assert meta["range"] == [0.0, 23.0]


@pytest.mark.parametrize("dtype", ["bool", "complex64", "int64", "float16"])
def test_other_dtypes_are_422(client, dtype):
    r = upload_array(client, np.zeros((2, 2, 2), dtype=dtype))
    assert r.status_code == 422
    assert "dtype" in r.json()["detail"]


def test_big_endian_and_fortran_order(client):
    base = np.arange(60, dtype=np.int16).reshape(3, 4, 5)
    for arr in (base.astype(">i2"), np.asfortranarray(base)):
        meta = upload_array(client, arr).json()
        assert meta["dtype"] == "int16"
        pt = {"points": [[4, 3, 2], [1, 2, 0]], "interpolation": "nearest"}
        assert client.post(f"/volumes/{meta['id']}/probe", json=pt).json()["values"] == [59.0, 11.0]


def test_probe_classic_exercise(client):
    meta = upload_array(client, sphere_grid()).json()
    pts = [[-5, 10, 20], [5, 5, 5], [50, 30, 10], [50.5, 60.7, 70.2], [70, 60, 40]]
    for interp in ("linear", "nearest"):
        r = client.post(f"/volumes/{meta['id']}/probe", json={"points": pts, "interpolation": interp})
        assert r.json()["values"] == [None, 0.0, 0.0, 255.0, 255.0]


def test_probe_trilinear_between_samples_and_domain_edges(client):
    arr = np.zeros((2, 2, 2), dtype=np.float32)
    arr[1, 1, 1] = 8.0  # v = 8 i j k on the unit cube
    meta = upload_array(client, arr, spacing=[2, 2, 2], origin=[10, 0, 0]).json()
    pts = [[11, 1, 1], [12, 2, 2], [10, 0, 0], [12.0001, 1, 1], [11, 1.5, 0.5]]
    v = client.post(f"/volumes/{meta['id']}/probe", json={"points": pts}).json()["values"]
    assert v[0] == pytest.approx(1.0)
    assert v[1] == pytest.approx(8.0)  # the far corner is inside: the domain is closed
    assert v[2] == 0.0
    assert v[3] is None  # just beyond the face: outside, never extrapolated
    assert v[4] == pytest.approx(8 * 0.5 * 0.75 * 0.25)
    near = client.post(f"/volumes/{meta['id']}/probe", json={"points": [[11, 1, 1], [10.9, 1.1, 1.1]],
                                                              "interpolation": "nearest"})
    # floor(x + 0.5): index 0.5 rounds up to 1, 0.45 rounds down to 0
    assert near.json()["values"] == [8.0, 0.0]


def test_probe_with_rotated_direction(client):
    # i runs along world -y, j along +x, k along +z
    d = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]
    arr = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    meta = upload_array(client, arr, direction=d, origin=[0, 0, 0]).json()
    # sample (i, j, k) = (3, 2, 1) lies at x = j = 2, y = -i = -3, z = k = 1
    r = client.post(f"/volumes/{meta['id']}/probe", json={"points": [[2, -3, 1], [2, 3, 1]]})
    assert r.json()["values"] == [float(arr[1, 2, 3]), None]


def test_histogram_counts(client):
    arr = np.zeros((4, 4, 4), dtype=np.uint8)
    arr[0] = 100
    arr[1, 0, 0] = 200
    meta = upload_array(client, arr).json()
    h = client.get(f"/volumes/{meta['id']}/histogram", params={"bins": 4}).json()
    assert h["edges"] == [0.0, 50.0, 100.0, 150.0, 200.0]
    assert h["counts"] == [47, 0, 16, 1]
    assert sum(client.get(f"/volumes/{meta['id']}/histogram").json()["counts"]) == 64
    assert client.get(f"/volumes/{meta['id']}/histogram", params={"bins": 0}).status_code == 422


def test_slice_window_level(client):
    arr = np.zeros((3, 4, 5), dtype=np.int16)
    arr[1] = np.arange(5, dtype=np.int16)[None, :] * 100  # along i: 0, 100, ..., 400
    meta = upload_array(client, arr).json()
    r = client.get(f"/volumes/{meta['id']}/slice",
                   params={"axis": "k", "index": 1, "window": 200, "level": 200})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = np.asarray(Image.open(io.BytesIO(r.content)))
    assert img.shape == (4, 5)  # rows along j, columns along i
    # window [100, 300]: 0 and 100 -> black, 200 -> mid grey, 300 and 400 -> white
    assert img[0].tolist() == [0, 0, 128, 255, 255]
    side = client.get(f"/volumes/{meta['id']}/slice", params={"axis": "i", "index": 2})
    assert np.asarray(Image.open(io.BytesIO(side.content))).shape == (3, 4)  # rows k, columns j
    thr = client.get(f"/volumes/{meta['id']}/slice", params={"axis": "k", "index": 1, "threshold": 300})
    rgb = np.asarray(Image.open(io.BytesIO(thr.content)))
    assert rgb.shape == (4, 5, 3) and rgb[0, 4, 0] > rgb[0, 4, 1] and rgb[0, 0, 0] == rgb[0, 0, 1]


@pytest.mark.parametrize(
    "params, field",
    [({"axis": "x"}, "axis"), ({"index": 99}, "index"), ({"window": 0}, "window"), ({"index": -1}, "index")],
)
def test_slice_bad_params(client, params, field):
    meta = upload_array(client, np.zeros((3, 4, 5), np.uint8)).json()
    r = client.get(f"/volumes/{meta['id']}/slice", params=params)
    assert r.status_code == 422 and field in r.json()["detail"]


def test_delete_removes_from_list_and_disk(client, settings):
    meta = upload_array(client, np.ones((2, 2, 2), np.uint8)).json()
    assert (settings.data_dir / "volumes" / meta["id"]).exists()
    assert client.delete(f"/volumes/{meta['id']}").status_code == 204
    assert client.get(f"/volumes/{meta['id']}").status_code == 404
    assert client.get("/volumes").json() == []
    assert not (settings.data_dir / "volumes" / meta["id"]).exists()
    assert client.delete(f"/volumes/{meta['id']}").status_code == 404


def test_volumes_persist_across_restart(settings):
    arr = np.arange(24, dtype=np.uint16).reshape(2, 3, 4)
    with TestClient(create_app(settings)) as c:
        meta = upload_array(c, arr, name="kept", spacing=[1, 2, 3]).json()
    with TestClient(create_app(settings)) as c:
        assert c.get("/volumes").json() == [meta]
        v = c.post(f"/volumes/{meta['id']}/probe", json={"points": [[3, 4, 3]], "interpolation": "nearest"})
        assert v.json()["values"] == [23.0]


def test_list_keeps_upload_order_across_restart(settings):
    with TestClient(create_app(settings)) as c:
        ids = [upload_array(c, np.full((2, 2, 2), n, np.uint8), name=f"v{n}").json()["id"] for n in range(5)]
        assert [v["id"] for v in c.get("/volumes").json()] == ids
    with TestClient(create_app(settings)) as c:
        assert [v["id"] for v in c.get("/volumes").json()] == ids


def test_half_written_volume_is_invisible_after_restart(settings):
    with TestClient(create_app(settings)) as c:
        upload_array(c, np.ones((2, 2, 2), np.uint8))
    # what a crash mid-upload leaves behind: a temp dir and a volume dir without its metadata
    (settings.data_dir / "tmp" / "0123456789abcdef").mkdir(parents=True)
    (settings.data_dir / "volumes" / "fedcba9876543210").mkdir()
    with TestClient(create_app(settings)) as c:
        assert len(c.get("/volumes").json()) == 1
    assert list((settings.data_dir / "tmp").iterdir()) == []


def test_demo_volume_loads_into_empty_store(tmp_path):
    from server.config import Settings

    with TestClient(create_app(Settings(data_dir=tmp_path))) as c:
        (meta,) = c.get("/volumes").json()
        assert meta["dims"] == [181, 217, 181] and meta["dtype"] == "uint8"
        assert meta["origin"] == [-90.0, -125.0, -71.0]


def test_healthz_names_the_renderer(client):
    h = client.get("/healthz").json()
    assert h["status"] == "ok"
    assert h["gl_renderer"] and h["gl_version"]
    assert h["render_queue_size"] == client.app.state.settings.render_queue_size  # clients size their batches


def test_unknown_volume_is_404(client):
    for method, path in [("get", "/volumes/nope"), ("get", "/volumes/nope/histogram"),
                         ("get", "/volumes/nope/slice"), ("delete", "/volumes/nope")]:
        r = getattr(client, method)(path)
        assert r.status_code == 404 and "nope" in r.json()["detail"]
