"""The host's march setting over HTTP (VOXCAST_MARCH, server/config.py): a service started with `compute`
compiles the compute programs at boot, says so in /healthz, draws every frame with them (X-Render-Variant
ends in `/compute`) and answers the same float frames as a fragment service; a bad value stops the start
with a message naming the setting."""

from __future__ import annotations

import io

import numpy as np
import pydantic
import pytest
from fastapi.testclient import TestClient

from server.config import Settings
from server.main import create_app
from server.render.binding import boot_variants
from tests.conftest import upload_array

pytestmark = pytest.mark.gl

CAM = {"position": [40, -30, 25], "target": [7.5, 7.5, 7.5], "up": [0, 0, 1], "fov_deg": 35}
TF = {"color": [[0, 0.1, 0.4, 0.9], [255, 1, 0.8, 0.3]], "opacity": [[0, 0], [60, 0.05], [255, 0.7]]}
BODIES = [
    {"shading": {}},
    {"mode": "mip"},
    {"mode": "isosurface", "iso_value": 120, "shading": {},
     "light": {"direction": [0, 1, -1], "shadows": True}},
    {"quality": "interactive", "resolution_scale": 0.5, "samples_per_pixel": 2},
]


def data() -> np.ndarray:
    k, j, i = np.mgrid[0:16, 0:16, 0:16]
    return np.clip(255 * np.exp(-((i - 7.5) ** 2 + (j - 7) ** 2 + (k - 8) ** 2) / 30), 0,
                   255).astype(np.uint8)


def frames(client) -> list[tuple[np.ndarray, str]]:
    vid = upload_array(client, data()).json()["id"]
    out = []
    for extra in BODIES:
        r = client.post(f"/volumes/{vid}/render", json={"width": 37, "height": 29, "camera": CAM,
                                                       "transfer_function": TF, "format": "npy", **extra})
        assert r.status_code == 200, r.text
        out.append((np.load(io.BytesIO(r.content), allow_pickle=False), r.headers["x-render-variant"]))
    return out


def test_a_service_started_with_compute_marches_with_compute_shaders(tmp_path, monkeypatch):
    with TestClient(create_app(Settings(data_dir=tmp_path / "f", demo_volume=False))) as fragment:
        assert fragment.get("/healthz").json()["march"] == "fragment"
        expected = frames(fragment)
    monkeypatch.setenv("VOXCAST_MARCH", "compute")
    settings = Settings(data_dir=tmp_path / "c", demo_volume=False)  # read from the environment
    assert settings.march == "compute"
    with TestClient(create_app(settings)) as compute:
        health = compute.get("/healthz").json()
        assert health["status"] == "ok" and health["march"] == "compute"
        gl = compute.app.state.render.gl
        # the boot set compiled at start-up, as compute shaders (the rest follows between renders)
        assert gl.call(lambda ctx: (gl.state.march,
                                    all(d in gl.state.programs for d in boot_variants()))) == (
            "compute", True)
        got = frames(compute)
    for (want, want_name), (image, name) in zip(expected, got):
        assert "/compute" not in want_name and name == want_name + "/compute"
        assert want[..., 3].max() > 0.1, want_name  # a frame with something in it
        assert image.shape == want.shape
        assert np.abs(image.astype(np.float64) - want).max() <= 1e-6, name


def test_the_compute_path_says_it_cast_every_ray_of_a_refined_frame(tmp_path, monkeypatch):
    # error_target at reduced resolution: the fragment path casts the coarse frame then refines; the compute
    # path has no refine pass and casts every output pixel's ray, and X-Render-Size must say so
    body = {"width": 40, "height": 32, "camera": CAM, "transfer_function": TF, "format": "npy",
            "quality": "interactive", "resolution_scale": 0.5, "error_target": 1e-3}
    sizes = {}
    for march in ("fragment", "compute"):
        monkeypatch.setenv("VOXCAST_MARCH", march)
        with TestClient(create_app(Settings(data_dir=tmp_path / march, demo_volume=False))) as client:
            vid = upload_array(client, data()).json()["id"]
            r = client.post(f"/volumes/{vid}/render", json=body)
            assert r.status_code == 200, r.text
            sizes[march] = (r.headers["x-render-size"], r.headers["x-render-variant"])
    assert sizes["fragment"][0] == "20x16" and sizes["fragment"][1].endswith("/refined")
    assert sizes["compute"][0] == "40x32" and sizes["compute"][1].endswith("/compute")


def test_an_unknown_march_names_the_setting(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXCAST_MARCH", "vulkan")
    with pytest.raises(pydantic.ValidationError, match=r"march[\s\S]*'fragment' or 'compute'"):
        Settings(data_dir=tmp_path, demo_volume=False)
