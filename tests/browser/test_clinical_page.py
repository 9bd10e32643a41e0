"""The page's crop box, clip planes, segments panel, gradient-opacity curve and picking, in Chromium.

Each control must put its Scene field in the render request and change the frame the way the field says
(a crop removes what lies outside it, a hidden segment's colour disappears), and undoing it must give back
the very same bytes (the service answers the same request with the same bytes).
"""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from tests.browser.helpers import RenderLog, frame_bytes, frame_image, wait_still
from tests.conftest import npy_bytes

pytestmark = pytest.mark.browser


def set_range(page, testid: str, value: float) -> None:
    page.eval_on_selector(f"[data-testid={testid}]",
                          "(el, v) => { el.value = String(v); el.dispatchEvent(new Event('input', {bubbles: "
                          "true})); }",
                          value)


def lit(img: np.ndarray) -> int:
    return int((img.max(axis=2) > 20).sum())


def test_crop_sliders_reset_and_crop_to_view(page):
    v = wait_still(page)
    before, log = frame_bytes(page), RenderLog(page)
    lit_before = lit(frame_image(page))
    set_range(page, "crop-i-max", 90)  # keep x <= 0 of the demo head (i = 90 is x = 0)
    v = wait_still(page, v)
    assert log.bodies[-1]["crop"] == {"min": [0, 0, 0], "max": [90, 216, 180]}
    assert 0 < lit(frame_image(page)) < lit_before  # the half outside the crop is gone
    page.click("[data-testid=crop-reset]")
    v = wait_still(page, v)
    assert "crop" not in log.bodies[-1] and frame_bytes(page) == before
    page.click("[data-testid=crop-visible]")  # the default view shows the whole head: nothing to crop
    page.wait_for_timeout(300)
    assert "crop" not in log.bodies[-1]
    assert page.errors == []


def test_crop_to_view_of_a_zoomed_view_crops_what_is_out_of_view_and_keeps_the_frame(page):
    v = wait_still(page)
    log = RenderLog(page)
    page.evaluate("window.voxcast.viewer.camera.zoom(0.18); window.voxcast.viewer.changed()")
    v = wait_still(page, v)
    zoomed = frame_image(page).astype(float)
    dims = page.evaluate("window.voxcast.volume.dims")
    page.click("[data-testid=crop-visible]")
    v = wait_still(page, v)
    crop = log.bodies[-1]["crop"]
    n = [d - 1 for d in dims]
    # the view shows the middle of the head: the box is smaller than the volume on some axis ...
    assert any(lo > 0 or hi < top for lo, hi, top in zip(crop["min"], crop["max"], n, strict=True)), crop
    cropped = frame_image(page).astype(float)
    # ... and nothing in view is lost (the march's samples start at the crop's face: float noise only)
    assert np.abs(cropped - zoomed).mean() < 1.0 and abs(lit(cropped) - lit(zoomed)) <= 0.01 * lit(zoomed)
    assert page.errors == []


def test_a_clip_plane_through_the_slice_flips_follows_and_toggles(page):
    v = wait_still(page)
    before, log = frame_bytes(page), RenderLog(page)
    page.click("[data-testid=clip-add-sagittal]")
    v = wait_still(page, v)
    (plane,) = log.bodies[-1]["clip_planes"]
    world = page.evaluate("(() => { const w = window.voxcast.slices.world(); return [w.x, w.y, w.z]; })()")
    assert plane["point"] == pytest.approx(world)
    cam_x = log.bodies[-1]["camera"]["position"][0]
    # the side facing the camera is cut away: the kept normal points away from it
    assert plane["normal"][1:] == [0, 0] and plane["normal"][0] * (cam_x - world[0]) <= 0
    cut = frame_bytes(page)
    assert cut != before
    # the plane moves with its slice: 20 grid steps along x move its point (and the frame)
    n0 = page.evaluate("window.voxcast.slices.n[0]")
    page.evaluate(f"window.voxcast.slices.setPosition(0, {n0 + 20})")
    v = wait_still(page, v)
    moved = page.evaluate("(() => { const w = window.voxcast.slices.world(); return [w.x, w.y, w.z]; })()")
    assert moved[0] != pytest.approx(world[0])
    assert log.bodies[-1]["clip_planes"][0]["point"] == pytest.approx(moved)
    assert frame_bytes(page) != cut
    page.evaluate(f"window.voxcast.slices.setPosition(0, {n0})")
    v = wait_still(page, v)
    assert frame_bytes(page) == cut
    page.click("[data-testid=clip-list] [data-act=flip]")
    v = wait_still(page, v)
    assert log.bodies[-1]["clip_planes"][0]["normal"][0] == -plane["normal"][0]
    page.uncheck("[data-testid=clip-list] input[type=checkbox]")
    v = wait_still(page, v)
    assert "clip_planes" not in log.bodies[-1] and frame_bytes(page) == before
    assert page.errors == []


def test_up_to_six_clip_planes_from_every_slice_view(page):
    v = wait_still(page)
    log = RenderLog(page)
    for name in ("axial", "coronal", "sagittal", "axial", "coronal", "sagittal"):
        page.click(f"[data-testid=clip-add-{name}]")
        v = wait_still(page, v)
    planes = log.bodies[-1]["clip_planes"]
    assert len(planes) == 6
    assert (sorted(tuple(abs(c) for c in p["normal"]) for p in planes)
            == sorted([(0, 0, 1), (0, 1, 0), (1, 0, 0)] * 2))
    for name in ("axial", "coronal", "sagittal"):  # a seventh cannot be added
        assert page.is_disabled(f"[data-testid=clip-add-{name}]")
    page.click("[data-testid=clip-list] [data-act=remove]")
    v = wait_still(page, v)
    assert len(log.bodies[-1]["clip_planes"]) == 5 and not page.is_disabled("[data-testid=clip-add-axial]")
    assert page.errors == []


def test_segments_panel_colours_and_hides_a_segment(page, service):
    # a label volume over the demo head: label 7 = the left half (x < 0), in the head's own geometry
    meta = httpx.get(service.url + "/volumes").json()
    head = next(m for m in meta if m["name"].startswith("demo"))
    lab = np.zeros(head["dims"][::-1], np.uint8)
    lab[:, :, : head["dims"][0] // 2] = 7
    r = httpx.post(service.url + "/volumes", files={"file": ("seg.npy", npy_bytes(lab))},
                   data={"is_labels": "true", "name": "halves", "origin": str(head["origin"]),
                         "spacing": str(head["spacing"])})
    assert r.status_code == 201, r.text
    try:
        page.goto(f"{service.url}/?max=256&volume={head['id']}")
        v = wait_still(page)
        log = RenderLog(page)
        page.select_option("[data-testid=segments-volume]", r.json()["id"])
        v = wait_still(page, v)
        seg = log.bodies[-1]["labels"]["segments"]
        assert [s["label"] for s in seg] == [7] and seg[0]["opacity"] > 0
        page.eval_on_selector("[data-testid=segment-7-color]",
                              "el => { el.value = '#ff0000'; el.dispatchEvent(new Event('input', {bubbles: "
                              "true})); }")
        set_range(page, "segment-7-opacity", 0.9)
        v = wait_still(page, v)
        img = frame_image(page)
        red = (img[..., 0] > 120) & (img[..., 1] < 0.6 * img[..., 0])
        assert red.sum() > 200  # the segment is drawn in its colour
        # a click on the segment (x < 0: the right of the screen, the camera looking from the front) says
        # its label in the pick read-out
        box = page.locator("#viewport").bounding_box()
        page.mouse.click(box["x"] + 0.56 * box["width"], box["y"] + box["height"] / 2)
        page.wait_for_function("() => "
                               "document.querySelector('[data-testid=pick-readout]').textContent.includes('mm')")
        assert "label 7" in page.inner_text("[data-testid=pick-readout]")
        page.uncheck("[data-testid=segment-7-visible]")
        v = wait_still(page, v)
        assert log.bodies[-1]["labels"]["segments"][0]["opacity"] == 0  # hidden = masked
        img = frame_image(page)
        assert ((img[..., 0] > 120) & (img[..., 1] < 0.6 * img[..., 0])).sum() < red.sum() / 20
        assert page.errors == []
    finally:
        httpx.delete(f"{service.url}/volumes/{r.json()['id']}")


def test_gradient_opacity_curve_over_the_gradient_histogram(page):
    v = wait_still(page)
    before, log = frame_bytes(page), RenderLog(page)
    hist_urls: list[str] = []
    page.on("request", lambda q: "of=gradient" in q.url and hist_urls.append(q.url))
    page.check("[data-testid=gradient-opacity-on]")
    v = wait_still(page, v)
    assert hist_urls
    (lo, f0), (hi, f1) = log.bodies[-1]["gradient_opacity"]
    assert (f0, f1) == (0, 1) and 0 < lo < hi
    assert frame_bytes(page) != before
    page.uncheck("[data-testid=gradient-opacity-on]")
    v = wait_still(page, v)
    assert "gradient_opacity" not in log.bodies[-1] and frame_bytes(page) == before


def test_click_picks_a_point_and_moves_the_slices(page):
    wait_still(page)
    before = page.evaluate("(() => { const w = window.voxcast.slices.world(); return [w.x, w.y, w.z]; })()")
    picks: list[dict] = []
    page.on("request", lambda q: q.url.endswith("/pick") and picks.append(q.post_data_json))
    box = page.locator("#viewport").bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.wait_for_function("() => "
                           "document.querySelector('[data-testid=pick-readout]').textContent.includes('mm')")
    text = page.inner_text("[data-testid=pick-readout]")
    assert "value" in text
    (body,) = picks
    col, row = body["pixels"][0]
    assert body["scene"]["width"] / 2 - 1 <= col <= body["scene"]["width"] / 2 + 1
    assert body["scene"]["height"] / 2 - 1 <= row <= body["scene"]["height"] / 2 + 1
    page.wait_for_function(
        "(b) => { const w = window.voxcast.slices.world(); return w.x !== b[0] || w.y !== b[1] || w.z !== "
        "b[2]; }",
        arg=before)
    after = page.evaluate("(() => { const w = window.voxcast.slices.world(); return [w.x, w.y, w.z]; })()")
    world = [float(v) for v in text.split(" mm")[0].split(",")]
    assert after == pytest.approx(world, abs=1.0)  # the crosshair is on the grid point nearest the pick
    assert page.errors == []


def test_light_direction_and_shadows_controls(page):
    v = wait_still(page)
    log = RenderLog(page)
    if not page.is_checked("#shading"):
        page.check("#shading")
        v = wait_still(page, v)
    headlight = frame_bytes(page)  # the page starts shaded, with the headlight
    set_range(page, "light-azimuth", 0)  # from +x (the patient's left), across the view
    set_range(page, "light-elevation", 0)
    page.check("[data-testid=light-on]")
    v = wait_still(page, v)
    light = log.bodies[-1]["light"]
    assert light["shadows"] is False
    assert np.allclose(light["direction"], [-1, 0, 0], atol=1e-6)  # travels from +x towards -x
    lit = frame_bytes(page)
    assert lit != headlight
    page.check("[data-testid=shadows]")
    v = wait_still(page, v)
    assert log.bodies[-1]["light"]["shadows"] is True
    shadowed = frame_image(page).astype(np.float64)
    assert frame_bytes(page) != lit
    page.uncheck("[data-testid=shadows]")
    v = wait_still(page, v)
    assert frame_bytes(page) == lit
    assert shadowed.mean() < frame_image(page).astype(np.float64).mean()  # shadows only darken
    page.uncheck("[data-testid=light-on]")
    v = wait_still(page, v)
    assert "light" not in log.bodies[-1] and frame_bytes(page) == headlight
