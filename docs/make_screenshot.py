"""Take the README's screenshot of the web page (docs/screenshot-web.png) from a real `voxcast serve`.

    .venv/bin/python docs/make_screenshot.py      # writes docs/screenshot-web.png

Debian's Chromium (/usr/bin/chromium) through Playwright, as the browser tests drive it, at 1280x800 with
the page's default frame size, on the demo head with its default view (MR default preset, slices at the
centre). The picture is what a user sees on opening the page; rerun this after changing the page.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from playwright.sync_api import sync_playwright

from bench.service import Service

HERE = Path(__file__).parent
CHROMIUM = "/usr/bin/chromium"
STILL = """() => { const f = document.querySelector('[data-testid=frame]'); const s = window.voxcast?.slices;
    return f.dataset.quality === 'still' && Number(f.dataset.version) === window.voxcast.viewer.version
      && f.complete && s && s.views.every((v) => v.bitmap && !v.scheduler.current); }"""


def main() -> None:
    out = HERE / "screenshot-web.png"
    with Service(Path(tempfile.mkdtemp()) / "data") as svc, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1280, "height": 800}, device_scale_factor=1)
        page.goto(svc.url + "/")
        page.wait_for_function(STILL, timeout=120_000)
        # one point selected, so the typed-entry fields show
        point = page.locator("[data-testid=tf-editor] .tf-point").nth(3).bounding_box()
        page.mouse.click(point["x"] + point["width"] / 2, point["y"] + point["height"] / 2)
        page.mouse.move(640, 300)
        page.wait_for_function(STILL, timeout=120_000)
        page.screenshot(path=str(out))
        browser.close()
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
