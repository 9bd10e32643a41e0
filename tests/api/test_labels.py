"""Label volumes over HTTP: `is_labels` uploads, 3D Slicer .seg.nrrd segments, the gradient histogram."""

from __future__ import annotations

import nrrd
import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.main import create_app
from tests.conftest import upload_array, upload_file


def test_a_plain_volume_is_not_a_label_volume(client):
    meta = upload_array(client, np.zeros((2, 3, 4), np.uint8)).json()
    assert meta["is_labels"] is False
    assert meta["segments"] is None


@pytest.mark.parametrize("dtype", ["uint8", "int8", "uint16", "int16", "int32"])
def test_label_upload_lists_its_distinct_labels(client, dtype):
    arr = np.zeros((3, 4, 5), dtype=dtype)
    arr[0, 0, 0], arr[1, 2, 3], arr[2, 3, 4] = 7, 2, 7
    if dtype.startswith("int"):
        arr[2, 0, 0] = -3
    r = upload_array(client, arr, is_labels="true")
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["is_labels"] is True
    want = ([-3] if dtype.startswith("int") else []) + [2, 7]
    assert [s["label"] for s in meta["segments"]] == want
    assert all(s["name"] is None and s["color"] is None for s in meta["segments"])
    assert meta["dtype"] == ("float32" if dtype == "int32" else dtype)  # 32-bit integers arrive as float32


def test_a_label_volume_of_fractions_is_422_naming_the_field(client):
    r = upload_array(client, np.full((2, 2, 2), 0.5, np.float32), is_labels="true")
    assert r.status_code == 422
    assert "is_labels" in r.json()["detail"] and "integer" in r.json()["detail"]
    r = upload_array(client, np.zeros((2, 2, 2), np.uint8), is_labels="perhaps")
    assert r.status_code == 422 and "is_labels" in r.json()["detail"]


def write_seg(path, data_xyz: np.ndarray, segments: list[dict], **header):
    """A 3D Slicer-style .seg.nrrd (LPS space) written with pynrrd; data indexed [i, j, k] (NRRD order)."""
    h = {"space": "left-posterior-superior", "space directions": np.diag([0.5, 0.5, 2.0]),
         "space origin": [10.0, 20.0, 30.0]}
    if data_xyz.ndim == 4:
        h["kinds"] = ["list", "domain", "domain", "domain"]
        h["space directions"] = np.vstack([np.full(3, np.nan), np.diag([0.5, 0.5, 2.0])])
    for n, s in enumerate(segments):
        h.update({f"Segment{n}_{k}": v for k, v in s.items()})
    h.update(header)
    nrrd.write(str(path), data_xyz, h)


SEGS = [
    {"ID": "Segment_1", "Name": "skull", "Color": "0.9 0.85 0.7", "LabelValue": "1", "Layer": "0"},
    {"ID": "Segment_2", "Name": "brain", "Color": "0.8 0.4 0.4", "LabelValue": "2", "Layer": "0"},
]


def test_slicer_seg_nrrd_uploads_as_a_label_volume_with_its_segments(client, tmp_path):
    vol = np.zeros((4, 3, 2), np.uint8)  # [i, j, k]
    vol[1, 1, 0], vol[3, 2, 1] = 1, 2
    write_seg(tmp_path / "head.seg.nrrd", vol, SEGS)
    r = upload_file(client, tmp_path / "head.seg.nrrd")
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["is_labels"] is True
    assert meta["segments"] == [
        {"label": 1, "name": "skull", "color": [0.9, 0.85, 0.7]},
        {"label": 2, "name": "brain", "color": [0.8, 0.4, 0.4]},
    ]
    assert meta["dims"] == [4, 3, 2] and meta["spacing"] == [0.5, 0.5, 2.0]
    assert meta["origin"] == [-10.0, -20.0, 30.0]  # LPS -> RAS
    # the labels are where the file put them: sample (3, 2, 1) holds 2
    world = np.array(meta["origin"]) + np.array(meta["direction"]) @ (np.array([3, 2, 1]) * [0.5, 0.5, 2.0])
    got = client.post(f"/volumes/{meta['id']}/probe",
                      json={"points": [world.tolist()], "interpolation": "nearest"})
    assert got.json()["values"] == [2.0]


def test_layered_seg_nrrd_lists_the_segments_of_the_picked_layer(client, tmp_path):
    vol = np.zeros((2, 4, 3, 2), np.uint8)  # two layers of overlapping segments
    vol[0, 1, 1, 0] = 1
    vol[1, 1, 1, 0] = 3
    segs = [dict(SEGS[0]), {"ID": "s3", "Name": "tumour", "Color": "1 0 0", "LabelValue": "3", "Layer": "1"}]
    write_seg(tmp_path / "two.seg.nrrd", vol, segs)
    meta = upload_file(client, tmp_path / "two.seg.nrrd", index=1).json()
    assert meta["segments"] == [{"label": 3, "name": "tumour", "color": [1.0, 0.0, 0.0]}]
    assert meta["range"] == [0.0, 3.0]


def test_a_layered_seg_nrrd_without_index_lists_every_layer_and_becomes_their_union(client, tmp_path):
    # layer 0: skull (1) and brain (2); layer 1: a tumour that Slicer numbered 1 again, and a vessel (4);
    # no voxel is in both layers
    l0, l1 = np.zeros((4, 3, 2), np.uint8), np.zeros((4, 3, 2), np.uint8)
    l0[0, 0, 0], l0[1, 1, 0] = 1, 2
    l1[3, 2, 1], l1[2, 0, 1] = 1, 4
    segs = [dict(SEGS[0]), dict(SEGS[1]),
            {"ID": "s3", "Name": "tumour", "Color": "1 0 0", "LabelValue": "1", "Layer": "1"},
            {"ID": "s4", "Name": "vessel", "Color": "0 0 1", "LabelValue": "4", "Layer": "1"}]
    write_seg(tmp_path / "two.seg.nrrd", np.stack([l0, l1]), segs)
    r = upload_file(client, tmp_path / "two.seg.nrrd")
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["is_labels"] is True and meta["dims"] == [4, 3, 2] and meta["frames"] == 1
    assert meta["segments"] == [
        {"label": 1, "name": "skull", "color": [0.9, 0.85, 0.7]},
        {"label": 2, "name": "brain", "color": [0.8, 0.4, 0.4]},
        {"label": 3, "name": "tumour", "color": [1.0, 0.0, 0.0]},  # 1 was taken by layer 0: the next free
        {"label": 4, "name": "vessel", "color": [0.0, 0.0, 1.0]},
    ]
    ijk = np.array([[0, 0, 0], [1, 1, 0], [3, 2, 1], [2, 0, 1], [2, 2, 0]], float)
    world = np.array(meta["origin"]) + (ijk * [0.5, 0.5, 2.0]) @ np.array(meta["direction"]).T
    got = client.post(f"/volumes/{meta['id']}/probe",
                      json={"points": world.tolist(), "interpolation": "nearest"})
    assert got.json()["values"] == [1.0, 2.0, 3.0, 4.0, 0.0]  # each layer's voxels, relabelled, in one volume
    # and a scene draws segments of both layers at once
    scene = {"width": 8, "height": 8, "format": "npy",
             "camera": {"position": [0, 0, 100], "target": [0, 0, 0],
             "up": [0, 1, 0]}, "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0]]},
             "labels": {"volume_id": meta["id"], "segments": [{"label": 1, "color": [1, 0, 0], "opacity": 1},
                                                             {"label": 3, "color": [0, 1, 0], "opacity": 1}]}}
    assert client.post(f"/volumes/{meta['id']}/render", json=scene).status_code == 200


def test_overlapping_layers_without_index_are_422_saying_to_pick_a_layer(client, tmp_path):
    l0, l1 = np.zeros((4, 3, 2), np.uint8), np.zeros((4, 3, 2), np.uint8)
    l0[1:3, 1, 0] = 1
    l1[2, 1, 0] = 3  # inside the skull's voxels: the segments overlap
    segs = [dict(SEGS[0]), {"ID": "s3", "Name": "tumour", "Color": "1 0 0", "LabelValue": "3", "Layer": "1"}]
    write_seg(tmp_path / "overlap.seg.nrrd", np.stack([l0, l1]), segs)
    r = upload_file(client, tmp_path / "overlap.seg.nrrd")
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert "overlap at 1 voxels" in detail and "layer 0: skull" in detail and "layer 1: tumour" in detail
    assert "index in [0, 1]" in detail
    assert upload_file(client, tmp_path / "overlap.seg.nrrd", index=0).json()["segments"] == [
        {"label": 1, "name": "skull", "color": [0.9, 0.85, 0.7]}]


def test_seg_nrrd_with_a_bad_segment_colour_is_422(client, tmp_path):
    write_seg(tmp_path / "bad.seg.nrrd", np.zeros((2, 2, 2), np.uint8),
              [{"Name": "x", "Color": "0.5 2 0", "LabelValue": "1"}])
    r = upload_file(client, tmp_path / "bad.seg.nrrd")
    assert r.status_code == 422 and "Segment0_Color" in r.json()["detail"]


def test_label_metadata_survives_a_restart(settings, tmp_path):
    write_seg(tmp_path / "head.seg.nrrd", np.ones((2, 2, 2), np.uint8), SEGS[:1])
    with TestClient(create_app(settings)) as c:
        before = upload_file(c, tmp_path / "head.seg.nrrd").json()
    with TestClient(create_app(settings)) as c:
        assert c.get(f"/volumes/{before['id']}").json() == before


def test_gradient_histogram_of_a_known_field(client):
    # v = i^2: the trilinear gradient at the centre of cell i is ((i+1)^2 - i^2) / dx = (2i + 1) / dx
    i = np.arange(5, dtype=np.float32)
    arr = np.broadcast_to(i**2, (2, 3, 5)).copy()
    vid = upload_array(client, arr, spacing=[0.5, 1, 1]).json()["id"]
    h = client.get(f"/volumes/{vid}/histogram", params={"of": "gradient", "bins": 7}).json()
    np.testing.assert_allclose(h["edges"], np.linspace(0, 14, 8))
    # magnitudes 2, 6, 10, 14 in 2 cells each (2 rows of cells in j, 1 in k)
    assert h["counts"] == [0, 2, 0, 2, 0, 2, 2]
    assert client.get(f"/volumes/{vid}/histogram", params={"of": "curl"}).status_code == 422


def test_gradient_histogram_of_a_constant_volume_is_all_zero_in_the_first_bin(client):
    vid = upload_array(client, np.full((3, 3, 3), 9, np.uint8)).json()["id"]
    h = client.get(f"/volumes/{vid}/histogram", params={"of": "gradient", "bins": 4}).json()
    assert h["edges"] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert h["counts"] == [8, 0, 0, 0]


def test_a_segmentation_is_drawn_and_a_hidden_segment_disappears(client):
    import io

    vid = upload_array(client, np.full((8, 8, 8), 100, np.uint8)).json()["id"]
    lab = np.zeros((8, 8, 8), np.uint8)
    lab[:, :, :4] = 3  # the left half (x < 3.5) is segment 3
    lid = upload_array(client, lab, is_labels="true").json()["id"]
    scene = {"width": 16, "height": 16, "format": "npy",
             "camera": {"position": [3.5, 3.5, -30], "target": [3.5, 3.5, 3.5], "up": [0, 1, 0],
                        "fov_deg": 20},
             "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.2]]}}

    def frame(opacity):
        body = {**scene, "labels": {"volume_id": lid, "segments": [
            {"label": 3, "color": [1, 0, 0], "opacity": opacity}]}}
        r = client.post(f"/volumes/{vid}/render", json=body)
        assert r.status_code == 200, r.text
        assert "labels" in r.headers["x-render-variant"]
        return np.load(io.BytesIO(r.content))

    shown, hidden = frame(0.5), frame(0.0)
    # right = forward x up = +z x +y = -x: image columns run towards -x, so x < 3.5 is the RIGHT half
    red = shown[8, 12]
    assert red[0] > 0.5 and red[1] < 0.1  # the segment's colour replaces the TF's white
    assert hidden[8, 12, 3] == 0.0  # a hidden segment (opacity 0) is gone: nothing left on that ray
    assert hidden[8, 3, 3] > 0.5 and np.allclose(hidden[8, 3, :3], hidden[8, 3, 0])  # the rest keeps the TF
