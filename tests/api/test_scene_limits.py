"""Every limit the contract puts on a Scene is a 422 whose message names the field (and the range)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.config import Settings
from server.main import create_app
from tests.conftest import upload_array

BASE = {
    "width": 8, "height": 8,
    "camera": {"position": [1.5, 20, 1.5], "target": [1.5, 1.5, 1.5], "up": [0, 0, 1]},
    "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.5]]},
}


def with_change(path: str, value):
    body = copy.deepcopy(BASE)
    *parents, leaf = path.split(".")
    target = body
    for p in parents:
        target = target.setdefault(p, {})
    if value is DELETE:
        target.pop(leaf)
    else:
        target[leaf] = value
    return body


DELETE = object()
CASES = [
    ("width", 0, ["width", "greater than or equal to 1"]),
    ("width", 4097, ["width", "less than or equal to 4096"]),
    ("width", 1.5, ["width", "integer"]),
    ("height", 0, ["height"]),
    ("height", 5000, ["height"]),
    ("camera", DELETE, ["camera", "required"]),
    ("transfer_function", DELETE, ["transfer_function", "required"]),
    ("camera.position", [0, 0], ["camera.position"]),
    ("camera.target", "x", ["camera.target"]),
    ("camera.up", [0, 5, 0], ["camera.up", "parallel"]),
    ("camera.up", [0, 0, 0], ["camera.up"]),
    ("camera.position", [1.5, 1.5, 1.5], ["camera.position", "camera.target"]),
    ("camera.fov_deg", 0, ["camera.fov_deg", "greater than 0"]),
    ("camera.fov_deg", 180, ["camera.fov_deg", "less than 180"]),
    ("camera.projection", "fisheye", ["camera.projection", "perspective", "orthographic"]),
    ("camera.projection", "orthographic", ["ortho_height", "required"]),
    ("camera.ortho_height", 0, ["camera.ortho_height", "greater than 0"]),
    ("transfer_function.color", [], ["transfer_function.color", "at least 1"]),
    ("transfer_function.opacity", [], ["transfer_function.opacity", "at least 1"]),
    ("transfer_function.color", [[0, 1, 1, 1]] * 4097, ["transfer_function.color", "at most 4096"]),
    ("transfer_function.opacity", [[0, 0.5]] * 4097, ["transfer_function.opacity", "at most 4096"]),
    ("transfer_function.color", [[0, 1.5, 0, 0]],
     ["transfer_function.color[0][1]", "less than or equal to 1"]),
    ("transfer_function.color", [[0, 0, -0.1, 0]],
     ["transfer_function.color[0][2]", "greater than or equal to 0"]),
    ("transfer_function.opacity", [[0, 1.01]],
     ["transfer_function.opacity[0][1]", "less than or equal to 1"]),
    ("transfer_function.opacity", [[5, 0.1], [4, 0.2]], ["transfer_function.opacity", "non-decreasing"]),
    ("transfer_function.color", [[5, 0, 0, 0], [1, 1, 1, 1]], ["transfer_function.color", "non-decreasing"]),
    ("transfer_function.unit_distance", 0, ["transfer_function.unit_distance", "greater than 0"]),
    ("mode", "xray", ["mode", "composite"]),
    ("mode", "isosurface", ["iso_value", "required"]),
    ("volume_model", "glow", ["volume_model", "emission_absorption"]),
    ("interpolation", "cubic", ["interpolation", "linear", "nearest"]),
    ("sample_distance", 0, ["sample_distance", "greater than 0"]),
    ("sample_distance", -1, ["sample_distance"]),
    ("samples_per_pixel", 0, ["samples_per_pixel", "greater than or equal to 1"]),
    ("samples_per_pixel", 65, ["samples_per_pixel", "less than or equal to 64"]),
    ("background", [0, 0, 2], ["background[2]", "less than or equal to 1"]),
    ("background", [0, 0], ["background"]),
    ("shading", {"ambient": 1.2}, ["shading.ambient", "less than or equal to 1"]),
    ("shading", {"diffuse": -0.5}, ["shading.diffuse"]),
    ("shading", {"specular": 2}, ["shading.specular"]),
    ("shading", {"shininess": 0.5}, ["shading.shininess", "greater than or equal to 1"]),
    ("shading", {"shininess": 300}, ["shading.shininess", "less than or equal to 256"]),
    ("format", "gif", ["format", "png", "npy"]),
    ("quality", "best", ["quality", "still", "interactive"]),  # extensions
    ("resolution_scale", 0.1, ["resolution_scale", "greater than or equal to 0.125"]),
    ("resolution_scale", 1.5, ["resolution_scale", "less than or equal to 1"]),
    ("error_target", 5e-5, ["error_target", "greater than or equal to 0.0001"]),
    ("error_target", 0.7, ["error_target", "less than or equal to 0.5"]),
    ("error_target", "tight", ["error_target", "number"]),
]


@pytest.fixture(scope="module")
def limits_client(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("limits"), demo_volume=False)
    with TestClient(create_app(settings)) as c:
        c.vid = upload_array(c, np.zeros((4, 4, 4), np.uint8)).json()["id"]
        yield c


@pytest.mark.parametrize("path, value, words", CASES, ids=[f"{c[0]}={str(c[1])[:12]}" for c in CASES])
def test_each_contract_limit_is_422_naming_the_field(limits_client, path, value, words):
    r = limits_client.post(f"/volumes/{limits_client.vid}/render", json=with_change(path, value))
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str)
    for w in words:
        assert w in detail, (w, detail)


def test_the_base_scene_renders(limits_client):
    assert limits_client.post(f"/volumes/{limits_client.vid}/render", json=BASE).status_code == 200
