"""POST /volumes/{id}/pick over HTTP, and the 404/422 rules of the v2 scene fields."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.conftest import upload_array

CAM = {"position": [-10, 5, 5], "target": [0, 5, 5], "up": [0, 0, 1]}
TF = {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.3]]}


def body(pixels=((0.5, 0.5),), **scene):
    return {
        "scene": {"width": 1, "height": 1, "camera": CAM, "transfer_function": TF, **scene},
        "pixels": [list(p) for p in pixels],
    }


@pytest.fixture
def vol(client):
    return upload_array(client, np.ones((11, 11, 11), np.float32)).json()["id"]


def test_pick_answers_one_entry_per_point_with_the_labels_raw_value(client, vol):
    lab = np.zeros((11, 11, 11), np.int16)
    lab[:, :, :6] = 3
    lid = upload_array(client, lab, is_labels="true").json()["id"]
    r = client.post(
        f"/volumes/{vol}/pick",
        json=body(
            pixels=[(0.5, 0.5), (0.5, 0.5)],
            sample_distance=0.25,
            labels={"volume_id": lid, "segments": [{"label": 3, "color": [1, 0, 0], "opacity": 0.3}]},
        ),
    )
    assert r.status_code == 200, r.text
    picks = r.json()["picks"]
    assert len(picks) == 2 and picks[0] == picks[1]
    half = math.log(2) / -math.log(0.7)
    assert picks[0]["hit"] and picks[0]["distance"] == pytest.approx(10 + half, abs=0.25)
    assert picks[0]["label"] == 3.0 and picks[0]["value"] == 1.0


def test_pick_limits(client, vol):
    assert client.post(f"/volumes/{vol}/pick", json=body(pixels=[])).status_code == 422
    r = client.post(f"/volumes/{vol}/pick", json=body(pixels=[(0.5, 0.5)] * 10_001))
    assert r.status_code == 422 and "pixels" in r.json()["detail"]
    r = client.post(f"/volumes/{vol}/pick", json=body(pixels=[(0.5, 0.5)] * 10_000, width=8, height=8))
    assert r.status_code == 200 and len(r.json()["picks"]) == 10_000
    assert client.post("/volumes/0123456789abcdef/pick", json=body()).status_code == 404


@pytest.mark.parametrize(
    "fields, where",
    [
        ({"crop": {"min": [3, 0, 0], "max": [3, 10, 10]}}, "crop.min[0]"),
        ({"crop": {"min": [-1, 0, 0], "max": [3, 10, 10]}}, "crop.min"),
        ({"crop": {"min": [0, 0, 0], "max": [10, 10, 10.5]}}, "crop.max[2]"),
        ({"clip_planes": [{"point": [0, 0, 0], "normal": [1, 0, 0]}] * 7}, "clip_planes"),
        ({"clip_planes": [{"point": [0, 0, 0], "normal": [0, 0, 0]}]}, "normal"),
        ({"gradient_opacity": [[2, 0.5], [1, 1]]}, "gradient_opacity"),
        ({"gradient_opacity": [[0, 1.5]]}, "gradient_opacity"),
        ({"gradient_opacity": [[g, 1] for g in range(4097)]}, "gradient_opacity"),
        ({"gradient_opacity": []}, "gradient_opacity"),
        ({"labels": {"volume_id": "x", "segments": []}}, "labels.segments"),
        ({"labels": {"volume_id": "x", "segments": [{"label": 1}, {"label": 1}]}}, "label 1"),
        ({"labels": {"volume_id": "x", "segments": [{"label": v} for v in range(257)]}}, "labels.segments"),
        ({"labels": {"volume_id": "x", "segments": [{"label": 1, "opacity": 2}]}}, "opacity"),
    ],
)
@pytest.mark.parametrize("endpoint", ["pick", "render"])
def test_bad_v2_fields_are_422_naming_the_field(client, vol, fields, where, endpoint):
    payload = body(**fields) if endpoint == "pick" else body(**fields)["scene"]
    r = client.post(f"/volumes/{vol}/{endpoint}", json=payload)
    assert r.status_code == 422, r.text
    assert where in r.json()["detail"]


@pytest.mark.parametrize("endpoint", ["pick", "render"])
def test_label_volume_rules(client, vol, endpoint):
    def post(labels):
        payload = body(labels=labels)
        return client.post(
            f"/volumes/{vol}/{endpoint}", json=payload if endpoint == "pick" else payload["scene"]
        )

    r = post({"volume_id": "0123456789abcdef", "segments": [{"label": 1}]})
    assert r.status_code == 404
    frac = upload_array(client, np.full((2, 2, 2), 0.5, np.float32)).json()["id"]
    r = post({"volume_id": frac, "segments": [{"label": 1}]})
    assert r.status_code == 422 and "labels.volume_id" in r.json()["detail"]
    whole = upload_array(client, np.arange(8, dtype=np.int32).reshape(2, 2, 2)).json()["id"]  # stored float32
    r = post({"volume_id": whole, "segments": [{"label": 1}], "frame": 1})
    assert r.status_code == 422 and "labels.frame" in r.json()["detail"]
    if endpoint == "pick":
        assert post({"volume_id": whole, "segments": [{"label": 1}]}).status_code == 200
