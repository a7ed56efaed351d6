"""The valve and fleet pages in headless Chromium against a live server.

Checks that the numbers shown equal the JSON API's (read over HTTP from the same
server), that every plot image loaded (``naturalWidth > 0``), that the pages
need no JavaScript, and saves screenshots to ``test-artifacts/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import quote

import pytest

from tests.app.factories import sample, valve
from tests.browser.conftest import LiveServer, click_and_load

pytestmark = [pytest.mark.browser, pytest.mark.timeout(180)]

LEVELS = {"BV-1001": [6, 7, 8], "BV-1002": [6, 9], "BV-1003": [5, 6]}
EMPTY = "BV-1099"


@pytest.fixture(scope="module")
def fleet(live_server: LiveServer) -> dict[str, Any]:
    """Three valves with histories and one without samples, posted over HTTP."""
    batch = []
    for vid, levels in LEVELS.items():
        live_server.post("/valves", valve(vid, aircraft_registration="B-6620"))
        for i, level in enumerate(levels):
            batch.append(
                sample(f"{vid}-L{i}", 1500 * i, level, valve_id=vid)
                | {"sampled_at": f"2025-{i + 1:02d}-10T09:00:00Z"}
            )
    live_server.post("/valves", valve(EMPTY))
    live_server.post("/oil-samples/batch", {"samples": batch})
    return {"valves": [*LEVELS, EMPTY]}


def _shown(browser: Any, field: str) -> tuple[str, str]:
    """(data-value, text) of the first element showing ``field``."""
    from selenium.webdriver.common.by import By

    el = browser.find_element(By.CSS_SELECTOR, f'[data-field="{field}"]')
    return str(el.get_attribute("data-value")), str(el.text)


def _images_loaded(browser: Any) -> list[dict[str, Any]]:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(browser, 60).until(
        lambda d: d.execute_script(
            "return Array.from(document.images).every(i => i.complete)"
        )
    )
    images: list[dict[str, Any]] = browser.execute_script(
        "return Array.from(document.images).map(i => ({src: i.currentSrc,"
        " width: i.naturalWidth, height: i.naturalHeight}))"
    )
    return images


def _screenshot(browser: Any, artifacts: Path, name: str) -> Path:
    height = browser.execute_script("return Math.max(document.body.scrollHeight, 800)")
    browser.set_window_size(1280, min(int(height) + 40, 6000))
    path = artifacts / f"{name}.png"
    assert browser.save_screenshot(str(path))
    browser.set_window_size(1280, 1000)
    return path


def test_valve_page_matches_the_api(
    live_server: LiveServer, browser: Any, fleet: dict[str, Any], artifacts: Path
) -> None:
    from selenium.webdriver.common.by import By

    vid = "BV-1001"
    browser.get(f"{live_server.base_url}/ui/valves/{quote(vid, safe='')}")
    assert browser.find_element(By.ID, "valve-id").text == vid
    clearance = live_server.get(f"/valves/{vid}/clearance")
    life = live_server.get(f"/valves/{vid}/remaining-life")
    for field in ("clearance_um", "clearance_p05_um", "clearance_p95_um", "erosion_um"):
        value, text = _shown(browser, field)
        assert float(value) == clearance[field], field
        assert text == f"{clearance[field]:,.3f} µm", field
    value, text = _shown(browser, "threshold_clearance_um")
    assert float(value) == clearance["threshold_clearance_um"]
    for field in (
        "remaining_flight_cycles",
        "remaining_flight_cycles_p05",
        "remaining_flight_cycles_p50",
        "remaining_flight_cycles_p95",
    ):
        value, text = _shown(browser, field)
        assert int(value) == life[field], field
        assert text == f"{life[field]:,}", field
    dynamics = live_server.get(f"/valves/{vid}/frequency-response")
    for field in ("bandwidth_hz", "bandwidth_new_hz"):
        value, text = _shown(browser, field)
        assert float(value) == dynamics[field], field
        assert text == f"{dynamics[field]:,.2f} Hz", field
    images = _images_loaded(browser)
    assert len(images) == 5  # with the frequency response
    for img in images:
        assert img["width"] > 0, img
        assert "/plots/" in img["src"], img
    rows = browser.find_elements(By.CSS_SELECTOR, "#samples tbody tr")
    assert len(rows) == len(LEVELS[vid])
    assert rows[0].text.startswith(f"{vid}-L{len(LEVELS[vid]) - 1}")  # latest first
    _screenshot(browser, artifacts, "valve-page")


def test_valve_page_without_samples(
    live_server: LiveServer, browser: Any, fleet: dict[str, Any], artifacts: Path
) -> None:
    from selenium.webdriver.common.by import By

    browser.get(f"{live_server.base_url}/ui/valves/{EMPTY}")
    assert "No oil samples yet" in browser.find_element(By.ID, "no-samples").text
    r = live_server.http.get(f"/valves/{EMPTY}/remaining-life")
    assert r.status_code == 409
    for img in _images_loaded(browser):
        assert img["width"] > 0, img
    _screenshot(browser, artifacts, "valve-page-no-samples")


def test_fleet_page_ranks_like_the_api_and_links(
    live_server: LiveServer, browser: Any, fleet: dict[str, Any], artifacts: Path
) -> None:
    from selenium.webdriver.common.by import By

    # other modules add valves to the session's server: this module's aircraft
    api = live_server.get("/fleet/due?aircraft_registration=B-6620")
    browser.get(f"{live_server.base_url}/ui/fleet?aircraft_registration=B-6620")
    rows = browser.find_elements(By.CSS_SELECTOR, "#fleet tbody tr")
    assert [r.get_attribute("data-valve-id") for r in rows] == [
        e["valve_id"] for e in api["data"]
    ]
    assert len(rows) == len(LEVELS)
    for row, entry in zip(rows, api["data"], strict=True):
        remaining = '[data-field="remaining_flight_cycles"]'
        cell = row.find_element(By.CSS_SELECTOR, remaining)
        assert (
            int(str(cell.get_attribute("data-value")))
            == entry["remaining_flight_cycles"]
        )
        shown = str(cell.get_attribute("textContent")).strip()  # in its details
        assert shown == f"{entry['remaining_flight_cycles']:,}"
        clr = row.find_element(By.CSS_SELECTOR, '[data-field="clearance_um"]')
        assert float(str(clr.get_attribute("data-value"))) == entry["clearance_um"]
    assert "1 valve without oil samples" in browser.page_source
    _screenshot(browser, artifacts, "fleet-page")
    first = api["data"][0]["valve_id"]
    click_and_load(browser, f'#fleet a[href$="/ui/valves/{first}"]')
    assert browser.current_url.endswith(f"/ui/valves/{first}")
    assert browser.find_element(By.ID, "valve-id").text == first


def test_pages_work_without_javascript(
    live_server: LiveServer, browser: Any, fleet: dict[str, Any]
) -> None:
    """No <script> anywhere: the pages are plain server-rendered HTML."""
    for path in ("/ui/fleet", "/ui/valves/BV-1002"):
        browser.get(f"{live_server.base_url}{path}")
        assert browser.execute_script("return document.scripts.length") == 0
        assert (
            browser.execute_script("return document.styleSheets.length") == 1
        )  # the plain CSS loaded
