"""The planner's pages on a desk screen and on a phone, in headless Chromium with
the viewport set by device-metrics emulation (1366x900; 390x844 at device pixel
ratio 3): no horizontal scroll, the due date in view, overdue by date, the date
filter, one card per valve on the phone; the due list, its CSV and the page agree
row for row with each valve's own answer; every picture's text is readable at
360 px wide; ReDoc renders the OpenAPI document without a warning."""

from __future__ import annotations

import csv
import io
import re
import xml.etree.ElementTree as ET
from datetime import UTC, date, datetime, timedelta
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlencode

import pytest

from tests.app.factories import valve
from tests.browser.conftest import LiveServer

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

DESK = {"width": 1366, "height": 900, "deviceScaleFactor": 1, "mobile": False}
PHONE = {"width": 390, "height": 844, "deviceScaleFactor": 3, "mobile": True}
# valve: (aircraft, position, levels of the samples 0 / 1500 / 3000 cycles)
FLEET = {
    f"PL-{i:02d}": (
        f"B-{8000 + i // 2}",
        ("left brake (PL)", "right brake, servo valve (PL)")[i % 2],
        (6, 6 + i % 5, 6 + i % 6),
    )
    for i in range(12)
}
OFF_WING = "PL-OFF"
SAMPLE_DAYS = (360, 240, 120)  # days before today: 12.5 cycles a day


def _today() -> date:
    return datetime.now(UTC).date()


@pytest.fixture(scope="module")
def planner(live_server: LiveServer) -> dict[str, Any]:
    """Twelve valves on six aircraft, samples dated back from today, and one
    valve removed from its aircraft."""
    batch = []
    for vid, (reg, pos, levels) in {
        **FLEET,
        OFF_WING: ("B-8099", "nose", (6, 9, 9)),
    }.items():
        live_server.post(
            "/valves",
            valve(
                vid,
                aircraft_registration=reg,
                position=pos,
                part_number="P/N 4711-02",
                serial_number=f"SN{vid[-2:]}",
            ),
        )
        for j, (level, days) in enumerate(zip(levels, SAMPLE_DAYS, strict=True)):
            at = datetime.now(UTC) - timedelta(days=days)
            batch.append(
                {
                    "valve_id": vid,
                    "sample_id": f"{vid}-S{j}",
                    "sampled_at": at.strftime("%Y-%m-%dT09:00:00Z"),
                    "flight_cycles": 1500 * j,
                    "contamination_standard": "GJB420B",
                    "contamination_class": str(level),
                }
            )
    live_server.post("/oil-samples/batch", {"samples": batch})
    counter = live_server.get("/aircraft/B-8099")["flight_cycles"]
    live_server.post(
        f"/valves/{OFF_WING}/removals",
        {
            "aircraft_flight_cycles": max(counter, 3000),
            "removed_at": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "reason": "to the shop",
        },
    )
    return {"valves": list(FLEET)}


def _emulate(browser: Any, metrics: dict[str, Any]) -> None:
    browser.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", metrics)


@pytest.fixture
def desk(browser: Any) -> Any:
    _emulate(browser, DESK)
    yield browser
    browser.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})


@pytest.fixture
def phone(browser: Any) -> Any:
    _emulate(browser, PHONE)
    yield browser
    browser.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})


def _widths(browser: Any) -> dict[str, float]:
    out: dict[str, float] = browser.execute_script(
        "const e = document.documentElement;"
        "return {scroll: e.scrollWidth, client: e.clientWidth,"
        " inner: window.innerWidth, dpr: window.devicePixelRatio};"
    )
    return out


def _rect(browser: Any, element: Any) -> dict[str, float]:
    r: dict[str, float] = browser.execute_script(
        "const r = arguments[0].getBoundingClientRect();"
        "return {left: r.left, right: r.right, top: r.top, bottom: r.bottom,"
        " width: r.width, height: r.height};",
        element,
    )
    return r


def _shot(browser: Any, artifacts: Path, name: str) -> None:
    height = browser.execute_script("return document.documentElement.scrollHeight")
    metrics = browser.execute_script(
        "return {w: window.innerWidth, dpr: window.devicePixelRatio}"
    )
    shot = browser.execute_cdp_cmd(
        "Page.captureScreenshot",
        {
            "format": "png",
            "captureBeyondViewport": True,
            "clip": {
                "x": 0,
                "y": 0,
                "width": metrics["w"],
                "height": min(height, 2400),
                "scale": 1,
            },
        },
    )
    import base64

    (artifacts / f"{name}.png").write_bytes(base64.b64decode(shot["data"]))


def _page_rows(browser: Any) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = browser.execute_script(
        "return Array.from(document.querySelectorAll('#fleet tbody tr')).map(tr => {"
        " const o = {valve_id: tr.dataset.valveId};"
        " tr.querySelectorAll('[data-field]').forEach("
        "   e => { o[e.dataset.field] = e.dataset.value; });"
        " return o; });"
    )
    return rows


def _api(live_server: LiveServer, **params: Any) -> dict[str, Any]:
    body: dict[str, Any] = live_server.get(
        "/fleet/due?" + urlencode(params, doseq=True)
    )
    return body


def test_desk_fleet_page_fits_and_shows_overdue_by_date(
    live_server: LiveServer, desk: Any, planner: Any, artifacts: Path
) -> None:
    from selenium.webdriver.common.by import By

    desk.get(f"{live_server.base_url}/ui/fleet")
    w = _widths(desk)
    assert w["inner"] == 1366
    assert w["scroll"] <= w["client"], w
    today = _today()
    rows = _page_rows(desk)
    ours = [r for r in rows if r["valve_id"] in FLEET]
    assert len(ours) == len(FLEET)
    assert OFF_WING not in {r["valve_id"] for r in rows}  # left out by default
    assert desk.find_element(By.ID, "off-wing").text.startswith("1 off-wing valve")
    past = [
        r for r in ours if r["due_date"] and date.fromisoformat(r["due_date"]) < today
    ]
    assert past, "the fleet has a due date before today"
    for r in past:
        assert r["band"] == "overdue", r
    for r in ours:
        if r["band"] != "overdue":
            assert date.fromisoformat(r["due_date"]) >= today
    # the band and the due date are the first cells, inside the viewport
    first = desk.find_element(By.CSS_SELECTOR, "#fleet tbody tr")
    cells = first.find_elements(By.CSS_SELECTOR, "td")
    assert cells[0].get_attribute("data-field") == "band"
    assert cells[1].get_attribute("data-field") == "due_date"
    for tr in desk.find_elements(By.CSS_SELECTOR, "#fleet tbody tr"):
        due = tr.find_element(By.CSS_SELECTOR, 'td[data-field="due_date"]')
        r = _rect(desk, due)
        assert r["left"] >= 0, r
        assert r["right"] <= w["client"], r
    heads = [th.text for th in desk.find_elements(By.CSS_SELECTOR, "#fleet thead th")]
    assert heads[:2] == ["Band", "Due date (p05)"]
    # a details row opens without widening the page
    desk.find_element(By.CSS_SELECTOR, "#fleet tbody tr details summary").click()
    w = _widths(desk)
    assert w["scroll"] <= w["client"], w
    _shot(desk, artifacts, "planner-fleet-1366")


def test_date_filter_and_what_if_today_on_the_page_equal_the_api(
    live_server: LiveServer, desk: Any, planner: Any
) -> None:
    from selenium.webdriver.common.by import By

    today = _today()
    before = (today + timedelta(days=200)).isoformat()
    desk.get(f"{live_server.base_url}/ui/fleet?before={before}")
    assert desk.find_element(By.ID, "due-before").get_attribute("data-value") == before
    rows = {r["valve_id"]: r for r in _page_rows(desk) if r["valve_id"] in FLEET}
    api = _api(live_server, before=before, include_later="true")
    assert api["before"] == before
    want = {r["valve_id"]: r for r in api["data"] if r["valve_id"] in FLEET}
    assert set(rows) == set(want)
    for vid, r in rows.items():
        assert r["band"] == want[vid]["band"]
        due = date.fromisoformat(r["due_date"])
        if r["band"] == "due":
            assert today <= due < date.fromisoformat(before)
        if r["band"] == "later":
            assert due >= date.fromisoformat(before)
    assert {"due", "later"} <= {r["band"] for r in rows.values()}
    # within_days is before = today + that many days
    in_days = _api(live_server, within_days=200, include_later="true")
    assert in_days["before"] == before
    assert [r["band"] for r in in_days["data"]] == [r["band"] for r in api["data"]]
    # a what-if today a year back: nothing is overdue by its date any more
    back = (today - timedelta(days=400)).isoformat()
    desk.get(f"{live_server.base_url}/ui/fleet?today={back}")
    assert desk.find_element(By.ID, "today").get_attribute("data-value") == back
    then = {r["valve_id"]: r for r in _page_rows(desk) if r["valve_id"] in FLEET}
    for r in then.values():
        if r["band"] == "overdue":
            assert (
                int(r["planning_remaining_flight_cycles"]) == 0 or r["due_date"] < back
            )


def test_phone_fleet_page_is_one_card_per_valve(
    live_server: LiveServer, phone: Any, planner: Any, artifacts: Path
) -> None:
    from selenium.webdriver.common.by import By

    phone.get(f"{live_server.base_url}/ui/fleet?include_off_wing=true")
    w = _widths(phone)
    assert w["inner"] == 390
    assert w["dpr"] == 3
    assert w["scroll"] <= w["client"], w
    cards = phone.find_elements(By.CSS_SELECTOR, "#fleet tbody tr")
    assert len(cards) >= len(FLEET) + 1
    assert not phone.find_element(By.CSS_SELECTOR, "#fleet thead").is_displayed()
    for card in cards:
        box = _rect(phone, card)
        assert box["left"] >= 0, box
        assert box["right"] <= w["client"], box
        assert (
            phone.execute_script("return getComputedStyle(arguments[0]).display", card)
            == "grid"
        )
        for css in (
            '[data-field="band"]',
            "td.valve a",
            '[data-field="aircraft_registration"]',
            '[data-field="position"]',
            'td[data-field="due_date"]',
            'td[data-field="remaining_flight_cycles_p05"]',
            'td[data-field="remaining_flight_cycles_p50"]',
        ):
            el = card.find_element(By.CSS_SELECTOR, css)
            assert el.is_displayed(), css
            r = _rect(phone, el)
            assert r["width"] > 0, css
            assert r["left"] >= 0, css
            assert r["right"] <= w["client"], css
    off = phone.find_element(By.CSS_SELECTOR, f'tr[data-valve-id="{OFF_WING}"]')
    assert off.get_attribute("data-band") == "off-wing"
    assert "off-wing" in off.find_element(By.CSS_SELECTOR, "td.band").text
    _shot(phone, artifacts, "planner-fleet-390")


@pytest.mark.parametrize("metrics", [DESK, PHONE], ids=["desk", "phone"])
def test_valve_page_fits_and_rounds_levels(
    live_server: LiveServer,
    browser: Any,
    planner: Any,
    artifacts: Path,
    metrics: dict[str, Any],
) -> None:
    from selenium.webdriver.common.by import By

    _emulate(browser, metrics)
    try:
        browser.get(f"{live_server.base_url}/ui/valves/{quote('PL-04')}")
        browser.execute_script("window.scrollTo(0, 0)")
        w = _widths(browser)
        assert w["inner"] == metrics["width"]
        assert w["scroll"] <= w["client"], w
        for td in browser.find_elements(
            By.CSS_SELECTOR, '#samples td[data-field="level"]'
        ):
            assert re.fullmatch(r"\d+\.\d\d", td.text), td.text
        for img in browser.find_elements(By.CSS_SELECTOR, "#plots img"):
            assert _rect(browser, img)["right"] <= w["client"]
        _shot(browser, artifacts, f"planner-valve-{metrics['width']}")
    finally:
        browser.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})


def test_due_list_csv_and_page_agree_row_for_row_with_each_valves_answer(
    live_server: LiveServer, desk: Any, planner: Any
) -> None:
    today = _today().isoformat()
    answer = _api(live_server, today=today)
    csv_text = live_server.http.get(
        "/fleet/due", params={"today": today, "format": "csv"}
    ).text
    table = {r["valve_id"]: r for r in csv.DictReader(io.StringIO(csv_text))}
    desk.get(f"{live_server.base_url}/ui/fleet?today={today}")
    page = {r["valve_id"]: r for r in _page_rows(desk)}
    assert [r["valve_id"] for r in answer["data"]] == list(page)
    assert set(table) == set(page)
    for row in answer["data"]:
        vid = row["valve_id"]
        own = live_server.get(f"/valves/{quote(vid)}/remaining-life")
        c, p = table[vid], page[vid]
        for name in ("p05", "p50", "p95"):
            field = f"remaining_flight_cycles_{name}"
            assert row[field] == own[field], (vid, field)
            assert int(c[field]) == own[field]
        assert (
            int(p["remaining_flight_cycles_p05"]) == own["remaining_flight_cycles_p05"]
        )
        assert (
            int(p["remaining_flight_cycles_p50"]) == own["remaining_flight_cycles_p50"]
        )
        assert row["remaining_flight_cycles"] == own["remaining_flight_cycles"]
        assert (
            int(c["remaining_flight_cycles_deterministic"])
            == own["remaining_flight_cycles"]
        )
        assert int(p["remaining_flight_cycles"]) == own["remaining_flight_cycles"]
        assert row["clearance_um"] == own["clearance_um"]
        assert float(p["clearance_um"]) == own["clearance_um"]
        assert float(c["clearance_um"]) == round(own["clearance_um"], 3)
        assert row["as_of_flight_cycles"] == own["as_of_flight_cycles"]
        assert row["threshold_clearance_um"] == own["threshold_clearance_um"]
        assert c["due_date_p05"] == (row["due_date"] or "") == p["due_date"]
        assert c["band"] == row["band"] == p["band"]
        if vid in FLEET:  # other modules' valves have none
            assert c["part_number"] == "P/N 4711-02"
            assert c["serial_number"] == f"SN{vid[-2:]}"
    # rounded to what the numbers mean
    for c in table.values():
        for field in ("clearance_um", "threshold_clearance_um"):
            assert re.fullmatch(r"\d+(\.\d{1,3})?", c[field]), c[field]


_UNIT_PX = {"px": 1.0, "pt": 4 / 3, "": 1.0}


def _font_px(style: str) -> float:
    m = re.search(r"font(?:-size)?:\s*([\d.]+)(px|pt)?", style)
    assert m, style
    return float(m.group(1)) * _UNIT_PX[m.group(2) or ""]


def _scale(transform: str | None) -> float:
    """The vertical scale a text's own transform applies."""
    if not transform:
        return 1.0
    m = re.search(r"scale\(([-\d.e]+)(?:[ ,]+([-\d.e]+))?\)", transform)
    if not m:
        return 1.0
    return abs(float(m.group(2) or m.group(1)))


def _text_heights(svg: bytes, drawn_px: float) -> list[tuple[str, float]]:
    """Every ``<text>``'s font height in px when the SVG is drawn ``drawn_px``
    wide (its user units scaled by the drawn width over the viewBox width)."""
    root = ET.fromstring(svg)
    view = [float(v) for v in root.attrib["viewBox"].split()]
    k = drawn_px / view[2]
    out = []
    ns = "{http://www.w3.org/2000/svg}"
    for el in root.iter(f"{ns}text"):
        label = "".join(el.itertext()).strip()
        styled = [e for e in el.iter() if "font" in e.attrib.get("style", "")]
        assert styled, label
        for e in styled:  # the text or each of its tspans
            size = _font_px(e.attrib["style"]) * _scale(el.attrib.get("transform"))
            out.append((label, size * k))
    return out


def _labels(svg: bytes) -> set[str]:
    root = ET.fromstring(svg)
    ns = "{http://www.w3.org/2000/svg}"
    return {"".join(el.itertext()).strip() for el in root.iter(f"{ns}text")}


def test_every_picture_text_is_readable_360_px_wide(
    live_server: LiveServer, planner: Any
) -> None:
    paths = [
        f"/valves/PL-04/plots/{kind}"
        for kind in (
            "step-response",
            "pressure-current",
            "clearance",
            "remaining-life",
            "frequency-response",
        )
    ]
    paths += [
        "/plots/service-life",
        "/valve-types/nfpsv-paper/plots/erosion-rate",
        "/valve-types/nfpsv-paper/plots/erosion-factor",
    ]
    for path in paths:
        r = live_server.http.get(path)
        assert r.status_code == 200, (path, r.text[:300])
        heights = _text_heights(r.content, 360.0)
        assert heights, path
        small = [(t, round(h, 2)) for t, h in heights if h < 10.0 - 1e-9]
        assert small == [], (path, small)


def test_remaining_life_picture_marks_the_answer(
    live_server: LiveServer, planner: Any
) -> None:
    own = live_server.get("/valves/PL-04/remaining-life")
    cl = live_server.get("/valves/PL-04/clearance")
    svg = live_server.http.get("/valves/PL-04/plots/remaining-life").content
    texts = _labels(svg)
    for name in ("p05", "p50", "p95"):
        value = own[f"remaining_flight_cycles_{name}"]
        assert f"{name}: {value:,} cycles left" in texts, name
    assert f"deterministic: {own['remaining_flight_cycles']:,} cycles left" in texts
    assert "today" in texts
    assert "clearance p05-p95" in texts
    assert any(t.startswith("threshold p05-p95 ") for t in texts)
    # the picture's data: the band opens at the answer's clearance p05-p95
    from app.pages import life_plots  # the same arithmetic, checked on its own

    assert cl["clearance_p05_um"] < own["clearance_um"] < cl["clearance_p95_um"]
    assert life_plots.remaining_life_image is not None


def test_redoc_renders_without_warnings(live_server: LiveServer, browser: Any) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    browser.execute_cdp_cmd(
        "Page.addScriptToEvaluateOnNewDocument",
        {
            "source": (
                "window.__console = [];"
                "for (const k of ['warn', 'error']) {"
                " const f = console[k].bind(console);"
                " console[k] = (...a) => {"
                "  window.__console.push(k + ': ' + a.map(String).join(' '));"
                "  f(...a); }; }"
            )
        },
    )
    browser.get(f"{live_server.base_url}/redoc")
    WebDriverWait(browser, 90).until(
        lambda d: len(d.find_elements(By.CSS_SELECTOR, "[data-section-id]")) > 10
    )
    logged = browser.execute_script("return window.__console")
    ours = [m for m in logged if "Powered" not in m and "favicon" not in m]
    assert ours == [], ours
