"""The client's scene models validate like the service's: same fields, defaults, limits and checks.

The client cannot import the service (it needs GL); this test can, and holds the two sets of models
together: a field the service gains must reach the client, and a limit that changes in one must change in
the other.
"""

from __future__ import annotations

import copy

import pytest
from pydantic import ValidationError

from server.api import domain_schemas as server_v2
from server.api import schemas as server
from voxcast.client import scene as client

PAIRS = [
    (server.Scene, client.Scene),
    (server.Camera, client.Camera),
    (server.TransferFunction, client.TransferFunction),
    (server.Shading, client.Shading),
    (server_v2.Crop, client.Crop),
    (server_v2.ClipPlane, client.ClipPlane),
    (server_v2.Segment, client.Segment),
    (server_v2.Labels, client.Labels),
]

BASE = {
    "width": 64,
    "height": 48,
    "camera": {"position": [0, 100, 0], "target": [0, 0, 0], "up": [0, 0, 1]},
    "transfer_function": {"color": [[0, 0, 0, 0], [100, 1, 1, 1]], "opacity": [[0, 0], [100, 0.5]]},
}

CASES = [  # (dotted field, value); each is tried on BASE by both models
    ("width", 1),
    ("width", 4096),
    ("width", 0),
    ("width", 4097),
    ("height", 2.5),
    ("height", "12"),
    ("camera.position", [0, 0, 0]),
    ("camera.up", [0, 1, 0]),
    ("camera.up", [0, 0, 0]),
    ("camera.up", [0, 2, 1e-9]),
    ("camera.position", [0, float("nan"), 0]),
    ("camera.position", [1, 2]),
    ("camera.projection", "orthographic"),
    ("camera.projection", "fisheye"),
    ("camera.ortho_height", 0),
    ("camera.fov_deg", 0),
    ("camera.fov_deg", 179.9),
    ("camera.fov_deg", 180),
    ("transfer_function.color", []),
    ("transfer_function.color", [[0, 1.1, 0, 0]]),
    ("transfer_function.color", [[5, 0, 0, 0], [4, 1, 1, 1]]),
    ("transfer_function.color", [[1, 0, 0, 0], [1, 1, 1, 1]]),
    ("transfer_function.opacity", [[0, -0.1]]),
    ("transfer_function.opacity", [[float("inf"), 0.5]]),
    ("transfer_function.opacity", [[0, 0.5]] * 4097),
    ("transfer_function.unit_distance", 0),
    ("mode", "mip"),
    ("mode", "isosurface"),
    ("mode", "xray"),
    ("volume_model", "emission"),
    ("interpolation", "cubic"),
    ("sample_distance", 0),
    ("sample_distance", 0.01),
    ("shading", {}),
    ("shading", {"ambient": 1.5}),
    ("shading", {"shininess": 0.5}),
    ("shading", {"shininess": 256}),
    ("iso_value", float("nan")),
    ("samples_per_pixel", 64),
    ("samples_per_pixel", 65),
    ("samples_per_pixel", 0),
    ("background", [1, 1, 1]),
    ("background", [0, 0, 2]),
    ("background", [0, 0]),
    ("format", "npy"),
    ("format", "gif"),
    ("jpeg_quality", 0),
    ("jpeg_quality", 100),
    ("preintegration", False),
    ("jitter", True),
    ("quality", "interactive"),
    ("quality", "draft"),
    ("resolution_scale", 0.125),
    ("resolution_scale", 0.1),
    ("resolution_scale", 1.01),
    ("error_target", 1e-4),
    ("error_target", 0.5),
    ("error_target", 9e-5),
    ("error_target", 0.51),
    ("error_target", 0),
    ("error_target", float("nan")),
    # contract v2
    ("frame", 0),
    ("frame", 3),
    ("frame", -1),
    ("crop", {"min": [0, 0, 0], "max": [1, 1, 1]}),
    ("crop", {"min": [-1, 0, 0], "max": [1, 1, 1]}),
    ("crop", {"min": [1, 0, 0], "max": [1, 1, 1]}),
    ("crop", {"min": [0, 0], "max": [1, 1, 1]}),
    ("clip_planes", []),
    ("clip_planes", [{"point": [0, 0, 0], "normal": [0, 0, 1]}] * 6),
    ("clip_planes", [{"point": [0, 0, 0], "normal": [0, 0, 1]}] * 7),
    ("clip_planes", [{"point": [0, 0, 0], "normal": [0, 0, 0]}]),
    ("gradient_opacity", [[0, 0], [5, 1]]),
    ("gradient_opacity", [[5, 0], [1, 1]]),
    ("gradient_opacity", []),
    ("gradient_opacity", [[0, 1.5]]),
    ("labels", {"volume_id": "a", "segments": [{"label": 1}]}),
    ("labels", {"volume_id": "a", "segments": [{"label": 1, "color": [1, 0, 0], "opacity": 0}], "frame": 2}),
    ("labels", {"volume_id": "a", "segments": []}),
    ("labels", {"volume_id": "a", "segments": [{"label": 1}, {"label": 1}]}),
    ("labels", {"volume_id": "a", "segments": [{"label": n} for n in range(257)]}),
    ("labels", {"volume_id": "a", "segments": [{"label": 1, "opacity": 2}]}),
]


def _with(dotted: str, value):
    body = copy.deepcopy(BASE)
    *parents, leaf = dotted.split(".")
    node = body
    for p in parents:
        node = node[p]
    node[leaf] = value
    return body


def _accepts(model, body) -> bool:
    try:
        model.model_validate(body)
        return True
    except ValidationError:
        return False


@pytest.mark.parametrize("dotted,value", CASES, ids=[f"{f}={str(v)[:20]}" for f, v in CASES])
def test_client_accepts_exactly_what_the_service_accepts(dotted, value):
    body = _with(dotted, value)
    assert _accepts(client.Scene, body) == _accepts(server.Scene, body)


def test_isosurface_needs_an_iso_value_in_both():
    body = _with("mode", "isosurface")
    assert not _accepts(client.Scene, body) and not _accepts(server.Scene, body)
    body["iso_value"] = 50
    assert _accepts(client.Scene, body) and _accepts(server.Scene, body)


@pytest.mark.parametrize("server_model,client_model", PAIRS, ids=[p[0].__name__ for p in PAIRS])
def test_every_service_field_is_a_client_field_with_the_same_default(server_model, client_model):
    for name, field in server_model.model_fields.items():
        assert name in client_model.model_fields, f"{server_model.__name__}.{name} is missing from the client"
        theirs = field.get_default(call_default_factory=True)
        ours = client_model.model_fields[name].get_default(call_default_factory=True)
        # None: left out of the JSON, so the service's default (0, false, an empty list) applies
        assert ours == theirs or (ours is None and theirs in (None, 0, False, [])), (name, theirs, ours)


def test_v2_fields_are_left_out_until_used():
    s = client.Scene.model_validate(BASE)
    assert set(s.to_json()) <= set(server.Scene.model_fields)
    crop = s.with_(
        crop={"min": [0, 0, 0], "max": [1, 2, 3]}, clip_planes=[{"point": [0, 0, 0], "normal": [0, 0, 1]}]
    )
    assert crop.to_json()["crop"] == {"min": [0.0, 0.0, 0.0], "max": [1.0, 2.0, 3.0]}
    for bad in (
        {"crop": {"min": [2, 0, 0], "max": [1, 1, 1]}},
        {"clip_planes": [{"point": [0, 0, 0], "normal": [0, 0, 0]}]},
        {"light": {"direction": [0, 0, -1], "shadows": True}},
        {"gradient_opacity": [[2, 1], [1, 0]]},
        {"labels": {"volume_id": "x", "segments": [{"label": 1, "color": [1, 0, 0], "opacity": 1}] * 2}},
        {"frame": -1},
        {"no_such_field": 1},
    ):
        with pytest.raises(ValidationError):
            s.with_(**bad)
