"""The planner's fleet page in headless Chromium: numbers equal GET /fleet/due's,
bands by text and shape, filters, the due-within box and sorting change the rows as
the API says, and the export link gives exactly the rows shown."""

from __future__ import annotations

import csv
import io
from typing import Any
from urllib.parse import urlencode

import pytest

from tests.app.factories import sample, valve
from tests.browser.conftest import LiveServer, click_and_load

pytestmark = [pytest.mark.browser, pytest.mark.timeout(240)]

PLANNER = {
    # valve: (aircraft, position, type, levels at 0 / 1500 / 3000 cycles)
    "PV-01": ("B-7001", "left main gear", "nfpsv-paper", (6, 9, 10)),
    "PV-02": ("B-7001", "right main gear", "nfpsv-paper", (6, 7, 7)),
    "PV-03": ("B-7002", "left main gear", "nfpsv-paper", (6, 8, 9)),
    "PV-04": ("B-7002", "nose gear, steering actuator", "nfpsv-steel", (6, 6, 6)),
    "PV-05": ("B-7003", "left main gear", "nfpsv-paper", (6, 6, 7)),
}


@pytest.fixture(scope="module")
def planner_fleet(live_server: LiveServer) -> None:
    batch = []
    for vid, (reg, pos, vtype, levels) in PLANNER.items():
        live_server.post(
            "/valves",
            valve(vid, aircraft_registration=reg, position=pos, valve_type=vtype),
        )
        for i, level in enumerate(levels):
            batch.append(
                sample(f"{vid}-S{i}", 1500 * i, level, valve_id=vid)
                | {"sampled_at": f"2026-0{i + 1}-01T08:00:00Z"}
            )
    live_server.post("/oil-samples/batch", {"samples": batch})


def _rows(browser: Any) -> list[dict[str, str]]:
    from selenium.webdriver.common.by import By

    out = []
    for tr in browser.find_elements(By.CSS_SELECTOR, "#fleet tbody tr"):
        row = {"valve_id": str(tr.get_attribute("data-valve-id"))}
        for td in tr.find_elements(By.CSS_SELECTOR, "[data-field]"):
            row[str(td.get_attribute("data-field"))] = str(
                td.get_attribute("data-value")
            )
            # the text as shown, or as a row's details show it when opened
            text = str(td.get_attribute("textContent")).strip()
            row[f"{td.get_attribute('data-field')}:text"] = text
        out.append(row)
    return out


TODAY = "2026-03-01"  # the day of the fleet's latest samples: a what-if today


def _api(live_server: LiveServer, **params: Any) -> list[dict[str, Any]]:
    query = {"today": TODAY, **params, "include_later": "true"}
    rows: list[dict[str, Any]] = live_server.get("/fleet/due?" + urlencode(query))[
        "data"
    ]
    return [r for r in rows if r["valve_id"] in PLANNER]


def _ours(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [r for r in rows if r["valve_id"] in PLANNER]


def test_numbers_and_bands_equal_the_api(
    live_server: LiveServer, browser: Any, planner_fleet: None, artifacts: Any
) -> None:
    # in service without a failure report no valve is failed (each conditioned
    # on having survived to its count): a week after the latest samples, PV-01's
    # due date (its p05, early March) has passed and PV-03's (mid-March) has not
    today = "2026-03-09"
    browser.get(
        f"{live_server.base_url}/ui/fleet?within_flight_cycles=3000&today={today}"
    )
    shown = _ours(_rows(browser))
    api = _api(live_server, within_flight_cycles=3000, today=today)
    assert [r["valve_id"] for r in shown] == [r["valve_id"] for r in api]
    assert not any(r["failed"] for r in api)
    for s, a in zip(shown, api, strict=True):
        for field in (
            "remaining_flight_cycles",
            "remaining_flight_cycles_p05",
            "remaining_flight_cycles_p50",
            "predicted_failure_flight_cycles",
            "as_of_flight_cycles",
        ):
            assert int(s[field]) == a[field], (s["valve_id"], field)
            assert s[f"{field}:text"] == f"{a[field]:,}"
        assert float(s["clearance_um"]) == a["clearance_um"]
        assert s["due_date"] == (a["due_date"] or "")
        assert s["band"] == a["band"]
        # the band by text and shape, not by colour alone
        text = s["band:text"]
        expected = {"overdue": "▲ OVERDUE", "due": "■ DUE", "later": "○ later"}
        assert text == expected[a["band"]]
    assert {"overdue", "due", "later"} <= {r["band"] for r in shown}
    from tests.browser.test_pages import _screenshot

    _screenshot(browser, artifacts, "fleet-planner")


def test_filters_and_due_within_change_rows_as_the_api_says(
    live_server: LiveServer, browser: Any, planner_fleet: None
) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    browser.get(f"{live_server.base_url}/ui/fleet?today={TODAY}")
    Select(browser.find_element(By.NAME, "aircraft_registration")).select_by_value(
        "B-7002"
    )
    box = browser.find_element(By.NAME, "within_flight_cycles")
    box.clear()
    box.send_keys("1000")
    click_and_load(browser, "#filters button[type=submit]")
    shown = _rows(browser)
    api = _api(live_server, aircraft_registration="B-7002", within_flight_cycles=1000)
    assert [r["valve_id"] for r in shown] == [r["valve_id"] for r in api]
    assert {r["valve_id"] for r in shown} == {"PV-03", "PV-04"}
    assert [r["band"] for r in shown] == [r["band"] for r in api]
    Select(browser.find_element(By.NAME, "position")).select_by_value("left main gear")
    Select(browser.find_element(By.NAME, "aircraft_registration")).select_by_value("")
    Select(browser.find_element(By.NAME, "valve_type")).select_by_value("nfpsv-paper")
    click_and_load(browser, "#filters button[type=submit]")
    shown = _rows(browser)
    api = _api(
        live_server,
        position="left main gear",
        valve_type="nfpsv-paper",
        within_flight_cycles=1000,
    )
    assert [r["valve_id"] for r in shown] == [r["valve_id"] for r in api]
    assert {r["valve_id"] for r in shown} >= {"PV-01", "PV-03", "PV-05"}


def test_sorting_by_a_column_header_and_the_export_is_what_is_shown(
    live_server: LiveServer, browser: Any, planner_fleet: None
) -> None:
    from selenium.webdriver.common.by import By

    browser.get(
        f"{live_server.base_url}/ui/fleet?within_flight_cycles=2000&today={TODAY}"
    )
    click_and_load(browser, 'th[data-sort="due_date"] a')
    asc = _rows(browser)
    api = _api(live_server, within_flight_cycles=2000, sort="due_date")
    assert [r["valve_id"] for r in asc] == [r["valve_id"] for r in api]
    click_and_load(browser, 'th[data-sort="due_date"] a')
    desc = _rows(browser)
    api_desc = _api(
        live_server, within_flight_cycles=2000, sort="due_date", order="desc"
    )
    assert [r["valve_id"] for r in desc] == [r["valve_id"] for r in api_desc]
    assert [r["valve_id"] for r in desc] != [r["valve_id"] for r in asc]
    header = browser.find_element(By.CSS_SELECTOR, 'th[data-sort="due_date"]')
    assert header.get_attribute("aria-sort") == "descending"
    href = browser.find_element(By.ID, "export-csv").get_attribute("href")
    r = live_server.http.get(str(href))
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/csv")
    exported = list(csv.DictReader(io.StringIO(r.text)))
    assert [e["valve_id"] for e in exported] == [r["valve_id"] for r in desc]
    for e, s in zip(exported, desc, strict=True):
        assert int(e["remaining_flight_cycles_p05"]) == int(
            s["remaining_flight_cycles_p05"]
        )
        assert e["due_date_p05"] == s["due_date"]


def test_positions_do_not_wrap(
    live_server: LiveServer, browser: Any, planner_fleet: None
) -> None:
    from selenium.webdriver.common.by import By

    browser.set_window_size(1280, 1000)
    browser.get(f"{live_server.base_url}/ui/fleet")
    for cell in browser.find_elements(
        By.CSS_SELECTOR, '#fleet td.where [data-field="position"]'
    ):
        lines = browser.execute_script(
            "const r = arguments[0].getClientRects(); const cs = "
            "getComputedStyle(arguments[0]); return Math.round(arguments[0]"
            ".getBoundingClientRect().height / parseFloat(cs.lineHeight))",
            cell,
        )
        assert lines <= 1, cell.get_attribute("outerHTML")
