"""What the browser tests share: waiting for frames, reading them, logging render requests, dragging."""

from __future__ import annotations

import base64
import io
import time

import numpy as np
from PIL import Image

FRAME = "[data-testid=frame]"
STILL_TIMEOUT_MS = 90_000


def wait_still(page, after: int = -1) -> int:
    """Wait for a still (full-quality) frame newer than version `after`; returns its version."""
    page.wait_for_function(
        """(after) => { const f = document.querySelector('[data-testid=frame]');
             return f.dataset.quality === 'still' && Number(f.dataset.version) > after
               && f.complete && f.naturalWidth > 0; }""",
        arg=after,
        timeout=STILL_TIMEOUT_MS,
    )
    return int(page.get_attribute(FRAME, "data-version"))


def frame_bytes(page) -> bytes:
    b64 = page.evaluate(
        """async () => { const f = document.querySelector('[data-testid=frame]');
             const buf = new Uint8Array(await (await fetch(f.src)).arrayBuffer());
             let s = ''; for (const c of buf) s += String.fromCharCode(c); return btoa(s); }"""
    )
    return base64.b64decode(b64)


def frame_image(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(frame_bytes(page))).convert("RGB"), dtype=np.float64)


class RenderLog:
    """Render requests the page makes: bodies in order, and the most that were ever in flight at once."""

    def __init__(self, page):
        self.bodies: list[dict] = []
        self.answered: list[tuple[dict, str | None]] = []  # (body, X-Render-Size) as answers come
        self.failed: list[dict] = []
        self.events: list[tuple[str, str]] = []  # ("sent" | "answered" | "failed", format) in arrival order
        self.in_flight = 0
        self.max_in_flight = 0
        page.on("request", self._start)
        page.on("requestfinished", self._end)
        page.on("requestfailed", self._end)
        page.on("response", self._answer)

    @staticmethod
    def _is_render(req) -> bool:
        return req.method == "POST" and req.url.endswith("/render")

    def _start(self, req):
        if self._is_render(req):
            self.bodies.append(req.post_data_json)
            self.events.append(("sent", req.post_data_json.get("format")))
            self.in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self.in_flight)

    def _answer(self, resp):
        if self._is_render(resp.request):
            self.answered.append((resp.request.post_data_json, resp.headers.get("x-render-size")))
            self.events.append(("answered", resp.request.post_data_json.get("format")))

    def _end(self, req):
        if self._is_render(req):
            self.in_flight -= 1
            if req.failure:
                self.failed.append(req.post_data_json)
                self.events.append(("failed", req.post_data_json.get("format")))


def drag(page, x0: float, y0: float, dx: float, dy: float, steps: int = 25, pause: float = 0.03, **down):
    page.mouse.move(x0, y0)
    page.mouse.down(**down)
    for n in range(1, steps + 1):
        page.mouse.move(x0 + dx * n / steps, y0 + dy * n / steps)
        time.sleep(pause)
    page.mouse.up(**down)


def wait_current_still(page) -> int:
    """Wait for the still frame of the page's CURRENT state (every change so far); returns its version."""
    page.wait_for_function(
        """() => { const f = document.querySelector('[data-testid=frame]');
             return f.dataset.quality === 'still'
               && Number(f.dataset.version) === window.voxcast.viewer.version
               && f.complete && f.naturalWidth > 0; }""",
        timeout=STILL_TIMEOUT_MS,
    )
    return int(page.get_attribute(FRAME, "data-version"))
