"""Browser-test fixtures: one real service process per module, Debian's Chromium driven by Playwright.

The service runs as `voxcast serve` (uvicorn) on a free port with a temporary data directory and its demo
head, so the page works against exactly what a user would get. Playwright drives /usr/bin/chromium (the
apt package in scripts/apt-test.txt); nothing downloads a browser. Screenshots go to test-artifacts/browser/.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import httpx
import pytest

from bench.service import Service

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "browser"
VIEWPORT = {"width": 1280, "height": 800}
# Frames are capped at 256 px on their longer side (?max=256) to keep the module fast on llvmpipe.
PAGE_QUERY = "?max=256"


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("browser") / "data")
    svc.start()
    try:
        health = httpx.get(svc.url + "/healthz", timeout=5.0)
        assert health.status_code == 200, f"the renderer must be up for browser tests: {health.text}"
        yield svc
    finally:
        svc.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    assert shutil.which(CHROMIUM) or Path(CHROMIUM).exists(), (
        f"{CHROMIUM} is missing: install Debian's chromium (scripts/setup.sh test)"
    )
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        yield b
        b.close()


@pytest.fixture
def page(browser, service, request):
    """A fresh page on the client, with page errors collected; a screenshot is kept after each test."""
    context = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
    pg = context.new_page()
    pg.errors = []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.goto(service.url + "/" + PAGE_QUERY)
    yield pg
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    try:
        pg.screenshot(path=str(ARTIFACTS / f"{request.node.name}.png"))
    finally:
        context.close()
