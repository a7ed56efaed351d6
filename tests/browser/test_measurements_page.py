"""The valve page lists a valve's measurements with their consistency flag,
in headless Chromium against a live server."""

from __future__ import annotations

from typing import Any

import pytest

from tests.app.factories import sample, valve
from tests.browser.conftest import LiveServer

pytestmark = [pytest.mark.browser, pytest.mark.timeout(180)]


def test_valve_page_lists_measurements_and_the_flag(
    live_server: LiveServer, browser: Any
) -> None:
    from selenium.webdriver.common.by import By

    vid = "BV-1201"
    live_server.post("/valves", valve(vid))
    live_server.post(
        "/oil-samples/batch",
        {
            "samples": [
                sample(f"{vid}-L{i}", c, lv, valve_id=vid)
                for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
            ]
        },
    )
    for mid, value in (("TD-1201", 54.0), ("TD-1201-ODD", 45.0)):
        live_server.post(
            f"/valves/{vid}/measurements",
            {
                "measurement_id": mid,
                "kind": "clearance_um",
                "value": value,
                "flight_cycles": 4000 if mid == "TD-1201" else 3000,
                "measured_at": "2026-08-05T10:00:00Z",
                "source": "inspection",
            },
        )
    flagged = live_server.get(f"/valves/{vid}/remaining-life")[
        "inconsistent_measurements"
    ]
    assert "TD-1201-ODD" in flagged  # 45 µm: below the installed 50
    browser.get(f"{live_server.base_url}/ui/valves/{vid}")
    rows = browser.find_elements(By.CSS_SELECTOR, "#measurements tr[data-measurement]")
    assert [r.get_attribute("data-measurement") for r in rows] == [
        "TD-1201-ODD",
        "TD-1201",
    ]
    flags = {
        r.get_attribute("data-measurement"): r.find_element(
            By.CSS_SELECTOR, '[data-field="measurement_flag"]'
        ).text
        for r in rows
    }
    assert flags == {
        m: ("inconsistent" if m in flagged else "consistent") for m in flags
    }
    consistency = browser.find_element(By.ID, "consistency")
    assert consistency.get_attribute("data-value") == ("true" if flagged else "false")
