"""voxcast.client against a real service process: every method, the error mapping, 503 retries, async."""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import io
import json
from pathlib import Path

import httpx
import nibabel as nib
import numpy as np
import pytest
from PIL import Image
from pydantic import ValidationError

from tests.client.conftest import MAX_VOLUME_BYTES, TOKEN, ball
from voxcast.client import (
    AsyncClient,
    BadRequest,
    Camera,
    Client,
    InvalidRequest,
    NotFound,
    PayloadTooLarge,
    Scene,
    ServiceUnavailable,
    TransferFunction,
    Unauthorized,
    UnsupportedFormat,
    Volume,
    orbit_camera,
)

REPO = Path(__file__).resolve().parents[2]
# 90 degrees about z: i runs along +y, j along -x, k along +z (columns are the index axes)
ROT = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]


def test_upload_array_with_geometry_then_list_get_probe_delete(client):
    arr = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6) - 50  # (nz, ny, nx)
    vol = client.upload(arr, name="ramp", spacing=[0.5, 2.0, 3.0], origin=[10, 20, 30], direction=ROT)
    assert isinstance(vol, Volume)
    assert (vol.name, vol.dims, vol.dtype) == ("ramp", [6, 5, 4], "int16")
    assert vol.spacing == [0.5, 2.0, 3.0] and vol.origin == [10, 20, 30] and vol.direction == ROT
    assert vol.range == [-50.0, 69.0]
    assert vol.id in {v.id for v in client.volumes()}
    assert client.get(vol.id) == vol and client.get(vol) == vol

    # sample (i, j, k) = (2, 3, 1) lies at origin + D @ (spacing * ijk) = (10 - 6, 20 + 1, 30 + 3)
    np.testing.assert_array_equal(vol.index_to_world([2, 3, 1]), [4.0, 21.0, 33.0])
    values = client.probe(vol, [[4.0, 21.0, 33.0], [1000, 0, 0]], interpolation="nearest")
    assert values[0] == arr[1, 3, 2] and np.isnan(values[1])  # outside -> NaN

    client.delete(vol)
    with pytest.raises(NotFound) as e:
        client.get(vol.id)
    assert e.value.status == 404 and vol.id in e.value.detail


def test_upload_nibabel_image_and_paths(client, tmp_path):
    data = ball(12).astype(np.int16)  # (nz, ny, nx); NIfTI stores (x, y, z)
    affine = np.diag([2.0, 3.0, 4.0, 1.0])
    affine[:3, 3] = [-5, -6, -7]
    img = nib.Nifti1Image(np.ascontiguousarray(data.transpose(2, 1, 0)), affine)
    v1 = client.upload(img, name="nifti")
    assert v1.dims == [12, 12, 12] and v1.spacing == [2.0, 3.0, 4.0] and v1.origin == [-5.0, -6.0, -7.0]
    with pytest.raises(ValueError, match="own geometry"):
        client.upload(img, spacing=[1, 1, 1])

    nib.save(img, tmp_path / "ball.nii.gz")
    v2 = client.upload(tmp_path / "ball.nii.gz")
    assert v2.spacing == v1.spacing and v2.origin == v1.origin and v2.range == v1.range
    np.save(tmp_path / "ball.npy", data)
    v3 = client.upload(str(tmp_path / "ball.npy"), spacing=[1, 1, 2], name="from-path")
    assert v3.name == "from-path" and v3.spacing == [1.0, 1.0, 2.0]
    for v in (v1, v2, v3):
        client.delete(v)


def test_histogram_probe_and_slice(client):
    arr = ball(16)
    vol = client.upload(arr, name="ball")
    h = client.histogram(vol, bins=4)
    assert len(h.edges) == 5 and h.edges[0] == 20.0 and h.edges[-1] == 200.0
    assert (
        sum(h.counts) == arr.size and h.counts[0] == np.sum(arr == 20) and h.counts[-1] == np.sum(arr == 200)
    )

    # linear interpolation halfway between two samples (index space = world space here)
    np.testing.assert_allclose(client.probe(vol, np.array([[7.5, 7.5, 7.5]])), [200.0])
    np.testing.assert_allclose(client.probe(vol, [[0.5, 0, 0]]), [20.0])

    img = client.slice(vol, "k", 8, window=180, level=110)
    assert img.size == (16, 16) and np.asarray(img).max() == 255 and np.asarray(img)[0, 0] == 0
    raw = client.slice(vol, axis="j", raw=True)
    assert raw[:8] == b"\x89PNG\r\n\x1a\n"
    red = np.asarray(client.slice(vol, threshold=100).convert("RGB"))
    assert red.shape == (16, 16, 3) and np.any(red[..., 0] != red[..., 1])  # tinted where >= threshold
    client.delete(vol)


def test_render_npy_png_and_the_same_bytes(client):
    vol = client.upload(ball(24), name="render")
    scene = client.scene(vol, "mr-default", width=48, height=32)
    frame = client.render(vol, scene.with_(format="npy"))
    assert frame.dtype == np.float32 and frame.shape == (32, 48, 4)
    assert frame[16, 24, 3] > 0.5 and frame[0, 0, 3] < 0.05  # the ball in the middle, the corners clear
    png = client.render(vol, scene)
    assert isinstance(png, Image.Image) and png.size == (48, 32)
    # the contract's 8-bit formats store round(255 clamp(value)): the PNG is the npy frame, quantised
    expected = np.round(255 * np.clip(frame[..., :3], 0, 1)).astype(np.uint8)
    np.testing.assert_array_equal(np.asarray(png.convert("RGB")), expected)
    assert client.render(vol, scene.to_json(), raw=True) == client.render(vol, scene, raw=True)
    client.delete(vol)


def test_scene_helpers_frame_the_volume_with_the_services_presets(client):
    vol = client.upload(ball(24), name="helpers", spacing=[1, 1, 2])
    on_disk = json.loads((REPO / "web/presets/index.json").read_text())
    assert [p.file for p in client.presets()] == on_disk
    bone = client.preset("CT bone")
    assert client.preset("ct-bone") is bone
    with pytest.raises(KeyError, match="ct-bone"):
        client.preset("no-such-preset")
    mr = json.loads((REPO / "web/presets/mr-default.json").read_text())
    scene = client.scene(vol, "mr-default", elevation=20)
    lo, hi = vol.range
    assert scene.transfer_function.color[1][0] == pytest.approx(lo + mr["color"][1][0] * (hi - lo))
    assert scene.transfer_function.unit_distance == 1.0 and scene.shading is not None
    assert client.scene(vol, "mip").mode == "mip"

    cam = scene.camera
    np.testing.assert_allclose(cam.target, vol.center)
    eye = np.subtract(cam.position, cam.target)
    assert np.degrees(np.arcsin(eye[2] / np.linalg.norm(eye))) == pytest.approx(20)
    # the bounding sphere fits the field of view: a frame's border rows and columns are background
    frame = client.render(vol, scene.with_(width=40, height=40, format="npy"))
    border = np.concatenate([frame[0], frame[-1], frame[:, 0], frame[:, -1]])
    assert border[:, 3].max() < 1e-3 and frame[20, 20, 3] > 0.5
    client.delete(vol)


def test_errors_carry_the_services_detail(client, service, tmp_path):
    with pytest.raises(InvalidRequest) as e:
        client.histogram("0123456789abcdef", bins=0)
    assert e.value.status == 422 and "bins" in e.value.detail

    vol = client.upload(ball(8), name="errors")
    scene = client.scene(vol, "mr-default", width=16, height=16)
    with pytest.raises(InvalidRequest) as e:  # valid for the client; the service's samples-per-ray limit
        client.render(vol, scene.with_(sample_distance=1e-4))
    assert "sample" in e.value.detail
    with pytest.raises(ValidationError, match="width"):  # refused before anything is sent
        scene.with_(width=0)
    with pytest.raises(ValidationError, match="non-decreasing"):
        TransferFunction(color=[(1, 0, 0, 0), (0, 1, 1, 1)], opacity=[(0, 1)])

    (tmp_path / "v.xyz").write_bytes(b"nothing")
    with pytest.raises(UnsupportedFormat) as e:
        client.upload(tmp_path / "v.xyz")
    assert ".npy" in e.value.detail
    (tmp_path / "cut.npy").write_bytes(io.BytesIO(b"\x93NUMPY\x01\x00").getvalue())
    with pytest.raises(BadRequest):
        client.upload(tmp_path / "cut.npy")
    with pytest.raises(PayloadTooLarge) as e:
        client.upload(np.zeros((MAX_VOLUME_BYTES // 4096 + 1, 64, 64), np.uint8))
    assert e.value.status == 413

    with Client(service.url) as anonymous, pytest.raises(Unauthorized) as e:
        anonymous.volumes()
    assert "Bearer" in e.value.detail
    with Client(service.url, token="wrong") as wrong, pytest.raises(Unauthorized):
        wrong.get(vol)
    client.delete(vol)


def _render_503s(service) -> float:
    text = httpx.get(service.url + "/metrics", headers={"Authorization": f"Bearer {TOKEN}"}).text
    return sum(
        float(line.split()[-1])
        for line in text.splitlines()
        if line.startswith("voxcast_http_requests_total{") and 'status="503"' in line and "render" in line
    )


def test_503_is_retried_after_retry_after(service):
    """Queue of 1: of 6 concurrent slow renders some meet a full queue. Without retries they raise
    ServiceUnavailable carrying Retry-After; with them every render comes back."""
    noise = np.random.default_rng(1).integers(0, 255, (32, 32, 32), dtype=np.uint8)
    with (
        Client(service.url, token=TOKEN, retries=0) as impatient,
        Client(service.url, token=TOKEN) as patient,
    ):
        vol = patient.upload(noise, name="noise")
        slow = Scene(
            width=96,
            height=96,
            camera=orbit_camera(vol),
            sample_distance=0.02,
            format="npy",
            transfer_function=TransferFunction(color=[(0, 1, 1, 1)], opacity=[(0, 0.001), (255, 0.002)]),
        )
        with cf.ThreadPoolExecutor(6) as pool:
            outcomes = list(pool.map(lambda _: _outcome(impatient, vol, slow), range(6)))
        busy = [o for o in outcomes if isinstance(o, ServiceUnavailable)]
        assert busy and all(isinstance(o, np.ndarray) or o in busy for o in outcomes), outcomes
        assert all(b.status == 503 and b.retry_after == 1.0 and "busy" in b.detail for b in busy)

        before = _render_503s(service)
        with cf.ThreadPoolExecutor(6) as pool:
            frames = list(pool.map(lambda _: patient.render(vol, slow), range(6)))
        assert _render_503s(service) > before  # the queue was full again, and the client waited it out
        for f in frames:
            np.testing.assert_array_equal(f, frames[0])  # the same request gives the same frame
        patient.delete(vol)


def _outcome(c: Client, vol: Volume, scene: Scene):
    try:
        return c.render(vol, scene)
    except ServiceUnavailable as e:
        return e


def test_async_client_covers_the_same_api(service, tmp_path):
    async def main():
        async with AsyncClient(service.url, token=TOKEN) as c:
            assert (await c.health())["status"] == "ok"
            vol = await c.upload(ball(16), name="async", spacing=[1, 1, 1])
            np.save(tmp_path / "b.npy", ball(8))
            small = await c.upload(tmp_path / "b.npy")
            assert {vol.id, small.id} <= {v.id for v in await c.volumes()}
            assert await c.get(vol.id) == vol
            assert sum((await c.histogram(vol, 8)).counts) == 16**3
            np.testing.assert_array_equal(await c.probe(vol, [[8, 8, 8], [-1, 0, 0]]), [200.0, np.nan])
            assert (await c.slice(vol, "i", 3)).size == (16, 16)
            scene = await c.scene(vol, "ct-bone", width=24, height=24)
            frames = await asyncio.gather(
                *(
                    c.render(vol, scene.with_(format="npy", camera=orbit_camera(vol, az)))
                    for az in (0, 90, 180, 270)
                )
            )  # past the queue of 1: retried
            assert len({f.tobytes() for f in frames}) == 4
            (hit, miss) = await c.pick(vol, scene.with_(mode="mip"), [[12, 12], [0, 0]])
            assert hit.hit and hit.value == pytest.approx(200) and not miss.hit
            with pytest.raises(NotFound):
                await c.delete("0123456789abcdef")
            for v in (vol, small):
                await c.delete(v)
            assert vol.id not in {v.id for v in await c.volumes()}

    asyncio.run(main())


def test_client_scene_json_is_accepted_by_the_service_as_sent(client):
    """A camera/TF built from plain Python values round-trips: what the client sends is a contract body."""
    vol = client.upload(ball(8), name="json")
    scene = Scene(
        camera=Camera(
            position=(3.5, 40, 3.5), target=(3.5, 3.5, 3.5), projection="orthographic", ortho_height=12
        ),
        width=8,
        height=8,
        mode="isosurface",
        iso_value=100,
        transfer_function=TransferFunction(color=[(0, 1, 0.5, 0.25)], opacity=[(0, 1)]),
        format="npy",
    )
    body = scene.to_json()
    assert "sample_distance" not in body and "crop" not in body  # None fields are the service's defaults
    r = httpx.post(
        f"{client.url}/volumes/{vol.id}/render", json=body, headers={"Authorization": f"Bearer {TOKEN}"}
    )
    np.testing.assert_array_equal(np.load(io.BytesIO(r.content)), client.render(vol, scene))
    client.delete(vol)


def test_pick_finds_the_surface_under_a_pixel(client):
    vol = client.upload(ball(24), name="pick")  # ball semi-axes 8, 5.3, 8 around (11.5, 11.5, 11.5)
    scene = Scene(
        width=24,
        height=24,
        mode="isosurface",
        iso_value=110,
        camera=Camera(
            position=(11.5, 100, 11.5), target=(11.5, 11.5, 11.5), projection="orthographic", ortho_height=24
        ),
        transfer_function=TransferFunction(color=[(0, 1, 1, 1)], opacity=[(0, 1)]),
    )
    centre, corner = client.pick(vol, scene, [[12, 12], [0.5, 0.5]])
    assert centre.hit and not corner.hit and corner.world is None and corner.value is None
    x, y, z = centre.world
    assert (x, z) == pytest.approx((11.5, 11.5)) and 11.5 + 4.5 < y < 11.5 + 6.5  # on the ball's front
    assert centre.distance == pytest.approx(100 - y, abs=0.5)
    assert centre.value == pytest.approx(110, abs=2)  # the iso value, where the ray crosses it
    assert client.probe(vol, [centre.world])[0] == pytest.approx(centre.value, abs=1e-3)
    composite = client.pick(vol, scene.with_(mode="composite", iso_value=None), [[12, 12]])[0]
    assert composite.hit and composite.world[1] == pytest.approx(23, abs=0.5)  # opacity 1: opaque at the box
    with pytest.raises(ValueError, match="pixels"):
        client.pick(vol, scene, [])
    with pytest.raises(NotFound):  # a label volume that does not exist
        client.pick(
            vol, scene.with_(labels={"volume_id": "0123456789abcdef", "segments": [{"label": 1}]}), [[1, 1]]
        )
    client.delete(vol)
