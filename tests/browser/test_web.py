"""The web client in Chromium against a real service: frames, TF editing, modes, camera, slices, upload.

Every test loads the page fresh on the module's service (demo head, frames capped at 256 px). Frames are
compared as the PNG bytes the page shows: the service gives the same bytes for the same request, so any
difference is a real change of the picture.
"""

from __future__ import annotations

import io
import json
import math
import re

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.browser.helpers import RenderLog, drag, frame_bytes, frame_image, wait_still
from tests.conftest import npy_bytes, sphere_grid

pytestmark = pytest.mark.browser


def test_page_shows_a_frame_of_the_demo_volume(page):
    log = RenderLog(page)
    wait_still(page)
    img = frame_image(page)
    assert max(img.shape[:2]) <= 256
    assert img.std() > 5, "the frame is blank"
    assert re.fullmatch(r"\d+ ms", page.inner_text("[data-testid=render-time]"))
    assert "181 × 217 × 181" in page.inner_text("#meta")
    assert page.locator("[data-testid=volume-select] option").count() == 1
    # Default camera: frames the world box from anterior (+y) towards its centre, up = +z.
    cam = log.bodies[0]["camera"]
    assert cam["up"] == [0, 0, 1]
    assert cam["target"] == pytest.approx([0.0, -17.0, 19.0])  # centre of origin + [0, n-1] * spacing
    assert cam["position"][0] == pytest.approx(0.0) and cam["position"][2] == pytest.approx(19.0)
    assert cam["position"][1] > cam["target"][1] + 100
    assert log.bodies[-1]["format"] == "png"
    assert page.errors == []


def test_dragging_an_opacity_point_changes_the_frame(page):
    v0 = wait_still(page)
    before = frame_bytes(page)
    log = RenderLog(page)
    points = page.locator("[data-testid=tf-editor] .tf-point")
    n = points.count()
    assert n >= 3
    box = points.nth(n - 2).bounding_box()
    drag(page, box["x"] + box["width"] / 2, box["y"] + box["height"] / 2, 0, -70, steps=30, pause=0.04)
    wait_still(page, v0)
    assert frame_bytes(page) != before
    formats = [b["format"] for b in log.bodies]
    assert "jpeg" in formats, "no interactive frame while dragging"
    assert formats[-1] == "png"
    assert log.max_in_flight == 1
    alphas = [a for _, a in log.bodies[-1]["transfer_function"]["opacity"]]
    assert max(alphas) > 0.5  # MR default's point at 0.25 was dragged up
    assert page.errors == []


def test_switching_to_mip(page):
    v0 = wait_still(page)
    before = frame_bytes(page)
    log = RenderLog(page)
    page.select_option("[data-testid=mode]", "mip")
    wait_still(page, v0)
    assert log.bodies[-1]["mode"] == "mip"
    assert log.bodies[-1]["shading"] is None  # MIP ignores shading; the page does not send it
    assert frame_bytes(page) != before


def test_orbit_drops_stale_states_and_refines(page):
    v0 = wait_still(page)
    log = RenderLog(page)
    box = page.locator("#viewport").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    # moves with no pause between them: faster than any frame, so states arrive while one is in flight
    # (with 20 ms pauses an idle machine answered every interactive frame in time and nothing was stale)
    drag(page, cx, cy, 200, 40, steps=40, pause=0.0)
    v1 = wait_still(page, v0)
    assert log.max_in_flight == 1, "more than one render request in flight"
    assert len(log.bodies) < 40, "every pointer move was sent: stale states are not being dropped"
    assert v1 >= v0 + 40  # every move bumped the state version, even the ones never sent
    last = log.bodies[-1]
    assert last["format"] == "png" and "quality" not in last and "resolution_scale" not in last
    interactive = [(b, size) for b, size in log.answered if b["format"] == "jpeg"]
    # Interactive frames leave the policy to the service: the still's size and step fields, plus
    # `quality: "interactive"` and the page's adaptive resolution_scale; X-Render-Size says the service
    # cast fewer rays and upscaled them.
    assert interactive
    for body, size in interactive:
        assert body["quality"] == "interactive"
        assert (body["width"], body["height"]) == (last["width"], last["height"])
        assert body["sample_distance"] == last["sample_distance"]
        s = body["resolution_scale"]
        assert 0.125 <= s <= 1
        assert size == f"{math.ceil(body['width'] * s - 1e-9)}x{math.ceil(body['height'] * s - 1e-9)}"
    assert any(size != f"{b['width']}x{b['height']}" for b, size in interactive), "every frame cast full size"
    assert last["camera"]["position"][0] != pytest.approx(0.0)  # the eye moved round
    pan = RenderLog(page)
    page.keyboard.down("Shift")
    drag(page, cx, cy, 40, 25, steps=8)
    page.keyboard.up("Shift")
    wait_still(page, v1)
    moved = np.subtract(pan.bodies[-1]["camera"]["target"], last["camera"]["target"])
    assert np.linalg.norm(moved) > 1.0, "shift-drag did not pan"


def test_a_still_in_flight_is_aborted_when_interaction_resumes(page):
    """A drag that starts while a still is in flight aborts it. The still can win the race (its answer
    arrives between the check that it is in flight and the drag's first move, seen once under CI load):
    then the premise did not hold, and the scene is tried again, at most three times."""
    v0 = wait_still(page)
    box = page.locator("#viewport").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    for _ in range(3):
        log = RenderLog(page)
        page.mouse.move(cx, cy)
        page.mouse.wheel(0, -120)  # one change: an interactive frame, then a still once quiet
        page.wait_for_function(
            "() => document.querySelector('#viewport').dataset.busy && "
            "window.voxcast.viewer.scheduler.current?.quality === 'still'"
        )
        drag(page, cx, cy, 30, 0, steps=5, pause=0.01)
        v0 = wait_still(page, v0)
        sent = [i for i, (what, fmt) in enumerate(log.events) if what == "sent"]
        still = next(i for i in sent if log.events[i][1] == "png")
        after = next((i for i in sent if i > still), len(log.events))  # the drag's first request
        if ("answered", "png") not in log.events[still:after]:
            break  # the still was in flight when the drag began
    # (No in-flight count here: the browser reports the aborted request's end after the next one began.)
    assert [b["format"] for b in log.failed] == ["png"], "the stale still was not aborted"
    assert log.bodies[-1]["format"] == "png"


def test_tf_editor_add_delete_colour_and_presets(page):
    v0 = wait_still(page)
    points = page.locator("[data-testid=tf-editor] .tf-point")
    n0 = points.count()
    box = page.locator("[data-testid=tf-editor] svg").bounding_box()
    page.mouse.click(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.3)
    assert points.count() == n0 + 1
    page.keyboard.press("Delete")
    assert points.count() == n0
    p = points.nth(2).bounding_box()
    page.mouse.dblclick(p["x"] + p["width"] / 2, p["y"] + p["height"] / 2)
    assert points.count() == n0 - 1
    stops = page.locator(".tf-stop")
    s0 = stops.count()
    bar = page.locator("#tf-bar").bounding_box()
    page.mouse.click(bar["x"] + bar["width"] * 0.7, bar["y"] + bar["height"] / 2)
    assert stops.count() == s0 + 1
    # A click on a stop arms the colour picker for it; picking a colour changes that stop.
    page.evaluate("""() => { const t = window.voxcast.tf; t.pickColour(1);
                      const p = document.getElementById('tf-picker'); p.value = '#00ff00';
                      p.dispatchEvent(new Event('input')); }""")
    assert page.evaluate("window.voxcast.tf.getTF().color[1]")[1:] == [0, 1, 0]
    wait_still(page, v0)
    page.select_option("#preset", "mip.json")
    assert page.input_value("[data-testid=mode]") == "mip"
    tf = page.evaluate("window.voxcast.tf.getTF()")
    assert tf["color"][0][0] == 0 and tf["color"][-1][0] == 254  # built for the demo's range 0..254
    urls: list[str] = []
    page.on("request", lambda r: "/reslice?" in r.url and urls.append(r.url))
    page.check("#threshold-on")
    page.wait_for_function("() => document.querySelector('#threshold-out').textContent !== ''")
    page.wait_for_timeout(300)
    assert any("threshold=" in u for u in urls)
    assert page.errors == []


def test_touch_orbit_and_pinch(page):
    v0 = wait_still(page)
    cdp = page.context.new_cdp_session(page)
    b = page.locator("#viewport").bounding_box()
    cx, cy = b["x"] + b["width"] / 2, b["y"] + b["height"] / 2
    cam = "window.voxcast.viewer.camera"
    az0, d0 = page.evaluate(f"[{cam}.azimuth, {cam}.distance]")

    def touch(kind, pts):
        cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": pts})

    touch("touchStart", [{"x": cx, "y": cy}])
    for k in range(1, 10):
        touch("touchMove", [{"x": cx + 10 * k, "y": cy}])
    touch("touchEnd", [])
    assert page.evaluate(f"{cam}.azimuth") < az0 - 10
    touch("touchStart", [{"x": cx - 20, "y": cy, "id": 1}, {"x": cx + 20, "y": cy, "id": 2}])
    for k in range(1, 10):
        touch(
            "touchMove", [{"x": cx - 20 - 6 * k, "y": cy, "id": 1}, {"x": cx + 20 + 6 * k, "y": cy, "id": 2}]
        )
    touch("touchEnd", [])
    assert page.evaluate(f"{cam}.distance") < 0.5 * d0  # fingers spread: closer
    wait_still(page, v0)


def test_copied_scene_reproduces_the_frame(page, service):
    wait_still(page)
    shown = frame_bytes(page)
    page.click("#copy-scene")
    page.wait_for_function("() => !!window.lastCopiedScene")
    req = json.loads(page.evaluate("window.lastCopiedScene"))
    resp = httpx.post(service.url + req["path"], json=req["scene"], timeout=60.0)
    assert resp.status_code == 200, resp.text
    assert resp.content == shown


def test_moving_a_slice_and_window_level(page):
    wait_still(page)
    slider = page.locator("[data-testid=slice-axial-index]")
    assert slider.get_attribute("max") == "180"  # z spans 180 mm at the demo's 1 mm pixel size
    urls: list[str] = []
    page.on("request", lambda r: "/reslice?" in r.url and urls.append(r.url))
    slider.focus()
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    page.wait_for_function(
        "() => document.querySelector('[data-testid=slice-axial] .slice-pos').textContent.startsWith('93 /')"
    )
    # grid position 93 along z: 93 pixel sizes (1 mm, the smallest spacing) above the box's lowest z
    meta = page.evaluate("window.voxcast.volume")
    n = np.array(meta["dims"]) - 1
    corners = [
        np.array(meta["origin"]) + np.array(meta["direction"]) @ (np.array(meta["spacing"]) * [a, b, c])
        for a in (0, n[0])
        for b in (0, n[1])
        for c in (0, n[2])
    ]
    z = min(p[2] for p in corners) + 93
    assert any("plane=axial" in u and f"position={z:g}&" in u for u in urls), (z, urls)
    # the ends of the box are valid planes too (the page keeps them a hair inside the service's box)
    for key, first in (("End", "180 /"), ("Home", "0 /")):
        slider.press(key)
        page.wait_for_function(
            """(first) => { const s = window.voxcast.slices; const v = s.views[0];
                 return v.el.querySelector('.slice-pos').textContent.startsWith(first)
                   && !v.scheduler.current && s.nextJob(v) === null && v.failedKey === null; }""",
            arg=first,
        )
    assert page.locator("#upload-status.error").count() == 0
    canvas = page.locator("[data-testid=slice-coronal] canvas")
    b = canvas.bounding_box()
    drag(page, b["x"] + b["width"] * 0.3, b["y"] + b["height"] / 2, 60, -20, steps=6)
    page.wait_for_function("() => document.querySelector('[data-testid=wl-window]').value !== '254'")
    assert any("plane=coronal" in u and "window=254" not in u for u in urls[-6:])
    # typed window/level and the CT window presets (mapped onto the demo's 0..254 range: not CT)
    page.fill("[data-testid=wl-window]", "100")
    page.fill("[data-testid=wl-level]", "60")
    page.press("[data-testid=wl-level]", "Enter")
    page.wait_for_timeout(100)
    assert page.evaluate("window.voxcast.slices.wl") == {"window": 100, "level": 60}
    page.select_option("[data-testid=window-preset]", "brain")
    wl = page.evaluate("window.voxcast.slices.wl")
    k = 254 / 4095
    assert wl["window"] == pytest.approx(80 * k) and wl["level"] == pytest.approx((40 + 1024) * k)
    assert page.input_value("[data-testid=wl-window]") == str(float(f"{80 * k:.5g}"))


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_overlay_projection_agrees_with_the_renderer(page, service, projection):
    """The slice outlines are drawn with geometry.js; the box they project must be the box the
    service renders."""
    arr = np.full((10, 20, 30), 200, np.uint8)
    c, s = np.cos(0.4), np.sin(0.4)
    direction = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    meta = httpx.post(
        service.url + "/volumes",
        files={"file": ("box.npy", npy_bytes(arr))},
        data={"spacing": "[2, 1, 1.5]", "origin": "[5, -3, 2]", "direction": json.dumps(direction)},
    ).json()
    try:
        w, h = 200, 150
        cam = {
            "position": [60, 80, 40],
            "target": [20, 5, 8],
            "up": [0, 0, 1],
            "projection": projection,
            "fov_deg": 40,
            "ortho_height": 60,
        }
        scene = {
            "width": w,
            "height": h,
            "camera": cam,
            "mode": "mip",
            "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 1]]},
        }
        resp = httpx.post(service.url + f"/volumes/{meta['id']}/render", json=scene, timeout=60.0)
        assert resp.status_code == 200, resp.text
        mask = np.asarray(Image.open(io.BytesIO(resp.content)).convert("L")) > 128
        rows, cols = np.nonzero(mask)
        pts = page.evaluate(
            """async ([meta, cam, w, h]) => { const g = await import('/js/geometry.js');
                 return g.worldCorners(meta).map((p) => g.projectToFrame(cam, p, w, h)); }""",
            [meta, cam, w, h],
        )
        u = [p["u"] for p in pts]
        v = [p["v"] for p in pts]
        # Pixel edges of the rendered silhouette vs the projected corners, within a pixel
        # (clipped to the frame).
        assert cols.min() == pytest.approx(max(0, min(u)), abs=1.0)
        assert cols.max() + 1 == pytest.approx(min(w, max(u)), abs=1.0)
        assert rows.min() == pytest.approx(max(0, min(v)), abs=1.0)
        assert rows.max() + 1 == pytest.approx(min(h, max(v)), abs=1.0)
    finally:
        httpx.delete(service.url + f"/volumes/{meta['id']}")


def test_upload_lists_the_new_volume(page):
    wait_still(page)
    listed = page.locator("[data-testid=volume-select] option").count()
    data = npy_bytes(sphere_grid(24, 9.0, 200))
    page.set_input_files(
        "[data-testid=upload]",
        files=[{"name": "tiny-sphere.npy", "mimeType": "application/octet-stream", "buffer": data}],
    )
    page.wait_for_function(
        """() => { const s = document.querySelector('[data-testid=volume-select]');
             return s.selectedOptions.length
               && s.selectedOptions[0].textContent.includes('tiny-sphere.npy'); }""",
        timeout=30_000,
    )
    assert page.locator("[data-testid=volume-select] option").count() == listed + 1
    assert "24 × 24 × 24" in page.inner_text("#meta")
    wait_still(page)
    assert frame_image(page).std() > 1  # the sphere, not an empty frame


def test_refused_upload_shows_the_service_detail(page, service):
    wait_still(page)
    bad = b"this is not a numpy file"
    expected = httpx.post(service.url + "/volumes", files={"file": ("broken.npy", bad)}).json()["detail"]
    # Dropped on the drop zone this time (the file input path is covered above).
    drop = page.evaluate_handle(
        """(text) => { const dt = new DataTransfer();
             dt.items.add(new File([text], 'broken.npy')); return dt; }""",
        bad.decode(),
    )
    page.dispatch_event("#dropzone", "drop", {"dataTransfer": drop})
    page.wait_for_selector("#upload-status.error")
    assert expected in page.inner_text("#upload-status")


# Transfer functions with steps AT the constant volume's value (100): the contract takes the LAST point's
# value there. Each: (colour list, opacity list).
STEP_TFS = [
    ([[0, 1, 0, 0], [100, 1, 0, 0], [100, 0, 1, 0], [254, 0, 0, 1]], [[0, 1]]),  # colour step: green
    (
        [[0, 1, 0, 0], [100, 1, 0, 0], [100, 0.5, 0.5, 0.5], [100, 0, 0, 1], [200, 1, 1, 1]],
        [[0, 1]],
    ),  # run of 3
    ([[0, 0, 0, 0], [100, 1, 0, 0], [100, 0, 0, 1]], [[0, 1]]),  # a step as the last points
    ([[0, 1, 1, 1]], [[0, 0.2], [100, 0.2], [100, 0.9]]),  # opacity step up
    ([[0, 1, 0.6, 0.2]], [[0, 1], [100, 1], [100, 0.3], [254, 0.3]]),  # opacity step down
    ([[50, 0, 0, 0], [150, 1, 0.5, 0]], [[0, 1]]),  # no step: linear, halfway
    ([[120, 0.2, 0.4, 0.6], [200, 1, 1, 1]], [[150, 0.7], [200, 1]]),  # below the first points: constant
]


def test_page_tf_evaluation_matches_the_renderer_at_steps(page, service):
    """What the editor draws is what the service renders: tf.js against MIP frames of a constant volume.

    MIP's pixel is alpha(m) c(m) over a black background, m = 100 everywhere inside the cube, so the
    frame's centre pixel is the service's TF at exactly 100."""
    wait_still(page)
    meta = httpx.post(
        service.url + "/volumes", files={"file": ("const.npy", npy_bytes(np.full((4, 4, 4), 100, np.uint8)))}
    ).json()
    try:
        cam = {
            "position": [1.5, -50, 1.5],
            "target": [1.5, 1.5, 1.5],
            "up": [0, 0, 1],
            "projection": "orthographic",
            "ortho_height": 4,
        }
        for color, opacity in STEP_TFS:
            tf = {"color": color, "opacity": opacity}
            scene = {
                "width": 16,
                "height": 16,
                "camera": cam,
                "mode": "mip",
                "interpolation": "nearest",
                "transfer_function": tf,
            }
            resp = httpx.post(service.url + f"/volumes/{meta['id']}/render", json=scene, timeout=60.0)
            assert resp.status_code == 200, resp.text
            served = np.asarray(Image.open(io.BytesIO(resp.content)).convert("RGB"))[8, 8].astype(int)
            rgb, alpha = page.evaluate(
                """async ([tf]) => { const t = await import('/js/tf.js');
                     return [t.colourAt(tf.color, 100), t.opacityAt(tf.opacity, 100)]; }""",
                [tf],
            )
            expected = np.round(255 * alpha * np.asarray(rgb))
            assert np.abs(served - expected).max() <= 1, (tf, served, expected)
        # The editor draws with the same evaluation: a point at the step takes the colour above it.
        color, _ = STEP_TFS[0]
        fill = page.evaluate(
            """([color]) => { const t = window.voxcast.tf;
                 t.setTF({color, opacity: [[0, 0.5], [100, 0.5], [254, 0.5]], unit_distance: 1});
                 return document.querySelectorAll('[data-testid=tf-editor] .tf-point')[1]
                   .getAttribute('fill'); }""",
            [color],
        )
        assert fill == "#00ff00"
    finally:
        httpx.delete(service.url + f"/volumes/{meta['id']}")


def test_interactive_resolution_scale_adapts_towards_the_frame_time_target(page):
    """The page's one policy knob: resolution_scale follows sqrt(target / time), x1.25 up or x0.8 down at
    most per frame."""
    got = page.evaluate(
        """async () => { const v = await import('/js/viewer.js');
             return [v.nextScale(0.5, 100), v.nextScale(0.5, 400), v.nextScale(0.5, 64), v.nextScale(0.5, 10),
                     v.nextScale(0.13, 1000), v.nextScale(0.9, 10), v.nextScale(0.5, null)]; }"""
    )
    assert got == [0.5, 0.4, 0.625, 0.625, 0.125, 1, 0.5]
