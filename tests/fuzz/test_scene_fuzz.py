"""Hypothesis on the Scene: any JSON body gives an image or a 4xx naming what to fix, never a 5xx.

Bodies are drawn from a strategy that mixes valid scenes with values just outside every limit of the
contract, wrong types and missing fields. Renders are tiny (the app's pixel limit is lowered) so a few
hundred examples stay quick on llvmpipe.
"""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.config import Settings
from server.main import create_app
from tests.conftest import upload_array


@pytest.fixture(scope="module")
def scene_client(tmp_path_factory):
    s = Settings(data_dir=tmp_path_factory.mktemp("scene-fuzz"), demo_volume=False, max_image_pixels=24 * 24)
    with TestClient(create_app(s)) as c:
        arr = (np.arange(6 * 7 * 8).reshape(6, 7, 8) % 37).astype(np.int16) - 10
        c.vid = upload_array(c, arr, spacing=[1, 2, 0.5], origin=[-3, 0, 1]).json()["id"]
        yield c


edge = st.sampled_from([0, -1, 1, 0.5, 1.5, 2, 1e-9, 1e9, -1e9, 4096, 4097, 180, 179.9, 256, 257, 64, 65])
num = st.one_of(st.floats(allow_nan=False, allow_infinity=False, width=32), edge)
junk = st.one_of(st.none(), st.text(max_size=4), st.booleans(), st.lists(num, max_size=4), edge,
                 st.dictionaries(st.text(max_size=3), num, max_size=2))
unit = st.floats(0, 1)
coord = st.floats(-40, 40)
vec3 = st.tuples(coord, coord, coord).map(list)


@st.composite
def valid_scene(draw):
    """A scene within the contract's limits (it may still be refused: a degenerate camera, say)."""
    values = st.floats(-20, 40)
    color = sorted(draw(st.lists(st.tuples(values, unit, unit, unit), min_size=1, max_size=5)))
    opacity = sorted(draw(st.lists(st.tuples(values, unit), min_size=1, max_size=5)))
    scene = {
        "width": draw(st.integers(1, 24)), "height": draw(st.integers(1, 24)),
        "camera": {"position": draw(st.one_of(st.just([2.0, 40.0, 3.0]), vec3)),
                   "target": draw(st.one_of(st.just([3.5, 6.0, 2.0]), vec3)),
                   "up": draw(st.one_of(st.just([0.0, 0.0, 1.0]), vec3)),
                   "projection": draw(st.sampled_from(["perspective", "orthographic"])),
                   "fov_deg": draw(st.floats(0.01, 179.9)), "ortho_height": draw(st.floats(0.1, 100))},
        "transfer_function": {"color": [list(p) for p in color], "opacity": [list(p) for p in opacity],
                              "unit_distance": draw(st.floats(0.01, 100))},
        "mode": draw(st.sampled_from(["composite", "mip", "minip", "average", "isosurface"])),
        "volume_model": draw(st.sampled_from(["emission_absorption", "emission", "absorption"])),
        "interpolation": draw(st.sampled_from(["linear", "nearest"])),
        "sample_distance": draw(st.one_of(st.none(), st.floats(0.05, 20))),
        "shading": draw(st.one_of(st.none(), st.fixed_dictionaries(
            {"ambient": unit, "diffuse": unit, "specular": unit, "shininess": st.floats(1, 256)}))),
        "iso_value": draw(values),
        "samples_per_pixel": draw(st.integers(1, 4)),
        "background": draw(st.tuples(unit, unit, unit).map(list)),
        "format": draw(st.sampled_from(["png", "jpeg", "webp", "npy"])),
    }
    return scene


FIELDS = ["width", "height", "camera", "transfer_function", "mode", "volume_model", "interpolation",
          "sample_distance", "shading", "iso_value", "samples_per_pixel", "background", "format"]


@st.composite
def scenes(draw):
    """Half valid scenes; half with one field (or one camera/TF entry) replaced by junk or removed."""
    body = draw(valid_scene())
    if draw(st.booleans()):
        return body
    key = draw(st.sampled_from(FIELDS + ["camera.position", "camera.up", "camera.fov_deg",
                                         "transfer_function.color", "transfer_function.opacity",
                                         "transfer_function.unit_distance"]))
    outer, _, inner = key.partition(".")
    target = body[outer] if inner else body
    name = inner or outer
    if draw(st.integers(0, 4)) == 0:
        target.pop(name, None)
    else:
        target[name] = draw(junk)
    return body


@settings(max_examples=200, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(body=scenes())
def test_any_scene_gives_an_image_or_a_clear_4xx(scene_client, body):
    r = scene_client.post(f"/volumes/{scene_client.vid}/render", json=body)
    assert r.status_code < 500, (body, r.status_code, r.text)
    if r.status_code == 200:
        assert r.headers["x-sample-distance"] and r.headers["server-timing"].startswith("render;dur=")
    else:
        detail = r.json()["detail"]
        assert isinstance(detail, str) and len(detail) > 10, detail
