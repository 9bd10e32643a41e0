"""Measure the web page's interactive frames: what resolution_scale it settles on and how long frames take.

    .venv/bin/python docs/measure_interactive.py [--seconds 8] [--max 640]

Starts a real `voxcast serve` on the demo head, opens the page in Debian's Chromium (1280x800, the page's
default frame size unless --max), orbits with the mouse for --seconds, and reads every interactive render
response: the Scene's resolution_scale, X-Render-Size and Server-Timing's render time. Prints a table
(per second of dragging) and writes the raw rows to test-artifacts/interactive-web.json. The page aims at
about 100 ms a frame (web/js/viewer.js, nextScale); this shows where that lands on the machine at hand.

    .venv/bin/python docs/measure_interactive.py --changes 6 [--max 640]

instead measures the still frame after a change (issue 19: a light change against a TF change): on the
shaded demo head it makes --changes edits of each kind, a TF opacity point typed in (headlight, then
with shadows) and the light's azimuth (without, then with shadows), each once the previous still is on
screen, and reports per kind the median time from the edit to its still frame on screen, the still's
render time (Server-Timing) and its X-Sample-Distance. Rows go to test-artifacts/changes-web.json.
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
    ap.add_argument("--changes", type=int, default=0, help="measure the still after N edits of each kind")
    args = ap.parse_args()
    if args.changes:
        return measure_changes(args.changes, args.max)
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
                         "size": f"{body['width']}x{body['height']}",
                         "rays": resp.headers.get("x-render-size"),
                         "render_ms": ms})

        page.on("response", answered)
        page.goto(f"{svc.url}/?max={args.max}")
        page.wait_for_function("() => document.querySelector('[data-testid=frame]').dataset.quality === "
                               "'still'",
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
    print(f"{'second':>6}  {'frames':>6}  {'scale (median)':>14}  {'rays (last)':>11}  "
          f"{'render ms (median)':>18}")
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


STILL_JS = """(after) => { const f = document.querySelector('[data-testid=frame]');
    return f.dataset.quality === 'still' && Number(f.dataset.version) > after && f.complete
           && f.naturalWidth > 0; }"""


def measure_changes(n: int, max_px: int) -> None:
    """The still frame after TF and light edits, with and without shadows (see the module docstring)."""
    rows: list[dict] = []
    stills: list[dict] = []
    with Service(Path(tempfile.mkdtemp()) / "data") as svc, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1280, "height": 800}, device_scale_factor=1)

        def answered(resp):
            body = resp.request.post_data_json if resp.request.method == "POST" else None
            if not resp.url.endswith("/render") or not body or body.get("quality") == "interactive":
                return
            timing = resp.headers.get("server-timing", "")
            ms = float(timing.split("render;dur=")[1].split(",")[0]) if "render;dur=" in timing else None
            stills.append({"render_ms": ms, "sample_distance": resp.headers.get("x-sample-distance"),
                           "shadows": bool((body.get("light") or {}).get("shadows"))})

        page.on("response", answered)
        page.goto(f"{svc.url}/?max={max_px}")
        page.wait_for_function(STILL_JS, arg=-1, timeout=120_000)
        if not page.is_checked("#shading"):
            page.check("#shading")
        version = [int(page.get_attribute("[data-testid=frame]", "data-version"))]

        def settle():
            page.wait_for_function(STILL_JS, arg=version[0], timeout=300_000)
            version[0] = int(page.get_attribute("[data-testid=frame]", "data-version"))

        def edit_tf(i: int):
            page.evaluate("() => window.voxcast.tf.select('opacity', "
                          "window.voxcast.tf.getTF().opacity.length - 1)")
            page.fill("[data-testid=tf-point-opacity]", str(0.5 + 0.05 * (i % 2)))
            page.dispatch_event("[data-testid=tf-point-opacity]", "change")

        def edit_light(i: int):
            page.eval_on_selector("[data-testid=light-azimuth]",
                                  "(el, v) => { el.value = String(v); el.dispatchEvent(new Event('input', "
                                  "{bubbles: true})); }", 30 + 20 * (i % 2))

        def measure(kind: str, edit):
            for i in range(n):
                before = len(stills)
                t = time.monotonic()
                edit(i)
                settle()
                seen = time.monotonic() - t
                mine = stills[before:]
                last = mine[-1] if mine else {"render_ms": None, "sample_distance": None, "shadows": None}
                rows.append({"kind": kind, "edit_to_still_ms": seen * 1e3, **last})

        for shadows in (False, True):
            if shadows:
                page.check("[data-testid=light-on]")
                page.check("[data-testid=shadows]")
                settle()
            measure("tf" + (" + shadows" if shadows else ""), edit_tf)
            if not shadows:
                page.check("[data-testid=light-on]")
                settle()
            measure("light" + (" + shadows" if shadows else ""), edit_light)
            if not shadows:
                page.uncheck("[data-testid=light-on]")
                settle()
        browser.close()
    print(f"the still after an edit, {n} edits each (?max={max_px}), medians:")
    print(f"{'edit':>16}  {'edit -> still on screen (ms)':>28}  {'still render (ms)':>17}  "
          f"{'sample distance':>15}")
    for kind in dict.fromkeys(r["kind"] for r in rows):
        part = [r for r in rows if r["kind"] == kind]
        ms = [r["render_ms"] for r in part if r["render_ms"] is not None]
        print(f"{kind:>16}  {statistics.median(r['edit_to_still_ms'] for r in part):>28.0f}  "
              f"{statistics.median(ms) if ms else float('nan'):>17.0f}  {part[-1]['sample_distance']!s:>15}")
    out = ROOT / "test-artifacts" / "changes-web.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
