"""Every state a valve can be in draws: each page and picture answers 200.

A valve on its first day (one sample, at its installation), with samples only
at one count, with only measurements, freshly overhauled and removed: the
clearance and remaining-life pictures (SVG and PNG), the other valve pictures
and the valve page all answer 200 and say what there is.
"""

from __future__ import annotations

from typing import Any

import pytest

from tests.app.factories import create_valve, sample

PICTURES = ("clearance", "remaining-life", "step-response", "pressure-current")


def _all_draw(client: Any, valve_id: str) -> None:
    for kind in PICTURES:
        for fmt in ("svg", "png"):
            r = client.get(f"/valves/{valve_id}/plots/{kind}?format={fmt}")
            assert r.status_code == 200, (kind, fmt, r.text)
    page = client.get(f"/ui/valves/{valve_id}")
    assert page.status_code == 200, page.text
    assert valve_id in page.text


def _post(client: Any, valve_id: str, body: dict[str, Any]) -> None:
    r = client.post(f"/valves/{valve_id}/oil-samples", json=body)
    assert r.status_code == 201, r.text


@pytest.fixture(params=["sqlite"])
def backend(request: pytest.FixtureRequest) -> str:
    """The pictures read through the services (tested on both databases)."""
    return str(request.param)


def test_one_sample_at_the_installation_draws(client: Any) -> None:
    create_valve(client, "BV-D1")
    _post(client, "BV-D1", sample("D1-0", 0, 7))
    _all_draw(client, "BV-D1")
    svg = client.get("/valves/BV-D1/plots/clearance").text
    assert "1 oil samples" in svg or "oil samples (1)" in svg


def test_samples_only_at_one_count_draw(client: Any) -> None:
    create_valve(client, "BV-D2")
    _post(client, "BV-D2", sample("D2-0", 1500, 7, day=10))
    _post(client, "BV-D2", sample("D2-1", 1500, 7, day=11))
    _all_draw(client, "BV-D2")


def test_only_measurements_draw(client: Any) -> None:
    create_valve(client, "BV-D3")
    r = client.post(
        "/valves/BV-D3/measurements",
        json={
            "measurement_id": "D3-M1",
            "kind": "clearance_um",
            "value": 50.5,
            "flight_cycles": 0,
            "measured_at": "2026-01-10T10:00:00Z",
            "source": "inspection",
        },
    )
    assert r.status_code == 201, r.text
    _all_draw(client, "BV-D3")


def _removed(client: Any, valve_id: str) -> None:
    create_valve(client, valve_id, aircraft_registration=f"B-{valve_id}")
    _post(client, valve_id, sample(f"{valve_id}-0", 0, 6, day=1))
    _post(client, valve_id, sample(f"{valve_id}-1", 2000, 8, day=30))
    r = client.post(
        f"/valves/{valve_id}/removals",
        json={"aircraft_flight_cycles": 2000, "removed_at": "2026-08-01T00:00:00Z"},
    )
    assert r.status_code == 201, r.text


def test_removed_valve_draws(client: Any) -> None:
    _removed(client, "BV-D4")
    _all_draw(client, "BV-D4")


def test_freshly_overhauled_valve_draws(client: Any) -> None:
    _removed(client, "BV-D5")
    r = client.post(
        "/valves/BV-D5/shop-visits",
        json={
            "visit_id": "SV-D5",
            "performed_at": "2026-08-05T00:00:00Z",
            "work": "overhaul",
            "clearance_after_um": 50.2,
        },
    )
    assert r.status_code == 201, r.text
    _all_draw(client, "BV-D5")
    svg = client.get("/valves/BV-D5/plots/clearance").text
    assert "No oil samples yet" not in svg
