"""Every bad upload is a 4xx whose message says what to fix; nothing is stored on failure."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.config import Settings
from server.main import create_app
from tests.conftest import npy_bytes, upload_array


@pytest.mark.parametrize(
    "arr, fields, words",
    [
        (np.zeros((4, 4), np.uint8), {}, ["3-D"]),
        (np.zeros((2, 2, 2, 2, 2), np.uint8), {}, ["3-D", "4-D"]),
        (np.zeros((3, 1, 4, 4), np.uint8), {}, ["at least 2 samples", "[4, 4, 1]"]),
        (np.zeros((1, 4, 4), np.uint8), {}, ["at least 2 samples", "[4, 4, 1]"]),
        (np.zeros((4, 4, 1), np.uint8), {}, ["at least 2 samples"]),
        (np.zeros((2, 2, 2), np.uint8), {"spacing": [1, 0, 1]}, ["spacing", "> 0"]),
        (np.zeros((2, 2, 2), np.uint8), {"spacing": [1, -1, 1]}, ["spacing"]),
        (np.zeros((2, 2, 2), np.uint8), {"spacing": [1, 1]}, ["spacing", "[3]"]),
        (np.zeros((2, 2, 2), np.uint8), {"origin": [0, 0]}, ["origin"]),
        (np.zeros((2, 2, 2), np.uint8), {"direction": [[1, 0, 0], [0, 1, 0], [0, 0.1, 1]]},
         ["orthonormal", "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.1, 1.0]]"]),
        (np.zeros((2, 2, 2), np.uint8), {"direction": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}, ["orthonormal"]),
        (np.zeros((2, 2, 2), np.uint8), {"direction": [1, 0, 0]}, ["direction", "[3, 3]"]),
    ],
)
def test_bad_array_or_geometry_is_422(client, arr, fields, words):
    r = upload_array(client, arr, **fields)
    assert r.status_code == 422, r.text
    for w in words:
        assert w in r.json()["detail"]
    assert client.get("/volumes").json() == []


def test_non_finite_samples_are_counted(client):
    arr = np.zeros((2, 3, 4), np.float32)
    arr[0, 0, 0] = np.nan
    arr[1, 2, 3] = np.inf
    arr[1, 1, 1] = -np.inf
    r = upload_array(client, arr)
    assert r.status_code == 422 and "3 non-finite" in r.json()["detail"]


def test_non_finite_spacing(client):
    r = client.post("/volumes", files={"file": ("v.npy", npy_bytes(np.zeros((2, 2, 2), np.uint8)))},
                    data={"spacing": "[1, Infinity, 1]"})
    assert r.status_code == 422 and "spacing" in r.json()["detail"]


def test_spacing_that_is_not_json(client):
    r = client.post("/volumes", files={"file": ("v.npy", npy_bytes(np.zeros((2, 2, 2), np.uint8)))},
                    data={"spacing": "1mm"})
    assert r.status_code == 422 and "spacing must be JSON" in r.json()["detail"]


def test_unknown_extension_names_the_supported_ones(client):
    r = client.post("/volumes", files={"file": ("scan.xyz", b"1234")})
    assert r.status_code == 415
    assert ".xyz" in r.json()["detail"] and ".npy" in r.json()["detail"]


def test_missing_file_field(client):
    r = client.post("/volumes", data={"name": "x"})
    assert r.status_code == 422 and "file" in r.json()["detail"]


@pytest.mark.parametrize("payload",
                         [b"", b"\x93NUMPY\x01\x00garbage", npy_bytes(np.zeros((8, 8, 8), np.uint8))[:200]])
def test_damaged_npy_is_400(client, payload):
    r = client.post("/volumes", files={"file": ("v.npy", payload)})
    assert r.status_code == 400, r.text
    assert ".npy" in r.json()["detail"]


def test_object_npy_is_refused(client):
    import io

    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    r = client.post("/volumes", files={"file": ("v.npy", buf.getvalue())})
    assert r.status_code == 400 and "objects" in r.json()["detail"]


def test_volume_size_limit_is_413(tmp_path):
    s = Settings(data_dir=tmp_path, demo_volume=False, max_volume_bytes=1000)
    with TestClient(create_app(s)) as c:
        assert upload_array(c, np.zeros((10, 10, 10), np.uint8)).status_code == 201
        r = upload_array(c, np.zeros((10, 10, 11), np.uint8))
        assert r.status_code == 413 and "1000 bytes" in r.json()["detail"]
        # float64 is stored as float32: the limit applies to what is stored
        assert upload_array(c, np.zeros((5, 5, 10), np.float64)).status_code == 201
        assert len(c.get("/volumes").json()) == 2


def test_upload_size_limit_is_413(tmp_path):
    s = Settings(data_dir=tmp_path, demo_volume=False, max_upload_bytes=500)
    with TestClient(create_app(s)) as c:
        r = upload_array(c, np.zeros((10, 10, 10), np.uint8))
        assert r.status_code == 413
        assert c.get("/volumes").json() == []
    assert [p.name for p in (tmp_path / "tmp").iterdir()] == []


def test_probe_validation(client):
    meta = upload_array(client, np.zeros((2, 2, 2), np.uint8)).json()
    url = f"/volumes/{meta['id']}/probe"
    for body, field in [({"points": [[0, 0]]}, "points[0]"), ({"points": [[0, 0, "a"]]}, "points[0][2]"),
                        ({"points": [[0, 0, 0]], "interpolation": "cubic"}, "interpolation"), ({}, "points")]:
        r = client.post(url, json=body)
        assert r.status_code == 422 and field in r.json()["detail"], r.text
    r = client.post(url, content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and "JSON" in r.json()["detail"]
