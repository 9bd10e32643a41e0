"""POST /volumes/{id}/render over HTTP: formats, headers, orientation, determinism, limits, lifetimes."""

from __future__ import annotations

import io
import re

import blake3
import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from server.api.encode import quantise
from server.config import Settings
from server.errors import RendererBusy
from server.main import create_app
from tests.conftest import upload_array

pytestmark = pytest.mark.gl

N = 16
TF = {"color": [[0, 0.9, 0.5, 0.2]], "opacity": [[0, 0.1]]}
ORTHO_Z = {
    "position": [7.5, 7.5, 40],
    "target": [7.5, 7.5, 0],
    "up": [0, 1, 0],
    "projection": "orthographic",
    "ortho_height": 10.0,
}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("render-api"),
        demo_volume=False,
        max_image_pixels=128 * 128,
        max_samples_per_frame=2e7,
    )
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture(scope="module")
def constant_id(client):
    r = upload_array(client, np.full((N, N, N), 7, np.uint8))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def post(client, vid, **scene):
    body = {"width": 16, "height": 16, "camera": ORTHO_Z, "transfer_function": TF, **scene}
    return client.post(f"/volumes/{vid}/render", json=body)


def npy(resp) -> np.ndarray:
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"] == "application/x-npy"
    return np.load(io.BytesIO(resp.content), allow_pickle=False)


def test_npy_is_the_exact_float_frame(client, constant_id):
    img = npy(post(client, constant_id, format="npy", background=[0, 0, 1]))
    assert img.shape == (16, 16, 4) and img.dtype == np.float32
    T = 0.9**15  # every ray crosses the 15-unit depth
    np.testing.assert_allclose(img[8, 8], [0.9 * (1 - T), 0.5 * (1 - T), 0.2 * (1 - T) + T, 1 - T], atol=1e-5)


def test_headers_name_render_time_and_the_sample_distance_used(client):
    vid = upload_array(client, np.zeros((4, 5, 6), np.uint8), spacing=[1.0, 2.0, 0.8]).json()["id"]
    r = post(client, vid)
    assert r.status_code == 200, r.text
    assert re.match(r"render;dur=\d+(\.\d+)?", r.headers["server-timing"])
    assert float(r.headers["x-sample-distance"]) == pytest.approx(0.4)  # half the smallest spacing
    assert float(r.headers["x-sample-distance-max"]) == pytest.approx(0.4)  # one step: the same
    r = post(client, vid, sample_distance=0.25)
    assert float(r.headers["x-sample-distance"]) == 0.25  # never changed
    r = post(client, vid, sample_distance=0.25, error_target=1e-3, quality="interactive")
    assert float(r.headers["x-sample-distance"]) == float(r.headers["x-sample-distance-max"]) == 0.25


def test_error_target_reports_the_smallest_and_largest_step(client):
    k, j, i = (np.mgrid[0:64, 0:64, 0:64] - 31.5) / 32
    vid = upload_array(client, (200 * np.exp(-6 * (i**2 + j**2 + k**2))).astype(np.uint8)).json()["id"]
    tf = {"color": [[0, 1, 0.7, 0.5], [200, 1, 1, 1]], "opacity": [[0, 0], [40, 0], [120, 0.3], [200, 0.6]]}
    cam = {"position": [31.5, -140, 50], "target": [31.5, 31.5, 31.5], "up": [0, 0, 1]}
    r = post(client, vid, camera=cam, transfer_function=tf, error_target=1e-3, width=24, height=24)
    assert r.status_code == 200, r.text
    lo, hi = float(r.headers["x-sample-distance"]), float(r.headers["x-sample-distance-max"])
    assert lo < hi <= 8.0  # per-brick steps: the transparent corners at up to a brick's length
    assert (hi / lo) == 2 ** round(np.log2(hi / lo))  # on a ladder of powers of two
    assert r.headers["x-render-variant"].endswith("/adaptive")


def test_the_variant_that_ran_is_named_in_a_header(client, constant_id):
    variant = post(client, constant_id).headers["x-render-variant"]
    assert variant == "composite/emission_absorption/linear/corners"
    shaded = post(client, constant_id, shading={}, interpolation="nearest")
    assert shaded.headers["x-render-variant"] == "composite/emission_absorption/nearest/shaded/corners"
    assert post(client, constant_id, mode="mip").headers["x-render-variant"] == "mip/linear"
    iso = post(client, constant_id, mode="isosurface", iso_value=3, shading={})
    assert iso.headers["x-render-variant"] == "isosurface/linear/shaded/exact-values"  # 8-bit data


def test_resolution_scale_casts_fewer_rays_and_upscales_to_the_asked_size(client):
    i = np.arange(N, dtype=np.float32)[None, None, :] * np.ones((N, N, N), np.float32)  # v = i (world x)
    vid = upload_array(client, i).json()["id"]
    tf = {"color": [[0, 0, 0, 0], [15, 1, 1, 1]], "opacity": [[0, 1]]}
    cam = {**ORTHO_Z, "ortho_height": 8.0}  # 12.8 x 8 world units: the whole frame sees the ramp
    full = post(client, vid, camera=cam, transfer_function=tf, mode="mip", format="npy", width=64, height=40)
    low = post(client, vid, camera=cam, transfer_function=tf, mode="mip", format="npy", width=64, height=40,
               resolution_scale=0.25)
    assert full.headers["x-render-size"] == "64x40" and low.headers["x-render-size"] == "16x10"
    a, b = npy(full), npy(low)
    assert a.shape == b.shape == (40, 64, 4)
    # a linear image upscaled bilinearly is itself, away from the outer half low-resolution pixel
    np.testing.assert_allclose(b[:, 2:-2, :3], a[:, 2:-2, :3], atol=2e-5)
    assert np.abs(b[:, :2, 0] - a[:, :2, 0]).max() > 1e-3  # ... where the edge is clamped


def test_interactive_quality_doubles_the_default_step_and_halves_the_rays(client, constant_id):
    still = post(client, constant_id, width=30, height=21)
    inter = post(client, constant_id, width=30, height=21, quality="interactive")
    full_rays = post(client, constant_id, width=30, height=21, quality="interactive", resolution_scale=1)
    assert still.headers["x-render-size"] == full_rays.headers["x-render-size"] == "30x21"
    assert inter.headers["x-render-size"] == "15x11"
    assert float(inter.headers["x-sample-distance"]) == float(full_rays.headers["x-sample-distance"]) == (
        2 * float(still.headers["x-sample-distance"]))
    assert Image.open(io.BytesIO(inter.content)).size == (30, 21)


def test_row_zero_is_the_top(client):
    k = np.arange(N, dtype=np.float32)[:, None, None] * np.ones((N, N, N), np.float32)  # v = k (world z)
    vid = upload_array(client, k).json()["id"]
    cam = {
        "position": [7.5, -30, 7.5],
        "target": [7.5, 0, 7.5],
        "up": [0, 0, 1],
        "projection": "orthographic",
        "ortho_height": 15.0,
    }
    tf = {"color": [[0, 0, 0, 0], [15, 1, 1, 1]], "opacity": [[0, 1]]}
    img = npy(post(client, vid, camera=cam, transfer_function=tf, mode="mip", format="npy"))
    col = img[:, 8, 0]
    assert np.all(np.diff(col) < 0)  # brightest (highest z) at row 0
    y = 1 - 2 * (np.arange(16) + 0.5) / 16  # the contract's pixel y
    np.testing.assert_allclose(col, (7.5 + 7.5 * y) / 15, atol=1e-5)


@pytest.mark.parametrize("fmt, media", [("png", "image/png"), ("jpeg", "image/jpeg"), ("webp", "image/webp")])
def test_image_formats(client, constant_id, fmt, media):
    r = post(client, constant_id, format=fmt, width=20, height=12)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == media
    im = Image.open(io.BytesIO(r.content))
    assert im.size == (20, 12) and im.mode == "RGB"


def test_png_stores_round_255_clamp_of_the_frame(client, constant_id):
    frame = npy(post(client, constant_id, format="npy", background=[0.3, 0.6, 1.0]))
    png = np.asarray(
        Image.open(io.BytesIO(post(client, constant_id, format="png", background=[0.3, 0.6, 1.0]).content))
    )
    np.testing.assert_array_equal(png, quantise(frame))
    np.testing.assert_array_equal(quantise(np.array([[[0.5 / 255, 1.5 / 255, -1, 2]]])), [[[1, 2, 0]]])


def test_same_request_same_bytes_and_etag(client, constant_id):
    a = post(client, constant_id, samples_per_pixel=4, shading={})
    b = post(client, constant_id, samples_per_pixel=4, shading={})
    assert a.content == b.content and a.headers["etag"] == b.headers["etag"]
    c = client.post(
        f"/volumes/{constant_id}/render",
        headers={"If-None-Match": a.headers["etag"]},
        json={
            "width": 16,
            "height": 16,
            "camera": ORTHO_Z,
            "transfer_function": TF,
            "samples_per_pixel": 4,
            "shading": {},
        },
    )
    assert c.status_code == 304 and c.headers["etag"] == a.headers["etag"]


@pytest.mark.parametrize("fmt", ["npy", "png", "jpeg", "webp"])
def test_the_etag_is_the_hash_of_the_body_sent(client, constant_id, fmt):
    """The body goes out as its parts (the npy header, then the frame's memory): what arrives is one
    whole body of Content-Length bytes, the npy one exactly np.save's, and the ETag is its BLAKE3."""
    r = post(client, constant_id, format=fmt, width=24, height=20)
    assert r.status_code == 200, r.text
    assert int(r.headers["content-length"]) == len(r.content)
    assert r.headers["etag"] == '"' + blake3.blake3(r.content).hexdigest(length=16) + '"'
    if fmt == "npy":
        buf = io.BytesIO()
        np.save(buf, npy(r), allow_pickle=False)
        assert buf.getvalue() == r.content
    other = post(client, constant_id, format=fmt, width=24, height=20, background=[0.2, 0.4, 0.6])
    assert other.content != r.content and other.headers["etag"] != r.headers["etag"]


@pytest.mark.parametrize(
    "change, words",
    [
        ({"camera": {**ORTHO_Z, "up": [0, 0, 5]}}, ["camera.up", "parallel"]),
        ({"camera": {**ORTHO_Z, "target": ORTHO_Z["position"]}}, ["camera.position"]),
        ({"sample_distance": 0.001}, ["sample_distance", "max_samples_per_ray", "20000"]),
        ({"width": 200, "height": 100}, ["width * height", "max_image_pixels", "16384"]),
        (
            {"width": 128, "height": 128, "sample_distance": 0.01},
            ["max_samples_per_frame", "samples_per_pixel"],
        ),
        ({"mode": "isosurface"}, ["iso_value"]),
        ({"samples_per_pixel": 65}, ["samples_per_pixel"]),
        ({"sample_distance": 0}, ["sample_distance"]),
    ],
)
def test_limits_are_422_naming_the_field(client, constant_id, change, words):
    r = post(client, constant_id, **change)
    assert r.status_code == 422, r.text
    for w in words:
        assert w in r.json()["detail"], (w, r.json()["detail"])


def test_bad_json_and_unknown_volume(client, constant_id):
    r = client.post(
        f"/volumes/{constant_id}/render", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert r.status_code == 422
    assert post(client, "0123456789abcdef").status_code == 404


def test_busy_renderer_is_503_with_retry_after(client, constant_id, monkeypatch):
    def busy(fn):
        raise RendererBusy("the renderer is busy (8 renders waiting); retry shortly")

    monkeypatch.setattr(client.app.state.render.gl, "submit", busy)
    r = post(client, constant_id)
    assert r.status_code == 503 and r.headers["retry-after"] == "1"


def test_delete_releases_the_texture(client):
    vid = upload_array(client, np.ones((N, N, N), np.int16)).json()["id"]
    assert post(client, vid).status_code == 200
    gl = client.app.state.render.gl
    renderer = gl.state
    assert gl.call(lambda ctx: vid in renderer.textures)
    assert client.delete(f"/volumes/{vid}").status_code == 204
    assert not gl.call(lambda ctx: vid in renderer.textures)  # the release ran before this call
    assert gl.call(lambda ctx: ctx.error) == "GL_NO_ERROR"


def test_default_sample_distance_fits_the_per_ray_limit(tmp_path):
    settings = Settings(data_dir=tmp_path / "d", demo_volume=False, max_samples_per_ray=11)
    with TestClient(create_app(settings)) as c:
        vid = upload_array(c, np.zeros((N, N, N), np.uint8)).json()["id"]
        r = post(c, vid)
        assert r.status_code == 200, r.text
        diag = 15 * np.sqrt(3)
        assert float(r.headers["x-sample-distance"]) == pytest.approx(diag / 10, rel=1e-9)  # not 0.5
        r = post(c, vid, sample_distance=0.5)  # given: refused, never changed
        assert r.status_code == 422 and "max_samples_per_ray" in r.json()["detail"]


def test_frame_limit_counts_only_pixels_the_volume_covers(client, constant_id):
    # the same size and step as the refused case above, but the volume covers ~1/25 of the image
    far = {**ORTHO_Z, "ortho_height": 50.0}
    assert (
        post(client, constant_id, width=128, height=128, sample_distance=0.01, camera=far).status_code == 200
    )
    r = post(client, constant_id, width=128, height=128, sample_distance=0.01)
    assert r.status_code == 422 and "pixels covered by the volume" in r.json()["detail"]


def test_renders_continue_on_a_rebuilt_context_after_a_gl_fault(client, constant_id):
    from server.errors import RendererUnavailable
    from server.render.gl_thread import GLFault

    gl = client.app.state.render.gl
    before = gl.state
    assert post(client, constant_id).status_code == 200

    def fault(ctx):
        raise GLFault("simulated")

    with pytest.raises(RendererUnavailable):
        gl.call(fault)
    assert gl.state is not None and gl.state is not before  # a new renderer for the new context
    assert gl.call(lambda ctx: len(gl.state.programs)) >= 20  # compiled again
    r = post(client, constant_id, format="npy")
    assert r.status_code == 200, r.text
    assert 'voxcast_gpu_texture_bytes' in client.get('/metrics').text  # read from the live renderer
    assert gl.call(lambda ctx: ctx.error) == "GL_NO_ERROR"


def test_a_shader_bug_fails_the_boot(tmp_path, monkeypatch):
    from server.errors import RendererUnavailable
    from server.render import programs

    real = programs.load

    def broken(entry, defines=None, **kw):
        if entry == "raycast.frag" and defines and defines.get("MODE") == "MODE_MINIP":
            src = real(entry, defines, **kw)
            return type(src)(src.text.replace("void main() {", "void main() { undefined_thing;"), src.files)
        return real(entry, defines, **kw)

    monkeypatch.setattr(programs, "load", broken)
    settings = Settings(data_dir=tmp_path / "d", demo_volume=False)
    boot = TestClient(create_app(settings))
    with pytest.raises(RendererUnavailable, match=r"ShaderError[\s\S]*shaders/raycast\.frag:\d+"), boot:
        pass


def test_a_cropped_render_draws_the_clip_variant_and_removes_what_is_outside(client):
    vid = upload_array(client, np.full((8, 8, 8), 200, np.uint8)).json()["id"]
    base = {"width": 16, "height": 16, "format": "npy",
            "camera": {"position": [3.5, 3.5, -30], "target": [3.5, 3.5, 3.5], "up": [0, 1, 0],
                       "fov_deg": 20},
            "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.5]]}}
    whole = client.post(f"/volumes/{vid}/render", json=base)
    cropped = client.post(f"/volumes/{vid}/render",
                          json={**base, "crop": {"min": [0, 0, 0], "max": [3, 7, 7]}})
    assert cropped.status_code == 200, cropped.text
    assert "clip" in cropped.headers["x-render-variant"] and "clip" not in whole.headers["x-render-variant"]
    a_whole = np.load(io.BytesIO(whole.content))[..., 3]
    a_crop = np.load(io.BytesIO(cropped.content))[..., 3]
    assert (a_crop > 0).sum() < (a_whole > 0).sum()  # the columns outside the crop are gone


def test_a_lit_render_draws_the_light_variant_and_moves_the_highlight(client):
    k, j, i = np.mgrid[0:8, 0:8, 0:8]
    vid = upload_array(client, (20 * i + 10 * k).astype(np.uint8)).json()["id"]  # a plane-like field
    cam = {"position": [3.5, 3.5, -30], "target": [3.5, 3.5, 3.5], "up": [0, 1, 0], "fov_deg": 20}
    base = {"width": 16, "height": 16, "format": "npy", "shading": {"specular": 0.8, "shininess": 4},
            "camera": cam, "transfer_function": {"color": [[0, 0.5, 0.5, 0.5]], "opacity": [[0, 0.5]]}}
    head = client.post(f"/volumes/{vid}/render", json=base)
    lit = client.post(f"/volumes/{vid}/render", json={**base, "light": {"direction": [-1, 0, 0.2]}})
    assert lit.status_code == 200, lit.text
    assert "light" in lit.headers["x-render-variant"] and "light" not in head.headers["x-render-variant"]
    assert np.abs(np.load(io.BytesIO(lit.content)) - np.load(io.BytesIO(head.content))).max() > 0.05


@pytest.mark.parametrize(
    "change, words",
    [
        ({"light": {"direction": [0, 0, 0]}}, ["light.direction", "non-zero"]),
        ({"light": {"direction": [1, 0]}}, ["light", "direction"]),
        ({"light": {"direction": [1, 0, 0], "shadows": True}}, ["light.shadows", "shading"]),
        ({"light": {"direction": [1, 0, 0], "shadows": True}, "mode": "isosurface", "iso_value": 1},
         ["light.shadows", "shading"]),
    ],
)
def test_bad_lights_are_422_naming_the_field(client, constant_id, change, words):
    r = post(client, constant_id, **change)
    assert r.status_code == 422, r.text
    detail = str(r.json()["detail"])
    for w in words:
        assert w in detail, (w, detail)


def test_shadows_render_and_darken_what_the_light_cannot_reach(client):
    k, j, i = np.mgrid[0:8, 0:8, 0:8]
    vid = upload_array(client, (20 * i + 10 * k).astype(np.uint8)).json()["id"]
    cam = {"position": [3.5, 3.5, -30], "target": [3.5, 3.5, 3.5], "up": [0, 1, 0], "fov_deg": 20}
    base = {"width": 16, "height": 16, "format": "npy", "shading": {}, "camera": cam,
            "transfer_function": {"color": [[0, 0.5, 0.5, 0.5]], "opacity": [[0, 0.5]]},
            "light": {"direction": [0, 0, 1]}}  # from behind the camera, through the whole depth
    shadowed = {**base, "light": {"direction": [0, 0, 1], "shadows": True}}
    dark = client.post(f"/volumes/{vid}/render", json=shadowed)
    assert dark.status_code == 200, dark.text
    assert dark.headers["x-render-variant"].endswith("/light/shadows")
    # a shadowed composite's default step is a quarter voxel (docs/api.md); compare at the same step
    assert float(dark.headers["x-sample-distance"]) == 0.25
    assert float(client.post(f"/volumes/{vid}/render", json=base).headers["x-sample-distance"]) == 0.5
    lit = client.post(f"/volumes/{vid}/render", json={**base, "sample_distance": 0.25})
    a, b = np.load(io.BytesIO(lit.content)), np.load(io.BytesIO(dark.content))
    assert np.all(b[..., :3] <= a[..., :3] + 1e-6) and (a - b)[..., :3].max() > 0.05
    np.testing.assert_array_equal(a[..., 3], b[..., 3])  # shadows change colour, not opacity


def test_a_light_with_shadows_is_ignored_in_modes_without_shading(client, constant_id):
    r = post(client, constant_id, mode="mip", light={"direction": [1, 0, 0], "shadows": True})
    assert r.status_code == 200, r.text


def test_shadow_samples_count_towards_their_own_frame_limit(tmp_path):
    """A shadowed frame's shadow rays (one per shaded sample) are counted against
    max_shadow_samples_per_frame: over it the service first drops a shadowed composite's finer default step,
    then answers 422 naming the limit and what to lower; unshadowed frames are not affected."""
    settings = Settings(data_dir=tmp_path, demo_volume=False, max_image_pixels=128 * 128,
                        max_samples_per_frame=2e7, max_shadow_samples_per_frame=1e6)
    with TestClient(create_app(settings)) as c:
        vid = upload_array(c, np.full((N, N, N), 7, np.uint8)).json()["id"]
        lit = {"shading": {}, "light": {"direction": [0, 0, -1]}}
        shadowed = {"shading": {}, "light": {"direction": [0, 0, -1], "shadows": True}}
        # 16x16: 256 rays of 105 samples (a quarter voxel through the 26-unit diagonal), each casting 53
        # shadow samples (half a voxel): 1.4e6, over; at the plain half-voxel step 256 * 53 * 53 = 7.2e5
        r = post(c, vid, **shadowed)
        assert r.status_code == 200, r.text
        assert float(r.headers["x-sample-distance"]) == 0.5
        r = post(c, vid, **shadowed, sample_distance=0.25)  # an explicit step is honoured, or refused
        assert r.status_code == 422, r.text
        detail = r.json()["detail"]
        for w in ["light.shadows", "max_shadow_samples_per_frame", "256", "105 * 53", "samples_per_pixel",
                  "sample_distance"]:
            assert w in detail, (w, detail)
        r = post(c, vid, **shadowed, width=32, height=32)  # 1024 * 53 * 53 = 2.9e6 even at the plain step
        assert r.status_code == 422 and "max_shadow_samples_per_frame" in r.json()["detail"], r.text
        assert post(c, vid, **lit, width=32, height=32).status_code == 200  # no shadow rays, no count
        iso = {"mode": "isosurface", "iso_value": 3, **shadowed}  # one shadow ray per pixel ray
        assert post(c, vid, **iso, width=32, height=32).status_code == 200
        # the light volume counts its build instead: 31^3 texels (twice as fine) * 53 samples = 1.6e6, over
        r = post(c, vid, **shadowed, shadow_method="volume")
        assert r.status_code == 422 and "shadow_method 'volume'" in r.json()["detail"], r.text
        assert "29791 * 53" in r.json()["detail"] and "max_shadow_samples_per_frame" in r.json()["detail"]


def test_shadow_method_volume_renders_through_the_light_volume(client, constant_id):
    shadowed = {"shading": {}, "light": {"direction": [0, 0, -1], "shadows": True}, "format": "npy"}
    r = post(client, constant_id, **shadowed, shadow_method="volume")
    assert r.status_code == 200, r.text
    assert r.headers["x-render-variant"].endswith("/light/shadows/light-volume")
    a, b = npy(r), npy(post(client, constant_id, **shadowed))
    assert np.abs(a - b).max() <= 2e-2  # a constant medium: the volume and the rays agree
    assert post(client, constant_id, **shadowed, shadow_method="cone").status_code == 422
