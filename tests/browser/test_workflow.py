"""The page's daily workflow in Chromium against a real service: anatomical slice panels, presets and
windows, typed TF points, the view surviving a reload and a file, help, the first-frame message, folder
uploads and 4-D time points."""

from __future__ import annotations

import io
import json

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.browser.helpers import RenderLog, wait_current_still, wait_still
from tests.conftest import npy_bytes

pytestmark = pytest.mark.browser

SETTLED = """() => { const s = window.voxcast.slices;
    return s.volume && s.views.every((v) => v.bitmap && !v.scheduler.current && s.nextJob(v) === null); }"""


def object_ras() -> np.ndarray:
    """A small asymmetric object stored in RAS index order, shape (nz, ny, nx): a block, and a bright
    marker towards the patient's right (+x), anterior and superior, so any mirror or swap of the panels
    shows."""
    a = np.zeros((10, 12, 14), np.uint8)
    a[2:8, 3:9, 2:12] = 120
    a[4:9, 8:11, 9:13] = 250
    return a


def storages(a: np.ndarray) -> dict[str, tuple[np.ndarray, dict]]:
    """The same world object stored axially (RAS), LPS (i and j reversed), coronally (k runs along y) and
    sagittally (k runs along x)."""
    _, ny, nx = a.shape
    return {
        "axial": (a, {"direction": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "origin": [0, 0, 0]}),
        "lps": (
            a[:, ::-1, ::-1],
            {"direction": [[-1, 0, 0], [0, -1, 0], [0, 0, 1]], "origin": [nx - 1, ny - 1, 0]},
        ),
        # index i -> +x, j -> +z, k -> +y: the array (k, j, i) = (y, z, x)
        "coronal": (
            a.transpose(1, 0, 2),
            {"direction": [[1, 0, 0], [0, 0, 1], [0, 1, 0]], "origin": [0, 0, 0]},
        ),
        # index i -> +y, j -> +z, k -> +x: the array (k, j, i) = (x, z, y)
        "sagittal": (
            a.transpose(2, 0, 1),
            {"direction": [[0, 0, 1], [1, 0, 0], [0, 1, 0]], "origin": [0, 0, 0]},
        ),
    }


def upload(service, name: str, arr: np.ndarray, **fields) -> dict:
    data = {k: json.dumps(v) for k, v in fields.items()}
    resp = httpx.post(service.url + "/volumes", files={"file": (name, npy_bytes(arr))}, data=data, timeout=60)
    assert resp.status_code == 201, resp.text
    return resp.json()


def open_volume(page, vol_id: str) -> None:
    page.goto(page.url.split("?")[0] + f"?max=256&volume={vol_id}")
    wait_still(page)
    page.wait_for_function(SETTLED)


def letters(page, plane: str) -> dict[str, str]:
    return {
        side: page.inner_text(f"[data-testid=slice-{plane}] .ori.{side}")
        for side in ("left", "right", "top", "bottom")
    }


def reslices(page, urls: list[str], service) -> dict[str, tuple[np.ndarray, dict]]:
    """The newest reslice request of each plane, fetched again: its image and its X-Orientation."""
    out = {}
    for u in urls:
        plane = httpx.URL(u).params["plane"]
        out[plane] = u
    got = {}
    for plane, u in out.items():
        r = httpx.get(u, timeout=30)
        assert r.status_code == 200, r.text
        got[plane] = (np.asarray(Image.open(io.BytesIO(r.content))), json.loads(r.headers["x-orientation"]))
    return got


def test_slice_panels_show_the_anatomy_whatever_the_storage(page, service):
    vols = {k: upload(service, f"{k}.npy", arr, **geo) for k, (arr, geo) in storages(object_ras()).items()}
    try:
        images = {}
        for kind, meta in vols.items():
            urls: list[str] = []
            page.on("request", lambda r, urls=urls: "/reslice?" in r.url and urls.append(r.url))
            open_volume(page, meta["id"])
            got = reslices(page, urls, service)
            assert set(got) == {"axial", "coronal", "sagittal"}
            for plane, (img, orientation) in got.items():
                assert letters(page, plane) == orientation, (
                    kind,
                    plane,
                )  # the page's letters are the service's
            images[kind] = {plane: img for plane, (img, _) in got.items()}
            assert letters(page, "axial") == {"left": "R", "right": "L", "top": "A", "bottom": "P"}
            assert letters(page, "coronal") == {"left": "R", "right": "L", "top": "S", "bottom": "I"}
            assert letters(page, "sagittal") == {"left": "A", "right": "P", "top": "S", "bottom": "I"}
        for kind in ("lps", "coronal", "sagittal"):
            for plane in ("axial", "coronal", "sagittal"):
                assert np.array_equal(images[kind][plane], images["axial"][plane]), (kind, plane)
        # the marker sits towards the patient's right (high x): the left of a radiological axial image,
        # and anterior (high y): its top
        ax = images["axial"]["axial"]
        assert ax.shape == (12, 14)  # rows: y (12 samples), columns: x (14)
        assert ax[:4, :5].max() == 255 and ax[:, 7:].max() < 255 and ax[6:].max() < 255

        # Neurological: axial and coronal mirror left-right, sagittal stays; the letters follow.
        urls = []
        page.on("request", lambda r: "/reslice?" in r.url and urls.append(r.url))
        page.select_option("[data-testid=slice-convention]", "neurological")
        page.wait_for_function(SETTLED)
        assert all("convention=neurological" in u for u in urls) and len(urls) >= 3
        got = reslices(page, urls, service)
        assert np.array_equal(got["axial"][0], images["coronal"]["axial"][:, ::-1])
        assert np.array_equal(got["sagittal"][0], images["coronal"]["sagittal"])
        assert letters(page, "axial") == {"left": "L", "right": "R", "top": "A", "bottom": "P"}
        assert letters(page, "axial") == got["axial"][1]

        # A click in the axial panel moves the crosshair (and the other two planes) to that world point.
        box = page.evaluate(
            """() => { const s = window.voxcast.slices; const v = s.views[0]; const L = s.layout(v);
                 const r = v.canvas.getBoundingClientRect(); return {...L, left: r.left, top: r.top}; }"""
        )
        col, row = 3, 2
        page.mouse.click(
            box["left"] + box["x"] + (col + 0.5) * box["w"] / box["W"],
            box["top"] + box["y"] + (row + 0.5) * box["h"] / box["H"],
        )
        world = page.evaluate("window.voxcast.slices.world()")
        # neurological axial: column 0 is the box's lowest x (the patient's left), row 0 its highest y
        assert world["x"] == pytest.approx(col) and world["y"] == pytest.approx(11 - row)
        assert page.input_value("[data-testid=slice-sagittal-index]") == str(col)
        assert page.input_value("[data-testid=slice-coronal-index]") == str(11 - row)
    finally:
        for meta in vols.values():
            httpx.delete(service.url + f"/volumes/{meta['id']}")


PRESETS = [
    "CT bone",
    "CT skin",
    "CT soft tissue",
    "CT vessels (angio)",
    "CT lung",
    "MR default",
    "MR angio",
    "MIP",
]


def test_presets_windows_and_typed_tf_points(page):
    v0 = wait_still(page)
    names = page.eval_on_selector_all("#preset option", "os => os.slice(1).map((o) => o.textContent)")
    assert names == PRESETS
    windows = page.eval_on_selector_all("[data-testid=window-preset] option", "os => os.map((o) => o.value)")
    assert {"brain", "bone", "lung", "abdomen"} <= set(windows)
    # Each preset applies (and renders) on the demo head.
    for label in ("CT skin", "CT vessels (angio)", "CT lung", "MR angio"):
        page.select_option("#preset", label=label)
        v0 = wait_still(page, v0)
    # Typed entry: select an opacity point, type its value and opacity.
    log = RenderLog(page)
    page.select_option("#preset", label="MR default")
    wait_still(page, v0)
    point = page.locator("[data-testid=tf-editor] .tf-point").nth(2)
    b = point.bounding_box()
    page.mouse.click(b["x"] + b["width"] / 2, b["y"] + b["height"] / 2)
    page.fill("[data-testid=tf-point-value]", "100")
    page.press("[data-testid=tf-point-value]", "Enter")
    page.fill("[data-testid=tf-point-opacity]", "0.42")
    page.press("[data-testid=tf-point-opacity]", "Enter")
    page.wait_for_function(
        "() => window.voxcast.tf.getTF().opacity.some(([v, a]) => v === 100 && a === 0.42)", timeout=5000
    )
    wait_current_still(page)
    assert [100, 0.42] in log.bodies[-1]["transfer_function"]["opacity"]
    # a typed value never passes a neighbour: the list stays ordered
    page.fill("[data-testid=tf-point-value]", "9999")
    page.press("[data-testid=tf-point-value]", "Enter")
    values = [v for v, _ in page.evaluate("window.voxcast.tf.getTF().opacity")]
    assert values == sorted(values) and 9999 not in values
    assert page.errors == []


def test_the_view_survives_a_reload_and_a_file(page, tmp_path):
    wait_still(page)
    page.focus("#viewport")
    for key in ("ArrowLeft", "ArrowLeft", "ArrowUp", "-"):
        page.keyboard.press(key)
    page.select_option("#preset", label="MIP")
    page.select_option("[data-testid=slice-convention]", "neurological")
    page.eval_on_selector(
        "[data-testid=slice-axial-index]", "s => { s.value = '40'; s.dispatchEvent(new Event('input')); }"
    )
    page.fill("[data-testid=wl-window]", "90")
    page.press("[data-testid=wl-window]", "Enter")
    wait_current_still(page)
    page.wait_for_timeout(500)  # the view is kept 300 ms after the last change
    before = page.evaluate("window.voxcast.viewer.scene('still')")
    slices_before = page.evaluate("[window.voxcast.slices.world(), window.voxcast.slices.wl]")

    page.reload()
    wait_still(page)
    after = page.evaluate("window.voxcast.viewer.scene('still')")
    assert after["camera"]["position"] == pytest.approx(before["camera"]["position"])
    assert after["camera"]["target"] == pytest.approx(before["camera"]["target"])
    assert after["transfer_function"] == before["transfer_function"]
    assert after["mode"] == "mip" == before["mode"]
    assert page.input_value("[data-testid=slice-convention]") == "neurological"
    assert page.evaluate("[window.voxcast.slices.world(), window.voxcast.slices.wl]") == slices_before

    # Save to a file, change everything, load the file: back to the saved view.
    with page.expect_download() as dl:
        page.click("[data-testid=scene-save]")
    path = tmp_path / "view.json"
    dl.value.save_as(path)
    saved = json.loads(path.read_text())
    assert saved["scene"]["mode"] == "mip" and saved["volume"]["id"] == page.evaluate(
        "window.voxcast.volume.id"
    )
    page.click("#reset-camera")
    page.select_option("#preset", label="CT bone")
    page.select_option("[data-testid=slice-convention]", "radiological")
    wait_current_still(page)
    page.set_input_files("[data-testid=scene-load]", str(path))
    page.wait_for_function("() => window.voxcast.viewer.scene('still').mode === 'mip'")
    loaded = page.evaluate("window.voxcast.viewer.scene('still')")
    assert loaded["camera"]["position"] == pytest.approx(before["camera"]["position"])
    assert loaded["transfer_function"] == before["transfer_function"]
    assert page.input_value("[data-testid=slice-convention]") == "neurological"

    # A script's crop goes to the crop box; fields no control shows (its light) render, reload and save whole.
    log = RenderLog(page)
    crop = {"min": [20, 30, 40], "max": [150, 190, 120]}
    extra = {"light": {"direction": [1, -1, -1], "shadows": False}, "crop": crop}
    saved["scene"] = {**saved["scene"], **extra, "mode": "composite", "shading": {"ambient": 0.3}}
    path.write_text(json.dumps(saved))
    page.set_input_files("[data-testid=scene-load]", str(path))
    wait_current_still(page)
    assert page.inner_text("[data-testid=carried]").startswith("from the loaded scene: light")
    assert log.bodies[-1]["light"] == extra["light"] and log.bodies[-1]["crop"] == crop
    assert page.input_value("[data-testid=crop-j-min]") == "30"
    assert page.input_value("[data-testid=crop-k-max]") == "120"
    page.wait_for_timeout(500)
    page.reload()
    log = RenderLog(page)
    wait_current_still(page)
    assert log.bodies[-1]["light"] == extra["light"] and log.bodies[-1]["crop"] == crop
    assert page.input_value("[data-testid=crop-j-min]") == "30"
    page.click("#carried-clear")
    page.click("[data-testid=crop-reset]")
    wait_current_still(page)
    assert "light" not in log.bodies[-1] and "crop" not in log.bodies[-1]
    assert page.errors == []


def test_help_overlay(page):
    wait_still(page)
    overlay = page.locator("[data-testid=help-overlay]")
    assert overlay.is_hidden()
    page.keyboard.press("?")
    assert overlay.is_visible()
    text = overlay.inner_text()
    for what in ("orbit", "pan", "zoom", "window / level", "add an opacity point", "play / pause"):
        assert what in text
    page.keyboard.press("Escape")
    assert overlay.is_hidden()
    page.click("[data-testid=help]")
    assert overlay.is_visible()
    page.click("#help-close")
    assert overlay.is_hidden()


def test_a_slow_first_frame_says_what_it_waits_for(page):
    """While a volume's first frame runs (its texture upload), the view says so instead of staying black."""
    wait_still(page)
    held = []
    hold = [True]
    page.route("**/render", lambda route: held.append(route) if hold[0] else route.continue_())
    page.reload()
    page.wait_for_function(
        "() => document.querySelector('[data-testid=view-message]').dataset.kind === 'info'"
    )
    message = page.inner_text("[data-testid=view-message]")
    assert "first frame" in message and "MiB" in message
    hold[0] = False
    assert held, "no render request was held"
    for route in held:
        route.continue_()
    wait_still(page)
    assert page.locator("[data-testid=view-message]").is_hidden()


def test_time_points_of_a_4d_volume(page, service):
    """A 4-D upload gets a frame slider and play/pause; the 3D view and the slices follow the frame."""
    frames = np.zeros((3, 8, 8, 8), np.uint8)
    for t in range(3):  # a block growing with time
        frames[t, 2 : 4 + t, 2 : 4 + t, 2 : 4 + t] = 200
    meta = upload(service, "growing.npy", frames)
    try:
        assert meta["frames"] == 3
        log = RenderLog(page)
        urls: list[str] = []
        page.on("request", lambda r: "/reslice?" in r.url and urls.append(r.url))
        open_volume(page, meta["id"])
        assert page.locator("#frame-bar").is_visible()
        assert page.get_attribute("[data-testid=frame-slider]", "max") == "2"
        assert log.bodies[-1]["frame"] == 0
        first = page.evaluate("window.voxcast.viewer.shown.blob.size")
        page.eval_on_selector(
            "[data-testid=frame-slider]", "s => { s.value = '2'; s.dispatchEvent(new Event('input')); }"
        )
        wait_current_still(page)
        page.wait_for_function(SETTLED)
        assert log.bodies[-1]["frame"] == 2
        assert {"axial", "coronal", "sagittal"} <= {
            httpx.URL(u).params["plane"] for u in urls if "frame=2" in u
        }
        assert page.evaluate("window.voxcast.viewer.shown.blob.size") != first
        assert "3 / 3" in page.inner_text("#frame-out")

        n0 = len(log.bodies)
        page.click("[data-testid=frame-play]")
        assert page.get_attribute("[data-testid=frame-play]", "data-playing") == "true"
        page.wait_for_function("() => window.voxcast.frame === 0")  # wrapped round from the last frame
        page.wait_for_function("() => window.voxcast.frame === 1")
        page.keyboard.press(" ")  # Space pauses too
        assert page.get_attribute("[data-testid=frame-play]", "data-playing") is None
        stopped = page.evaluate("window.voxcast.frame")
        page.wait_for_timeout(900)
        assert page.evaluate("window.voxcast.frame") == stopped
        played = log.bodies[n0:]
        assert {0, 1} <= {b["frame"] for b in played}
        assert any(b.get("quality") == "interactive" for b in played)  # frames while playing are interactive
    finally:
        httpx.delete(service.url + f"/volumes/{meta['id']}")
    # a 3-D volume: no time bar, and the Scene carries no frame (the v1 request, the v1 bytes)
    page.goto(page.url.split("?")[0] + "?max=256")
    log = RenderLog(page)
    wait_still(page)
    assert page.locator("#frame-bar").is_hidden()
    assert all("frame" not in b for b in log.bodies)


def drop_paths(page, selector: str, paths: list[str]) -> None:
    """Drag files or folders from the disk onto an element, as a file manager would (CDP drag events)."""
    cdp = page.context.new_cdp_session(page)
    box = page.locator(selector).bounding_box()
    at = {"x": box["x"] + box["width"] / 2, "y": box["y"] + box["height"] / 2}
    data = {"items": [], "files": paths, "dragOperationsMask": 1}
    for kind in ("dragEnter", "dragOver", "drop"):
        cdp.send("Input.dispatchDragEvent", {"type": kind, **at, "data": data})


def test_a_dicom_folder_uploads_as_one_series(page, service, tmp_path):
    """A folder of extension-less DICOM files, picked or dropped, is one upload of every file."""
    from tests.unit.test_readers_fixtures import dicom_series

    slices = (np.arange(4 * 6 * 5).reshape(4, 6, 5) * 10).astype(np.int16)  # 4 slices of 6 rows x 5 columns
    folder = tmp_path / "CT_SERIES"
    for name, data in dicom_series(slices).items():  # "series/IM0003", ...: no extension, scrambled order
        (folder / name.split("/")[-1]).parent.mkdir(parents=True, exist_ok=True)
        (folder / name.split("/")[-1]).write_bytes(data)
    (folder / ".DS_Store").write_bytes(b"\0\0\0\1Bud1")  # what a Mac leaves in folders: the page skips it
    wait_still(page)
    assert ".zip" in page.inner_text("#dropzone")
    added = []
    try:
        for how in ("picker", "drop"):
            if how == "picker":
                page.set_input_files("[data-testid=upload-folder]", str(folder))
            else:
                drop_paths(page, "#dropzone", [str(folder)])
            page.wait_for_function(
                "() => /^added |refused/.test(document.querySelector('#upload-status').textContent)",
                timeout=30_000,
            )
            status = page.inner_text("#upload-status")
            # all 4 DICOM files reached the service (one series needs them in one request), the .DS_Store
            # stayed home
            assert status.startswith("added CT_SERIES: 5 × 6 × 4") and status.endswith("from 4 files"), status
            page.wait_for_function(
                "(ids) => window.voxcast.volume?.name === 'CT_SERIES' && "
                "!ids.includes(window.voxcast.volume.id)",
                arg=[m["id"] for m in added],
            )
            added.append(page.evaluate("window.voxcast.volume"))
            assert added[-1]["dims"] == [5, 6, 4]
            page.evaluate("document.querySelector('#upload-status').textContent = ''")
        wait_still(page)
    finally:
        for meta in httpx.get(service.url + "/volumes").json():
            if meta["name"] == "CT_SERIES":
                httpx.delete(service.url + f"/volumes/{meta['id']}")
