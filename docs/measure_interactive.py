"""Measure the web page's interactive frames: what resolution_scale it settles on and how long frames take.

    .venv/bin/python docs/measure_interactive.py [--seconds 8] [--max 640]

Starts a real `voxcast serve` on the demo head, opens the page in Debian's Chromium (1280x800, the page's
default frame size unless --max), orbits with the mouse for --seconds, and reads every interactive render
response: the Scene's resolution_scale, X-Render-Size and Server-Timing's render time. Prints a table
(per second of dragging) and writes the raw rows to test-artifacts/interactive-web.json. The page aims at
about 100 ms a frame (web/js/viewer.js, nextScale); this shows where that lands on the machine at hand.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from bench.service import Service

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--max", type=int, default=640, help="the page's ?max= (longer side of frames, px)")
    args = ap.parse_args()
    rows: list[dict] = []
    with Service(Path(tempfile.mkdtemp()) / "data") as svc, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1280, "height": 800}, device_scale_factor=1)
        t0 = [0.0]

        def answered(resp):
            body = resp.request.post_data_json if resp.request.method == "POST" else None
            if not resp.url.endswith("/render") or not body or body.get("quality") != "interactive":
                return
            timing = resp.headers.get("server-timing", "")
            ms = float(timing.split("render;dur=")[1].split(",")[0]) if "render;dur=" in timing else None
            rows.append({"t": time.monotonic() - t0[0], "scale": body["resolution_scale"],
                         "size": f"{body['width']}x{body['height']}", "rays": resp.headers.get("x-render-size"),
                         "render_ms": ms})

        page.on("response", answered)
        page.goto(f"{svc.url}/?max={args.max}")
        page.wait_for_function("() => document.querySelector('[data-testid=frame]').dataset.quality === 'still'",
                               timeout=120_000)
        box = page.locator("#viewport").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(cx, cy)
        page.mouse.down()
        t0[0] = time.monotonic()
        n = 0
        while time.monotonic() - t0[0] < args.seconds:
            n += 1
            page.mouse.move(cx + 120 * ((n // 40) % 2 * 2 - 1) * (n % 40) / 40, cy)
            page.wait_for_timeout(25)
        page.mouse.up()
        page.wait_for_timeout(500)
        browser.close()
    print(f"{len(rows)} interactive frames in {args.seconds:g} s of dragging (?max={args.max})")
    print(f"{'second':>6}  {'frames':>6}  {'scale (median)':>14}  {'rays (last)':>11}  {'render ms (median)':>18}")
    for s in range(int(args.seconds) + 1):
        part = [r for r in rows if s <= r["t"] < s + 1]
        if not part:
            continue
        ms = [r["render_ms"] for r in part if r["render_ms"] is not None]
        print(f"{s:>6}  {len(part):>6}  {statistics.median(r['scale'] for r in part):>14.3f}  "
              f"{part[-1]['rays']:>11}  {statistics.median(ms) if ms else float('nan'):>18.1f}")
    out = ROOT / "test-artifacts" / "interactive-web.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
