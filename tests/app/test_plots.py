"""Plot endpoints and pages, in process over a database built by the migrations.

The pictures are backend-agnostic (they read through the services, which the
service tests run on both databases), so these run on SQLite only to stay fast.
"""

from __future__ import annotations

import itertools
import math
import re
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from typing import Any

import pytest

from app import plots
from app.pages.curves import clearance_curve, forecast_path
from app.plots.data import ClearancePlot, StepResponsePlot, StepTrace
from tests.app.factories import assert_envelope, create_valve, sample, valve

SVG = "{http://www.w3.org/2000/svg}"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

VALVE_PLOTS = {
    "step-response": ["Brake pressure [MPa]", "Flapper offset [µm]", "Time [ms]"],
    "pressure-current": ["Brake pressure [MPa]", "Current [mA]"],
    "clearance": ["Nozzle-flapper clearance [µm]", "Flight cycles"],
    "remaining-life": ["Nozzle-flapper clearance [µm]", "Flight cycles"],
}


@pytest.fixture(params=["sqlite"])
def backend(request: pytest.FixtureRequest) -> str:
    """SQLite only (see the module docstring)."""
    return str(request.param)


def svg_text(body: bytes) -> tuple[str, str, list[str]]:
    """Parse an SVG; return its <title>, <desc> and every <text>'s content."""
    root = ET.fromstring(body)
    assert root.tag == f"{SVG}svg"
    title = root.find(f"{SVG}title")
    desc = root.find(f"{SVG}desc")
    assert title is not None, "the SVG has no <title>"
    assert title.text
    texts = ["".join(e.itertext()) for e in root.iter(f"{SVG}text")]
    return title.text, desc.text if desc is not None and desc.text else "", texts


@pytest.fixture
def worn(client: Any) -> dict[str, Any]:
    """A valve with a worsening history (model.md sec 7's worked example)."""
    create_valve(client, "BV-0001")
    r = client.post(
        "/oil-samples/batch",
        json={
            "samples": [
                sample("LAB-1", 0, 6, valve_id="BV-0001"),
                sample("LAB-2", 4000, 8, valve_id="BV-0001"),
                sample("LAB-3", 5000, 8, valve_id="BV-0001"),
            ]
        },
    )
    assert r.status_code == 201, r.text
    return {"valve_id": "BV-0001"}


@pytest.mark.parametrize("kind", sorted(VALVE_PLOTS))
def test_valve_plot_svg_has_title_and_axis_labels_with_units(
    client: Any, worn: dict[str, Any], kind: str
) -> None:
    r = client.get(f"/valves/{worn['valve_id']}/plots/{kind}")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/svg+xml"
    title, desc, texts = svg_text(r.content)
    assert "BV-0001" in title
    for label in VALVE_PLOTS[kind]:
        assert label in texts, (label, texts)
    assert desc
    assert b"dc:date" not in r.content  # no dates: deterministic output


@pytest.mark.parametrize("kind", sorted(VALVE_PLOTS))
def test_valve_plot_png(client: Any, worn: dict[str, Any], kind: str) -> None:
    r = client.get(f"/valves/{worn['valve_id']}/plots/{kind}?format=png")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    assert r.content.startswith(PNG_MAGIC)
    assert len(r.content) > 10_000
    assert "default-src 'none'" in r.headers["content-security-policy"]


def test_plots_show_the_apis_numbers(client: Any, worn: dict[str, Any]) -> None:
    vid = worn["valve_id"]
    cl = client.get(f"/valves/{vid}/clearance").json()
    rl = client.get(f"/valves/{vid}/remaining-life").json()
    _, _, texts = svg_text(client.get(f"/valves/{vid}/plots/clearance").content)
    joined = " ".join(texts)
    assert f"now: {cl['clearance_um']:.2f} µm" in joined
    assert f"failure threshold {cl['threshold_clearance_um']:.3f} µm" in joined
    assert "oil samples (3)" in joined
    fan = client.get(f"/valves/{vid}/plots/remaining-life").content
    _, _, texts = svg_text(fan)
    joined = " ".join(texts)
    assert f"{rl['remaining_flight_cycles']:,} cycles left" in joined
    for q in ("p05", "p50", "p95"):
        assert f"{q}: {rl[f'remaining_flight_cycles_{q}']:,} cycles left" in joined
    sim = client.get(f"/valves/{vid}/simulated-response").json()
    _, _, texts = svg_text(client.get(f"/valves/{vid}/plots/step-response").content)
    assert f"now, {sim['clearance_um']:.2f} µm" in texts


def test_clearance_curve_passes_through_the_ledger(
    client: Any, worn: dict[str, Any]
) -> None:
    cl = client.get(f"/valves/{worn['valve_id']}/clearance").json()
    xs, ys = clearance_curve(cl["initial_clearance_um"], cl["ledger"])
    assert xs[0] == 0.0
    assert ys[0] == cl["initial_clearance_um"]
    assert xs[-1] == cl["as_of_flight_cycles"]
    assert ys[-1] == pytest.approx(cl["clearance_um"], rel=1e-12)
    assert all(b >= a for a, b in itertools.pairwise(ys))  # wear only grows
    # model.md sec 7: 0-4000 cycles from level 6 to 8 erodes 2.66500 um (k from
    # the ledger's last, constant-level interval: 1000 cycles at level 8 = 4k).
    k = cl["ledger"][-1]["erosion_um"] / (1000 * 4)
    at_4000 = ys[xs.index(4000.0)]
    expected = 50.0 + 4000 * k * 3 / (2 * math.log(2))
    assert at_4000 == pytest.approx(expected, rel=1e-9)


def test_forecast_path_reaches_the_threshold_where_the_api_says(
    client: Any, worn: dict[str, Any]
) -> None:
    vid = worn["valve_id"]
    for scenario in ("hold", "schedule"):
        rl = client.get(f"/valves/{vid}/remaining-life?scenario={scenario}").json()
        cl = client.get(f"/valves/{vid}/clearance").json()
        k = cl["ledger"][-1]["erosion_um"] / (1000 * 4)
        path = forecast_path(
            scenario=scenario,
            as_of=rl["as_of_flight_cycles"],
            clearance_um=rl["clearance_um"],
            threshold_um=rl["threshold_clearance_um"],
            last_sample=rl["basis"]["last_sample_flight_cycles"],
            last_level=rl["basis"]["last_level"],
            depth_per_cycle_um=k,
        )
        assert path.clearance_um[-1] == pytest.approx(rl["threshold_clearance_um"])
        reach = path.flight_cycles[-1] - rl["as_of_flight_cycles"]
        assert math.floor(reach + 1e-6) == rl["remaining_flight_cycles"], scenario


@pytest.mark.parametrize("kind", sorted(VALVE_PLOTS))
def test_valve_without_samples_says_so(client: Any, kind: str) -> None:
    create_valve(client, "BV-NEW")
    for fmt in ("svg", "png"):
        r = client.get(f"/valves/BV-NEW/plots/{kind}?format={fmt}")
        assert r.status_code == 200, r.text
    r = client.get(f"/valves/BV-NEW/plots/{kind}")
    _title, desc, texts = svg_text(r.content)
    assert "No oil samples yet" in " ".join([*texts, desc]), texts


def test_type_plots(client: Any) -> None:
    r = client.get("/valve-types/nfpsv-paper/plots/erosion-rate")
    assert r.status_code == 200, r.text
    title, _, texts = svg_text(r.content)
    assert "nfpsv-paper" in title
    assert "Nozzle-flapper distance [µm]" in texts
    assert "Erosion rate [kg/(m²·s)]" in texts
    assert {"level 6", "level 7", "level 8", "level 9"} <= set(texts)
    assert client.get(
        "/valve-types/nfpsv-paper/plots/erosion-rate?format=png"
    ).content.startswith(PNG_MAGIC)

    r = client.get("/plots/service-life")
    assert r.status_code == 200, r.text
    api = client.post("/service-life", json={}).json()
    assert api["service_life_flight_cycles"] == 15091
    _, _, texts = svg_text(r.content)
    assert "service life 15,091 cycles" in texts
    assert "Contamination level [GJB420B level]" in texts
    assert "Nozzle-flapper clearance [µm]" in texts
    assert client.get("/plots/service-life?format=png").content.startswith(PNG_MAGIC)
    r = client.get("/plots/service-life?start_level=8&erosion_allowance_um=5")
    other = client.post(
        "/service-life", json={"start_level": 8, "erosion_allowance_um": 5}
    ).json()
    assert (
        f"service life {other['service_life_flight_cycles']:,} cycles"
        in (svg_text(r.content)[2])
    )


def test_unknown_valve_or_type_is_a_404_envelope(client: Any) -> None:
    for kind in VALVE_PLOTS:
        assert_envelope(client.get(f"/valves/NOPE/plots/{kind}"), 404, "ValveNotFound")
    assert_envelope(
        client.get("/valve-types/nope/plots/erosion-rate"), 404, "ValveTypeNotFound"
    )
    assert_envelope(
        client.get("/plots/service-life?valve_type=nope"), 404, "ValveTypeNotFound"
    )


def test_bad_query_is_a_422(client: Any, worn: dict[str, Any]) -> None:
    assert_envelope(client.get("/valves/BV-0001/plots/clearance?format=gif"), 422)
    assert_envelope(client.get("/plots/service-life?start_level=13"), 422)
    assert_envelope(client.get("/plots/service-life?valve_type=.."), 422)


def test_svg_is_deterministic_and_escapes_text() -> None:
    trace = StepTrace(
        "new <&> $x$", 50.0, [0.0, 0.1, 0.2], [0.0, 20.0, 21.0], [0, 1, 1]
    )
    data = StepResponsePlot("valve <script>", None, trace, 21.0, 20.0, 0.2, 60.0)
    a = plots.step_response(data)
    assert a == plots.step_response(data)
    title, _, texts = svg_text(a)
    assert title == "Step response: valve <script>"
    assert "new <&> $x$" in texts  # literal: no mathtext, escaped in XML
    empty = ClearancePlot("valve E", [], [], [], 61.0, 50.0)
    assert plots.clearance(empty, "png").startswith(PNG_MAGIC)


def test_openapi_documents_plots_and_hides_pages(client: Any) -> None:
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    for p in [
        *(f"/valves/{{valve_id}}/plots/{k}" for k in VALVE_PLOTS),
        "/valve-types/{type_id}/plots/erosion-rate",
        "/plots/service-life",
    ]:
        content = paths[p]["get"]["responses"]["200"]["content"]
        assert set(content) == {"image/svg+xml", "image/png"}, p
        assert "404" in paths[p]["get"]["responses"]
    assert not [p for p in paths if p.startswith("/ui")]


class _Cells(HTMLParser):
    """Collect data-field/data-value pairs and link targets from a page."""

    def __init__(self) -> None:
        super().__init__()
        self.values: dict[str, list[str]] = {}
        self.links: list[str] = []
        self.images: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if "data-field" in a:
            self.values.setdefault(str(a["data-field"]), []).append(
                str(a.get("data-value"))
            )
        if tag == "a" and a.get("href"):
            self.links.append(str(a["href"]))
        if tag == "img" and a.get("src"):
            self.images.append(str(a["src"]))


def _cells(html: str) -> _Cells:
    p = _Cells()
    p.feed(html)
    return p


def test_valve_page_shows_the_apis_numbers(client: Any, worn: dict[str, Any]) -> None:
    vid = worn["valve_id"]
    r = client.get(f"/ui/valves/{vid}")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/html")
    assert "script-src 'none'" in r.headers["content-security-policy"]
    cells = _cells(r.text)
    cl = client.get(f"/valves/{vid}/clearance").json()
    rl = client.get(f"/valves/{vid}/remaining-life").json()
    for field in ("clearance_um", "clearance_p05_um", "clearance_p95_um"):
        assert float(cells.values[field][0]) == cl[field], field
    for field in (
        "remaining_flight_cycles",
        "remaining_flight_cycles_p05",
        "remaining_flight_cycles_p50",
        "remaining_flight_cycles_p95",
        "predicted_failure_flight_cycles",
    ):
        assert int(cells.values[field][0]) == rl[field], field
    assert f"{cl['clearance_um']:,.3f} µm" in r.text
    assert f"{rl['remaining_flight_cycles']:,}" in r.text
    assert "LAB-3" in r.text
    fr = client.get(f"/valves/{vid}/frequency-response").json()
    for field in ("bandwidth_hz", "bandwidth_new_hz", "phase_90_new_hz"):
        assert float(cells.values[field][0]) == fr[field], field
    assert fr["bandwidth_hz"] < fr["bandwidth_new_hz"]
    assert float(cells.values["duty_current_ma"][0]) == 60.0  # the paper's duty
    assert float(cells.values["duty_duration_s"][0]) == 120.0
    assert len(cells.images) == 5
    for href in cells.links:  # every link of the page resolves
        if href.startswith("/") and not href.startswith("/docs"):
            assert client.get(href).status_code == 200, href
    for src in cells.images:
        img = client.get(src)
        assert img.status_code == 200
        assert img.headers["content-type"] == "image/svg+xml"


def test_valve_page_without_samples_and_unknown(client: Any) -> None:
    create_valve(client, "BV-NEW")
    r = client.get("/ui/valves/BV-NEW")
    assert r.status_code == 200
    assert "No oil samples yet" in r.text
    r = client.get("/ui/valves/NOPE")
    assert r.status_code == 404
    assert "text/html" in r.headers["content-type"]
    assert "NOPE" in r.text


def test_pages_escape_user_text(client: Any) -> None:
    # ids refuse a "/" (it would not survive a URL path): markup without one
    evil = "<img src=x onerror=alert(1)>"
    odd = "BV-<b>x<&"
    create_valve(client, odd, aircraft_registration=evil)
    from urllib.parse import quote

    r = client.post(
        f"/valves/{quote(odd, safe='')}/oil-samples",
        json=sample("S-<i>1<", 100, 7),
    )
    assert r.status_code == 201, r.text
    for url in (f"/ui/valves/{quote(odd, safe='')}", "/ui/fleet"):
        page = client.get(url)
        assert page.status_code == 200, page.text
        assert evil not in page.text
        assert "<b>x" not in page.text
        assert "&lt;img src=x onerror=alert(1)&gt;" in page.text
    links = _cells(client.get("/ui/fleet").text).links
    target = next(h for h in links if h.startswith("/ui/valves/"))
    assert client.get(target).status_code == 200


def test_fleet_page_ranks_like_the_api(client: Any) -> None:
    for vid, level in (("BV-A", 6), ("BV-B", 9), ("BV-C", 7)):
        create_valve(client, vid)
        r = client.post(
            f"/valves/{vid}/oil-samples", json=sample(f"{vid}-1", 1000, level)
        )
        assert r.status_code == 201, r.text
    create_valve(client, "BV-EMPTY")
    api = client.get("/fleet/due").json()
    r = client.get("/ui/fleet")
    assert r.status_code == 200
    order = re.findall(r'<tr data-valve-id="([^"]+)"', r.text)
    assert order == [e["valve_id"] for e in api["data"]] == ["BV-B", "BV-C", "BV-A"]
    cells = _cells(r.text)
    for field in ("remaining_flight_cycles", "remaining_flight_cycles_p05"):
        assert [int(v) for v in cells.values[field]] == [e[field] for e in api["data"]]
    assert "/ui/valves/BV-B" in cells.links
    assert "1 valve without oil samples" in r.text
    assert client.get("/ui/fleet?scenario=schedule").status_code == 200


def test_rendering_is_thread_safe_and_deterministic() -> None:
    """Figures rendered at once from a thread pool equal serial renders."""
    from concurrent.futures import ThreadPoolExecutor

    def data(i: int) -> StepResponsePlot:
        t = [k / 100 for k in range(41)]
        trace = StepTrace(
            f"trace {i}", 50.0 + i, t, [21 * min(1, x * 20) for x in t], t
        )
        return StepResponsePlot(f"valve T{i}", trace, trace, 21.0, 20.0, 0.2, 60.0)

    jobs = [(data(i % 3), "svg" if i % 2 else "png") for i in range(6)]
    serial = [plots.step_response(d, f) for d, f in jobs]
    with ThreadPoolExecutor(max_workers=6) as pool:
        parallel = list(pool.map(lambda j: plots.step_response(*j), jobs))
    assert parallel == serial


def test_valve_worn_beyond_the_model_still_gets_pictures(client: Any) -> None:
    create_valve(client, "BV-OLD", initial_clearance_um=60.0)
    r = client.post("/valves/BV-OLD/oil-samples", json=sample("S-OLD", 90_000, 12))
    assert r.status_code == 201, r.text
    worn = client.get(
        "/valves/BV-OLD/remaining-life", params={"condition_on_survival": "false"}
    )
    assert worn.json()["failed"] is True
    for kind in VALVE_PLOTS:
        r = client.get(f"/valves/BV-OLD/plots/{kind}")
        assert r.status_code == 200, (kind, r.text)
        svg_text(r.content)
    _, _, texts = svg_text(client.get("/valves/BV-OLD/plots/step-response").content)
    assert any("Not simulated at" in t for t in texts), texts
    assert client.get("/ui/valves/BV-OLD").status_code == 200


def test_the_service_starts_without_matplotlib() -> None:
    """matplotlib is imported on the first render, not with the app."""
    import subprocess
    import sys

    code = (
        "import sys, app.main; "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported at start'; "
        "from app import plots; plots.step_response; "
        "assert 'matplotlib' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_text_the_font_cannot_draw_is_replaced_not_warned(client: Any) -> None:
    """Fuzzed ids (CJK, a symbol outside the font) render without a warning
    (pytest turns warnings into errors) and the SVG stays valid XML; ids with
    non-characters or C1 controls are refused at the door (422)."""
    from urllib.parse import quote

    for refused in ("BV-\ufffe", "BV-\u0085"):
        assert client.post("/valves", json=valve(refused)).status_code == 422
    odd = "BV-\u4e2d\u6587-\U0001d11e"
    create_valve(client, odd)
    r = client.post(
        f"/valves/{quote(odd, safe='')}/oil-samples", json=sample("S-\u4e2d", 10, 6)
    )
    assert r.status_code == 201, r.text
    for kind in VALVE_PLOTS:
        for fmt in ("svg", "png"):
            r = client.get(f"/valves/{quote(odd, safe='')}/plots/{kind}?format={fmt}")
            assert r.status_code == 200, (kind, fmt, r.text)
        title, _, _ = svg_text(
            client.get(f"/valves/{quote(odd, safe='')}/plots/{kind}").content
        )
        assert "BV-\u4e2d\u6587" in title  # the accessible title keeps the id
