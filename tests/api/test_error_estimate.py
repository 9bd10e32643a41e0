"""`estimate_error` over HTTP (contract v2): the X-Error-Estimate header, the unchanged image, and the
estimate against the true error (the float64 reference renderer at a fine step)."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.api.schemas import Scene
from server.config import Settings
from server.core.error_estimate import meets_aim
from server.core.reference import render_reference
from server.main import create_app
from server.volumes.model import Geometry
from tests.conftest import upload_array
from tests.gl.test_vs_reference import BG, TF, blob

pytestmark = pytest.mark.gl

SPACING = (1.0, 1.5, 0.8)
CAM = {"position": [60, 50, 40], "target": [9.5, 14.25, 7.6], "up": [0, 0, 1], "fov_deg": 35}
HEADER = re.compile(r"^rmse=([0-9.e+-]+); max=([0-9.e+-]+)$")


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("estimate-api"), demo_volume=False,
                        max_samples_per_ray=400)
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture(scope="module")
def blob_id(client):
    r = upload_array(client, blob(), spacing=list(SPACING))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def body(**kw):
    return {"width": 24, "height": 20, "camera": CAM, "transfer_function": TF, "background": BG,
            "format": "npy", **kw}


def parse(resp) -> tuple[float, float]:
    assert resp.status_code == 200, resp.text
    m = HEADER.match(resp.headers["x-error-estimate"])
    assert m, resp.headers["x-error-estimate"]
    return float(m.group(1)), float(m.group(2))


def test_the_header_comes_only_when_asked_and_the_bytes_do_not_change(client, blob_id):
    for fmt in ("npy", "png"):
        plain = client.post(f"/volumes/{blob_id}/render", json=body(format=fmt))
        asked = client.post(f"/volumes/{blob_id}/render", json=body(format=fmt, estimate_error=True))
        assert plain.status_code == asked.status_code == 200
        assert "x-error-estimate" not in plain.headers
        assert asked.content == plain.content and asked.headers["etag"] == plain.headers["etag"]
        parse(asked)
        assert "estimate;dur=" in asked.headers["server-timing"]


SPIKES = {"color": TF["color"], "opacity": [[230, 0], [240, 0.6], [250, 0], [470, 0], [480, 0.7], [490, 0]],
          "unit_distance": 0.3}


@pytest.mark.parametrize("extra", [
    {"sample_distance": 2.0}, {"sample_distance": 1.0}, {"sample_distance": 0.7, "shading": {}},
    {"sample_distance": 0.35, "shading": {}}, {"mode": "mip", "sample_distance": 1.0},
    {"quality": "interactive"}, {"transfer_function": SPIKES, "sample_distance": 1.0},
    # isosurfaces: silhouette pixels missed at d = 2 (and found at d / 8); at 970 the surface is a lens
    # thinner than a voxel that d = 1 misses as much as d = 2 (a half-step companion would see nothing)
    {"mode": "isosurface", "iso_value": 150.0, "sample_distance": 2.0, "shading": {}},
    {"mode": "isosurface", "iso_value": 150.0, "sample_distance": 0.5, "shading": {}},
    {"mode": "isosurface", "iso_value": 970.0, "sample_distance": 2.0, "shading": {}, "width": 48,
     "height": 40,
     "camera": {**CAM, "fov_deg": 8}},
    {"mode": "isosurface", "iso_value": 970.0, "sample_distance": 1.0, "shading": {}, "width": 48,
     "height": 40,
     "camera": {**CAM, "fov_deg": 8}},
    {"mode": "isosurface", "iso_value": 970.0, "sample_distance": 0.5, "shading": {}, "width": 48,
     "height": 40,
     "camera": {**CAM, "fov_deg": 8}},
])
def test_the_estimate_is_within_a_factor_of_two_of_the_true_error(client, blob_id, extra):
    resp = client.post(f"/volumes/{blob_id}/render", json=body(estimate_error=True, **extra))
    rmse, worst = parse(resp)
    img = np.load(io.BytesIO(resp.content)).astype(np.float64)
    sc = Scene.model_validate(body(**extra)).to_core()
    exact = render_reference(blob(), Geometry(spacing=SPACING), sc, step=0.02)
    err = np.abs(img - exact)
    true_rmse, true_max = float(np.sqrt(np.mean(err**2))), float(err.max())
    # measured: estimate / true 0.62 .. 1.34 (RMSE), 0.96 .. 1.34 (max), except the isosurface at 150 and
    # d = 0.5: 6e-8 / 1.3e-6, float32 rounding both frames share (the contract's "or both below 1e-4")
    assert meets_aim(rmse, true_rmse), (extra, rmse, true_rmse)
    assert meets_aim(worst, true_max), (extra, worst, true_max)


def test_a_step_whose_half_is_over_the_limit_still_gets_an_estimate(client, blob_id):
    # the diagonal is ~36 world units: 0.1 needs 361 samples per ray (limit 400), 0.05 would need 721
    resp = client.post(f"/volumes/{blob_id}/render", json=body(estimate_error=True, sample_distance=0.1))
    rmse, worst = parse(resp)
    assert 0 <= rmse <= worst < 1e-2
