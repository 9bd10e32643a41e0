"""The page's error estimate in Chromium against a real service: the "estimate error" control, the read-out
beside the render time, and the frames it must leave alone.

A still frame asks for `estimate_error` when the control is on; the service answers with X-Error-Estimate
(rmse=...; max=...) and the same image bytes as without it. Interactive frames never ask.
"""

from __future__ import annotations

import json
import math
import re

import pytest

from tests.browser.helpers import frame_bytes, wait_current_still

pytestmark = pytest.mark.browser

READOUT = "[data-testid=error-estimate]"
CONTROL = "[data-testid=estimate-error]"
NUMBER = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?)"


class Answers:
    """Every render response the page gets, intercepted on its way: (request body, headers, image bytes)."""

    def __init__(self, page):
        self.all: list[tuple[dict, dict, bytes]] = []
        page.route("**/volumes/*/render", self._pass)

    def _pass(self, route):
        req = route.request
        if req.method != "POST":
            route.continue_()
            return
        resp = route.fetch()
        self.all.append((req.post_data_json, resp.headers, resp.body()))
        try:
            route.fulfill(response=resp)
        except Exception:  # noqa: BLE001 - the page aborted it meanwhile (a stale still): nothing to deliver
            pass


def header_estimate(header: str) -> tuple[float, float]:
    m = re.fullmatch(rf"rmse={NUMBER}; max={NUMBER}", header)
    assert m, f"X-Error-Estimate is not 'rmse=<float>; max=<float>': {header!r}"
    return float(m[1]), float(m[2])


def test_a_still_shows_its_error_estimate_and_keeps_its_bytes(page, tmp_path):
    answers = Answers(page)
    wait_current_still(page)
    assert not page.is_checked(CONTROL)
    assert page.locator(READOUT).is_hidden() and page.inner_text(READOUT) == ""
    plain = frame_bytes(page)
    assert all("estimate_error" not in body for body, _, _ in answers.all)

    # On: the next still asks, its response's estimate shows beside the render time.
    seen = len(answers.all)
    page.check(CONTROL)
    version = wait_current_still(page)
    page.wait_for_function(f"() => !document.querySelector('{READOUT}').hidden")
    text = page.inner_text(READOUT)
    m = re.fullmatch(rf"RMSE {NUMBER}, max {NUMBER}", text)
    assert m, f"the read-out says {text!r}"
    shown_rmse, shown_max = float(m[1]), float(m[2])
    assert math.isfinite(shown_rmse) and math.isfinite(shown_max)
    assert 0 <= shown_rmse <= shown_max <= 1, "RMSE and max of values in [0, 1]"
    assert re.fullmatch(r"\d+ ms", page.inner_text("[data-testid=render-time]"))

    new = answers.all[seen:]
    stills = [(b, h, image) for b, h, image in new if b.get("format") == "png"]
    assert stills and all(b.get("estimate_error") is True for b, _, _ in stills)
    # the change itself brought interactive frames first: they never ask (a second frame each)
    interactive = [b for b, _, _ in new if b.get("quality") == "interactive"]
    assert interactive and all("estimate_error" not in b for b in interactive)
    _, headers, image = stills[-1]  # the still on screen: the newest, and its image is the frame shown
    shown = frame_bytes(page)
    assert image == shown
    rmse, mx = header_estimate(headers["x-error-estimate"])
    assert shown_rmse == pytest.approx(rmse, rel=5e-3) and shown_max == pytest.approx(mx, rel=5e-3)
    ds = page.eval_on_selector(READOUT, "e => [Number(e.dataset.rmse), Number(e.dataset.max)]")
    assert ds == pytest.approx([rmse, mx], rel=1e-12)
    # Asking for the estimate leaves the image as it was, byte for byte.
    assert shown == plain
    assert int(page.get_attribute("[data-testid=frame]", "data-version")) == version

    # Saved views keep the setting: a reload, and a file.
    page.wait_for_timeout(500)  # the view is kept 300 ms after the last change
    page.reload()
    wait_current_still(page)
    assert page.is_checked(CONTROL)
    page.wait_for_function(f"() => !document.querySelector('{READOUT}').hidden")
    with page.expect_download() as dl:
        page.click("[data-testid=scene-save]")
    saved = tmp_path / "view.json"
    dl.value.save_as(saved)
    assert json.loads(saved.read_text())["scene"]["estimate_error"] is True

    # Off: the next still does not ask, the read-out goes, the bytes are those of the plain still again.
    seen = len(answers.all)
    page.uncheck(CONTROL)
    wait_current_still(page)
    assert all("estimate_error" not in b for b, _, _ in answers.all[seen:])
    assert page.locator(READOUT).is_hidden() and page.inner_text(READOUT) == ""
    assert frame_bytes(page) == plain
    page.set_input_files("[data-testid=scene-load]", str(saved))
    page.wait_for_function(f"() => document.querySelector('{CONTROL}').checked")
    wait_current_still(page)
    page.wait_for_function(f"() => !document.querySelector('{READOUT}').hidden")
    # ... and a view saved with it off turns it off
    off = json.loads(saved.read_text())
    off["scene"]["estimate_error"] = False
    saved.write_text(json.dumps(off))
    page.set_input_files("[data-testid=scene-load]", str(saved))
    page.wait_for_function(f"() => !document.querySelector('{CONTROL}').checked")
    wait_current_still(page)
    assert page.locator(READOUT).is_hidden()
    assert page.errors == []


def test_the_estimate_header_reads_as_two_numbers(page):
    parsed = page.evaluate(
        """async () => { const api = await import('./js/api.js');
             return [api.errorEstimate('rmse=0.0012; max=0.034'), api.errorEstimate('rmse=3.5e-05;max=1'),
                     api.errorEstimate(null), api.errorEstimate('rmse=0.1'),
                     api.timingDuration('render;dur=12.5, encode;dur=1.00, estimate;dur=80.25', 'estimate'),
                     api.renderDuration('render;dur=12.5, estimate;dur=80.25')]; }"""
    )
    assert parsed == [{"rmse": 0.0012, "max": 0.034}, {"rmse": 3.5e-05, "max": 1}, None, None, 80.25, 12.5]
