"""voxcast.client.Viewer in JupyterLab, in headless Chromium: the frame appears, a drag changes it, the
kernel's `viewer.scene` follows, a kernel-side change and the preset picker re-render.

JupyterLab runs on a loopback port with its own token, runtime and settings folders; the service allows
its origin by CORS (the widget fetches frames from the browser) and asks for a token of its own. The
kernel's state is read with a second client on the same kernel (jupyter_client), not from the page.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import nbformat
import numpy as np
import pytest
from jupyter_client import BlockingKernelClient
from PIL import Image
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from bench.service import Service, free_port
from tests.browser.conftest import ARTIFACTS, VIEWPORT

LAB_TOKEN = "widget-test-lab"
SERVICE_TOKEN = "widget-test-service"
SIZE = 160  # the frame's side in pixels: small, so every render is quick on llvmpipe


class Lab:
    """`jupyter lab` as a subprocess, stopped with its kernels; every wait is bounded."""

    def __init__(self, root: Path):
        self.root, self.port = root, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.runtime = root.parent / "runtime"
        self.log = root.parent / "lab.log"

    def start(self, timeout: float = 90.0) -> Lab:
        home = self.root.parent
        env = {
            "JUPYTER_RUNTIME_DIR": str(self.runtime),
            "JUPYTER_CONFIG_DIR": str(home / "config"),
            "JUPYTER_PLATFORM_DIRS": "1",
            "JUPYTERLAB_SETTINGS_DIR": str(home / "settings"),
            "JUPYTERLAB_WORKSPACES_DIR": str(home / "workspaces"),
        }
        cmd = [
            sys.executable,
            "-m",
            "jupyterlab",
            "--no-browser",
            "--ServerApp.ip=127.0.0.1",
            f"--ServerApp.port={self.port}",
            "--ServerApp.port_retries=0",
            f"--IdentityProvider.token={LAB_TOKEN}",
            f"--ServerApp.root_dir={self.root}",
            "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
            "--LabApp.news_url=None",
            "--allow-root",
        ]  # CI runs as root
        settings = {  # no "get notified of Jupyter news?" toast, no "Select Kernel" dialog
            "apputils-extension/notification": {"fetchNews": "false"},
            "notebook-extension/tracker": {"autoStartDefaultKernel": True},
        }
        for name, value in settings.items():
            path = home / "settings" / "@jupyterlab" / f"{name}.jupyterlab-settings"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(value))
        self._log = open(self.log, "ab")
        self.proc = subprocess.Popen(
            cmd, env={**os.environ, **env}, stdout=self._log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"jupyter lab exited: {self.log.read_text()[-3000:]}")
            try:
                if (
                    httpx.get(f"{self.url}/api/status", params={"token": LAB_TOKEN}, timeout=1).status_code
                    == 200
                ):
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        self.stop()
        raise TimeoutError(f"jupyter lab did not answer in {timeout} s: {self.log.read_text()[-3000:]}")

    def kernel(self) -> BlockingKernelClient:
        """A second client on the notebook's kernel, from its connection file."""
        (session,) = httpx.get(f"{self.url}/api/sessions", params={"token": LAB_TOKEN}).json()
        path = self.runtime / f"kernel-{session['kernel']['id']}.json"
        assert path.is_file(), (path, sorted(p.name for p in self.runtime.iterdir()))
        kc = BlockingKernelClient(connection_file=str(path))
        kc.load_connection_file()
        kc.start_channels()
        kc.wait_for_ready(timeout=30)
        return kc

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()  # jupyter's SIGTERM handler shuts its kernels down
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def evaluate(kc: BlockingKernelClient, expr: str):
    """The JSON value of `expr` in the notebook's namespace."""
    out = []
    reply = kc.execute_interactive(
        f"import json as _j; print(_j.dumps({expr}))",
        timeout=30,
        output_hook=lambda m: out.append(m["content"].get("text", "")),
    )
    assert reply["content"]["status"] == "ok", reply["content"]
    return json.loads("".join(out))


def wait_for_kernel(kc: BlockingKernelClient, expr: str, old, timeout: float = 20.0):
    """`expr` in the kernel once it differs from `old` (the browser's write arrives asynchronously)."""
    deadline = time.monotonic() + timeout
    while (value := evaluate(kc, expr)) == old and time.monotonic() < deadline:
        time.sleep(0.2)
    return value


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    home = tmp_path_factory.mktemp("lab")
    root = home / "notebooks"
    root.mkdir()
    lab = Lab(root)
    origin = f"http://127.0.0.1:{lab.port}"
    env = {"VOXCAST_CORS_ORIGINS": json.dumps([origin]), "VOXCAST_TOKEN": SERVICE_TOKEN}
    svc = Service(home / "data", env=env).start()  # with the demo head
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [
        nbformat.v4.new_code_cell(
            "from voxcast.client import Client, Viewer\n"
            f"client = Client({svc.url!r}, token={SERVICE_TOKEN!r})\n"
            "(head,) = client.volumes()\n"
            f"viewer = Viewer(client, head, preset='mr-default', width={SIZE}, height={SIZE})\n"
            "viewer"
        )
    ]
    nbformat.write(nb, root / "viewer.ipynb")
    try:
        lab.start()
        lab.service = svc
        yield lab
    finally:
        lab.stop()
        svc.stop()


def frame_pixels(page) -> np.ndarray:
    png = page.locator("img.voxcast-frame").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)


def wait_still(page, frames_after: int, timeout_ms: int = 60_000) -> None:
    """Until more than `frames_after` frames were shown, the last one still, and nothing is in flight."""
    page.wait_for_function(
        """n => { const i = document.querySelector('img.voxcast-frame');
                  return i && Number(i.dataset.frames) > n && i.dataset.quality === 'still'
                         && !i.dataset.busy; }""",
        arg=frames_after,
        timeout=timeout_ms,
    )


def run_first_cell(page, tries: int = 4) -> None:
    """Shift+Enter in the first cell once the kernel is connected. A run issued while JupyterLab is
    still attaching the kernel is dropped without a trace, so it is pressed again (bounded) until the
    cell's prompt shows it queued or done."""
    page.get_by_text("Python 3 (ipykernel) | Idle").wait_for(timeout=90_000)
    cell = page.locator(".jp-Notebook .jp-Cell").first
    prompt = cell.locator(".jp-InputPrompt")
    for _ in range(tries):
        cell.locator(".cm-content").click()
        page.keyboard.press("Shift+Enter")
        try:
            page.wait_for_function(
                "p => /\\[(\\*|\\d+)\\]/.test(p.textContent)", arg=prompt.element_handle(), timeout=15_000
            )
            return
        except PlaywrightTimeout:
            continue
    raise AssertionError(f"the cell did not run after {tries} tries: prompt {prompt.inner_text()!r}")


def frames(page) -> int:
    return int(page.locator("img.voxcast-frame").get_attribute("data-frames"))


# Counts the page's render requests: how many were in flight at once, and the quality each asked for.
WATCH_RENDERS = """
window.__renders = {inFlight: 0, maxInFlight: 0, qualities: []};
const realFetch = window.fetch;
window.fetch = async (url, opts) => {
  if (!String(url).endsWith('/render')) return realFetch(url, opts);
  const r = window.__renders;
  r.inFlight += 1; r.maxInFlight = Math.max(r.maxInFlight, r.inFlight);
  r.qualities.push(JSON.parse(opts.body).quality || 'still');
  try { return await realFetch(url, opts); } finally { r.inFlight -= 1; }
};
"""


def test_viewer_in_jupyterlab_renders_orbits_and_syncs_the_scene(browser, lab):
    context = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
    context.add_init_script(WATCH_RENDERS)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(f"{lab.url}/lab/tree/viewer.ipynb?token={LAB_TOKEN}", timeout=90_000)
        run_first_cell(page)

        wait_still(page, 0)  # the first frame came straight from the service
        img = page.locator("img.voxcast-frame")
        assert img.evaluate("i => [i.naturalWidth, i.naturalHeight]") == [SIZE, SIZE]
        first = frame_pixels(page)
        assert first.max() > 60  # the head, not a black square
        kc = lab.kernel()
        start = evaluate(kc, "viewer.scene.camera.position")

        box = img.bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        before = frames(page)
        page.mouse.move(x, y)
        page.mouse.down()
        for step in range(1, 11):  # 100 px to the right: 40 degrees about up
            page.mouse.move(x + 10 * step, y, steps=1)
            page.wait_for_timeout(30)
        page.mouse.up()
        wait_still(page, before)
        renders = page.evaluate("window.__renders")
        assert renders["maxInFlight"] == 1  # never two at once: moves during a render wait, newest first
        assert "interactive" in renders["qualities"][1:-1] and renders["qualities"][-1] == "still"
        assert len(renders["qualities"]) <= 1 + 10 + 1  # the first frame, at most one per move, the still
        turned = frame_pixels(page)
        assert np.abs(turned - first).mean() > 3, "the drag did not change the frame"
        shown = json.loads(img.get_attribute("data-camera"))

        now = wait_for_kernel(kc, "viewer.scene.camera.position", start)
        np.testing.assert_allclose(now, shown["position"], rtol=1e-9)  # the kernel has the frame's camera
        target = evaluate(kc, "viewer.scene.camera.target")
        r0, r1 = (np.linalg.norm(np.subtract(p, target)) for p in (start, now))
        assert r1 == pytest.approx(r0) and np.degrees(
            np.arccos(np.dot(np.subtract(start, target), np.subtract(now, target)) / r0 / r1)
        ) == pytest.approx(40, abs=1)

        before = frames(page)  # the wheel zooms: the eye moves towards the target
        page.mouse.move(x, y)
        page.mouse.wheel(0, -200)
        wait_still(page, before)
        zoomed = wait_for_kernel(kc, "viewer.scene.camera.position", now)
        assert np.linalg.norm(np.subtract(zoomed, target)) < 0.9 * r1

        before = frames(page)  # shift-drag pans: eye and target move together
        page.keyboard.down("Shift")
        page.mouse.down()
        page.mouse.move(x + 30, y + 20, steps=5)
        page.mouse.up()
        page.keyboard.up("Shift")
        wait_still(page, before)
        moved = wait_for_kernel(kc, "viewer.scene.camera.target", target)
        shift = np.subtract(moved, target)
        np.testing.assert_allclose(
            np.subtract(evaluate(kc, "viewer.scene.camera.position"), zoomed), shift, atol=1e-9
        )
        assert np.linalg.norm(shift) > 1

        before = frames(page)  # the kernel changes the scene: the browser renders it
        evaluate(kc, "bool(setattr(viewer, 'scene', viewer.scene.with_(background=(0.0, 0.0, 1.0))))")
        wait_still(page, before)
        blue = frame_pixels(page)
        assert blue[2, 2, 2] > 200 and blue[2, 2, 0] < 30

        before = frames(page)  # the preset picker: the kernel builds the TF, the browser shows it
        page.locator("select.voxcast-preset").select_option("mip")
        wait_still(page, before)
        assert evaluate(kc, "viewer.scene.mode") == "mip" and evaluate(kc, "viewer.preset") == "mip"
        assert np.abs(frame_pixels(page) - blue).mean() > 3
        assert page.locator(".voxcast-status").inner_text().startswith("still")
        kc.stop_channels()
        assert not errors, errors
    finally:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "widget-jupyterlab.png"))
        context.close()
