"""/docs and /redoc render in Chromium with every request outside the service refused (an offline machine)."""

from __future__ import annotations

import pytest

from tests.browser.conftest import ARTIFACTS, VIEWPORT


@pytest.fixture
def offline_page(browser, service, request):
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    pg.outside = []

    def only_the_service(route):
        if route.request.url.startswith(service.url):
            return route.continue_()
        pg.outside.append(route.request.url)
        return route.abort()

    pg.route("**/*", only_the_service)
    yield pg
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    try:
        pg.screenshot(path=str(ARTIFACTS / f"{request.node.name}.png"))
    finally:
        context.close()


def test_swagger_ui_renders_offline(offline_page, service):
    pg = offline_page
    pg.goto(service.url + "/docs")
    pg.wait_for_selector(".swagger-ui .info .title", timeout=30_000)
    assert "voxcast" in pg.inner_text(".swagger-ui .info .title")
    # the operations are listed, the v2 reslice among them, with its error statuses
    pg.wait_for_selector(".opblock", timeout=30_000)
    paths = pg.locator(".opblock-summary-path").all_inner_texts()
    assert any("/volumes/{volume_id}/reslice" in p.replace("\u200b", "") for p in paths), paths
    pg.locator(".opblock-summary-path", has_text="reslice").first.click()
    pg.wait_for_selector(".responses-table", timeout=10_000)
    codes = pg.locator(".response-col_status").all_inner_texts()
    assert {"200", "404", "422", "503"} <= {c.strip() for c in codes}, codes  # (401 only with a token)
    assert pg.outside == []  # nothing was even asked of the internet


def test_redoc_renders_offline(offline_page, service):
    pg = offline_page
    pg.goto(service.url + "/redoc")
    pg.wait_for_selector("h1", timeout=30_000)
    assert "voxcast" in pg.inner_text("h1")
    pg.get_by_text("An anatomical (axial, coronal, sagittal) slice").first.wait_for(state="attached",
                                                                                    timeout=30_000)
    # ReDoc's script asks for its own "powered by" logo image from its CDN; refused, the page is whole
    assert all(u.startswith("https://cdn.redoc.ly/redoc/logo") for u in pg.outside), pg.outside
