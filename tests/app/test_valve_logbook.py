"""The valve's story (``GET /valves/{valve_id}/history``) in time order with
every field the records hold, on SQLite and PostgreSQL."""

from __future__ import annotations

from typing import Any

from tests.app.factories import create_valve, sample


def _ok(r: Any, status: int = 201) -> dict[str, Any]:
    assert r.status_code == status, r.text
    return dict(r.json())


def test_history_in_time_order_with_every_field(client: Any) -> None:
    create_valve(client, "BV-L1", aircraft_registration="B-L1")
    for sid, c, lv in (("L1-0", 0, 6), ("L1-1", 2000, 7)):
        _ok(client.post("/valves/BV-L1/oil-samples", json=sample(sid, c, lv)))
    _ok(
        client.patch(
            "/aircraft/B-L1",
            json={"flight_cycles": 4000, "read_at": "2026-07-31T00:00:00Z"},
        ),
        200,
    )
    _ok(
        client.post(
            "/valves/BV-L1/removals",
            json={
                "aircraft_flight_cycles": 4000,
                "removed_at": "2026-08-01T10:00:00Z",
                "reason": "brake pressure low",
                "for_cause": True,
            },
        )
    )
    _ok(
        client.post(
            "/valves/BV-L1/shop-visits",
            json={
                "visit_id": "SV-L1",
                "performed_at": "2026-08-05T00:00:00Z",
                "work": "inspection",
                "findings": "flapper face eroded",
            },
        )
    )
    _ok(client.post("/aircraft", json={"registration": "B-L2", "flight_cycles": 100}))
    # the installation at 19:00, the teardown measurement at 09:00, one count
    _ok(
        client.post(
            "/valves/BV-L1/installations",
            json={
                "aircraft_registration": "B-L2",
                "aircraft_flight_cycles": 100,
                "installed_at": "2026-08-10T19:00:00Z",
            },
        )
    )
    _ok(
        client.post(
            "/valves/BV-L1/measurements",
            json={
                "measurement_id": "TD-L1",
                "kind": "clearance_um",
                "value": 52.0,
                "flight_cycles": 4000,
                "measured_at": "2026-08-10T09:00:00Z",
                "source": "inspection",
            },
        )
    )
    data = _ok(client.get("/valves/BV-L1/history"), 200)["data"]
    tail = [(e["kind"], e["record_id"]) for e in data if e["flight_cycles"] == 4000]
    assert [k for k, _ in tail] == [
        "removed",
        "shop_visit",
        "measurement",
        "installed",
    ], tail
    removed = next(e for e in data if e["kind"] == "removed")
    assert removed["detail"]["for_cause"] is True
    assert removed["detail"]["confirmed_failure"] is False
    assert removed["detail"]["reason"] == "brake pressure low"
    visit = next(e for e in data if e["kind"] == "shop_visit")
    assert visit["detail"]["findings"] == "flapper face eroded"
    dates = [e["at"] for e in data if e["at"] is not None]
    assert dates == sorted(dates)
