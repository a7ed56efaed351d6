"""/docs (Swagger UI) and /redoc served from the package: rendered in headless
Chromium that can reach nothing but the service."""

from __future__ import annotations

from typing import Any

import pytest

from tests.browser.conftest import LiveServer

pytestmark = [pytest.mark.browser, pytest.mark.timeout(180)]


def _resources(browser: Any) -> list[str]:
    """Scripts, styles and data the page loaded (ReDoc's footer also tries an
    image from its vendor's CDN, the "Powered by" logo: it stays blank offline and
    is the one outside request; nothing the documentation needs)."""
    urls: list[str] = browser.execute_script(
        "return performance.getEntriesByType('resource')"
        ".filter(e => e.initiatorType !== 'img').map(e => e.name)"
    )
    return urls


def test_network_is_really_blocked(offline_browser: Any) -> None:
    from selenium.common.exceptions import WebDriverException

    with pytest.raises(WebDriverException, match="net::ERR_"):
        offline_browser.get("https://cdn.jsdelivr.net/npm/swagger-ui-dist@5/")


def test_swagger_ui_renders_the_operations_offline(
    live_server: LiveServer, offline_browser: Any
) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    offline_browser.get(f"{live_server.base_url}/docs")
    WebDriverWait(offline_browser, 60).until(
        lambda d: len(d.find_elements(By.CSS_SELECTOR, ".opblock-summary-path")) > 10
    )
    paths = {
        el.get_attribute("data-path")
        for el in offline_browser.find_elements(
            By.CSS_SELECTOR, ".opblock-summary-path"
        )
    }
    spec = live_server.get("/openapi.json")
    assert set(spec["paths"]) <= paths
    assert "/fleet/due" in paths
    base = live_server.base_url
    outside = [u for u in _resources(offline_browser) if not u.startswith(base)]
    assert outside == []


def test_redoc_renders_the_operations_offline(
    live_server: LiveServer, offline_browser: Any
) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    offline_browser.get(f"{live_server.base_url}/redoc")
    WebDriverWait(offline_browser, 60).until(
        lambda d: "/fleet/due" in d.find_element(By.TAG_NAME, "body").text
    )
    body = offline_browser.find_element(By.TAG_NAME, "body").text
    assert "Due list: valves to replace by flight cycles or date" in body
    assert "Add a lab batch (JSON or CSV), all or nothing" in body
    base = live_server.base_url
    outside = [u for u in _resources(offline_browser) if not u.startswith(base)]
    assert outside == []
