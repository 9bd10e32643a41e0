"""4-D volumes (contract v2, `frame`): every frame of a 4-D upload is stored, queried and rendered."""

from __future__ import annotations

import io
import json

import nibabel as nib
import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from server.main import create_app
from tests.conftest import upload_array

FRAMES = 4


def series() -> np.ndarray:
    """(frames, nz, ny, nx) uint8: frame f is a ramp along i plus 40 f, so every frame differs."""
    i = np.arange(6, dtype=np.uint8)[None, None, :]
    return np.stack([np.broadcast_to(i * 10 + 40 * f, (4, 5, 6)) for f in range(FRAMES)]).astype(np.uint8)


def test_4d_npy_stores_every_frame(client):
    arr = series()
    meta = upload_array(client, arr, spacing=[1, 2, 3]).json()
    assert meta["frames"] == FRAMES and meta["frame_interval_s"] is None
    assert meta["dims"] == [6, 5, 4]
    assert meta["range"] == [0.0, 50.0 + 40 * (FRAMES - 1)]  # over every frame
    assert meta["bytes"] == arr.nbytes
    vid = meta["id"]
    # probe: the frame's own values
    for f in range(FRAMES):
        r = client.post(f"/volumes/{vid}/probe", json={"points": [[2.5, 0, 0]], "frame": f})
        assert r.json()["values"] == [25.0 + 40 * f]
    # histogram: the edges over every frame, the counts of the frame asked for
    h0 = client.get(f"/volumes/{vid}/histogram", params={"bins": 170}).json()
    h3 = client.get(f"/volumes/{vid}/histogram", params={"bins": 170, "frame": 3}).json()
    assert h0["edges"] == h3["edges"] and h0["edges"][0] == 0 and h0["edges"][-1] == 170
    assert h0["counts"] != h3["counts"] and sum(h0["counts"]) == sum(h3["counts"]) == 120
    assert h3["counts"][0] == 0 and h3["counts"][120] == 20  # frame 3 starts at 120
    # slice and reslice of a frame
    s2 = np.asarray(Image.open(io.BytesIO(client.get(f"/volumes/{vid}/slice", params={
        "axis": "k", "index": 1, "window": 255, "level": 127.5, "frame": 2}).content)))  # fmt: skip
    assert np.array_equal(s2, np.broadcast_to(arr[2, 1], (5, 6)))
    r = client.get(f"/volumes/{vid}/reslice", params={"plane": "axial", "window": 255, "level": 127.5,
                                                      "frame": 1, "interpolation": "nearest"})  # fmt: skip
    img = np.asarray(Image.open(io.BytesIO(r.content)))
    assert np.array_equal(img[0], arr[1, 0, 0, ::-1][np.arange(6)])  # radiological: +x on the left
    # with index, v1: that one frame as a 3-D volume
    one = upload_array(client, arr, index=2).json()
    assert one["frames"] == 1 and one["range"] == [80.0, 130.0]


@pytest.mark.parametrize(
    ("method", "path", "kwargs"),
    [
        ("post", "probe", {"json": {"points": [[0, 0, 0]], "frame": FRAMES}}),
        ("get", "histogram", {"params": {"frame": FRAMES}}),
        ("get", "slice", {"params": {"frame": FRAMES}}),
        ("get", "reslice", {"params": {"plane": "axial", "frame": FRAMES}}),
        ("get", "reslice", {"params": {"plane": "axial", "frame": -1}}),
    ],
)
def test_frame_outside_is_422(client, method, path, kwargs):
    vid = upload_array(client, series()).json()["id"]
    r = getattr(client, method)(f"/volumes/{vid}/{path}", **kwargs)
    assert r.status_code == 422, r.text
    assert "frame" in r.json()["detail"]
    if kwargs.get("params", kwargs.get("json"))["frame"] == FRAMES:
        assert f"[0, {FRAMES - 1}]" in r.json()["detail"]
    flat = upload_array(client, series()[0]).json()["id"]  # a 3-D volume has frame 0 only
    kwargs = json.loads(json.dumps(kwargs).replace(f'"frame": {FRAMES}', '"frame": 1'))
    assert getattr(client, method)(f"/volumes/{flat}/{path}", **kwargs).status_code == 422


def test_4d_nifti_frames_and_interval(client, tmp_path):
    data = series().transpose(3, 2, 1, 0)  # nibabel: (x, y, z, t)
    img = nib.Nifti1Image(data, np.diag([2.0, 2.0, 2.0, 1.0]))
    img.header.set_xyzt_units("mm", "msec")
    img.header["pixdim"][4] = 2500.0
    nib.save(img, tmp_path / "fmri.nii.gz")
    with open(tmp_path / "fmri.nii.gz", "rb") as f:
        meta = client.post("/volumes", files={"file": ("fmri.nii.gz", f)}).json()
    assert meta["frames"] == FRAMES and meta["frame_interval_s"] == pytest.approx(2.5)
    r = client.post(f"/volumes/{meta['id']}/probe",
                    json={"points": [[10, 0, 0]], "frame": 3, "interpolation": "nearest"})
    assert r.json()["values"] == [50.0 + 120]


def test_frames_persist_across_restart(settings):
    arr = series()
    with TestClient(create_app(settings)) as c:
        vid = upload_array(c, arr).json()["id"]
    with TestClient(create_app(settings)) as c:
        meta = c.get(f"/volumes/{vid}").json()
        assert meta["frames"] == FRAMES and meta["range"] == [0.0, 170.0]
        r = c.post(f"/volumes/{vid}/probe",
                   json={"points": [[5, 4, 3]], "frame": 3, "interpolation": "nearest"})
        assert r.json()["values"] == [170.0]


@pytest.mark.gl
def test_render_draws_the_frame_asked_for(client):
    """Each frame renders as that frame's data alone would: the texture cache keys on (volume, frame)."""
    arr = series()
    vid = upload_array(client, arr).json()["id"]
    scene = {"width": 8, "height": 8, "format": "npy", "mode": "mip",
             "camera": {"position": [2.5, 2, 30], "target": [2.5, 2, 0], "up": [0, 1, 0],
                        "projection": "orthographic", "ortho_height": 8.0},
             "transfer_function": {"color": [[0, 0, 0, 0], [170, 1, 1, 1]],
                                   "opacity": [[0, 1], [170, 1]]}}  # fmt: skip
    frames = []
    for f in (0, 2, 0, 3):  # back and forth: a cached frame must not answer for another
        r = client.post(f"/volumes/{vid}/render", json={**scene, "frame": f})
        assert r.status_code == 200, r.text
        frames.append(np.load(io.BytesIO(r.content)))
    alone = upload_array(client, np.ascontiguousarray(arr[2])).json()["id"]
    r = client.post(f"/volumes/{alone}/render", json=scene)
    # (the lone frame's TF table spans its own value range, so equal up to the table's resolution)
    assert np.allclose(frames[1], np.load(io.BytesIO(r.content)), atol=2e-3)
    assert np.array_equal(frames[0], frames[2])
    for a, b in ((0, 1), (1, 3)):  # frames 40 values apart: a colour step of 40 / 170 at least
        assert np.abs(frames[a] - frames[b])[..., :3].max() > 0.2
    bad = client.post(f"/volumes/{vid}/render", json={**scene, "frame": FRAMES})
    assert bad.status_code == 422 and "frame" in bad.json()["detail"]


@pytest.mark.gl
def test_metadata_says_which_frames_are_on_the_gpu(settings):
    """gpu_resident / gpu_frames: what a client reads to say "uploading to the GPU" before a
    slow first frame."""
    # 2 frames of 480 bytes and their brick grids
    settings = settings.model_copy(update={"gpu_budget_bytes": 1300})
    scene = {"width": 4, "height": 4, "format": "npy", "mode": "mip",
             "camera": {"position": [2.5, 2, 30], "target": [2.5, 2, 0], "up": [0, 1, 0],
                        "projection": "orthographic", "ortho_height": 8.0},
             "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 1]]}}  # fmt: skip
    with TestClient(create_app(settings)) as client:
        vid = upload_array(client, series().astype(np.float32)).json()["id"]
        meta = client.get(f"/volumes/{vid}").json()
        assert meta["gpu_resident"] is False and meta["gpu_frames"] == []
        for f in (0, 2):
            assert client.post(f"/volumes/{vid}/render", json={**scene, "frame": f}).status_code == 200
        meta = client.get(f"/volumes/{vid}").json()
        assert meta["gpu_resident"] is True and meta["gpu_frames"] == [0, 2]
        assert [v["gpu_frames"] for v in client.get("/volumes").json()] == [[0, 2]]
        for f in (1, 3):  # over the budget: the least recently used frames go
            assert client.post(f"/volumes/{vid}/render", json={**scene, "frame": f}).status_code == 200
        frames = client.get(f"/volumes/{vid}").json()["gpu_frames"]
        assert 3 in frames and 0 not in frames
