"""Measured valves' own posterior in the fleet answers:
``GET /fleet/due`` and ``GET /fleet/remaining-life`` give a valve with
measurements the quantiles of its own ``GET /valves/{id}/remaining-life``,
through real HTTP on SQLite and PostgreSQL.

Every valve is the README's BV-0042 history (levels 6, 7, 8 at 0, 2000, 4000
cycles, samples dated 100 cycles a day); a teardown at 4000 cycles reading 55 µm
(the oil alone says 52.67 µm) shortens the measured valve's life.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

import pytest

from tests.app.factories import sample, valve

T = "2026-08-05T10:00:00Z"


def _get(client: Any, path: str) -> dict[str, Any]:
    r = client.get(path)
    assert r.status_code == 200, r.text
    return dict(r.json())


def _measure(client: Any, vid: str, mid: str, value: float, **extra: Any) -> None:
    body = {
        "measurement_id": mid,
        "kind": "clearance_um",
        "value": value,
        "flight_cycles": 4000,
        "measured_at": T,
        "source": "inspection",
    } | extra
    r = client.post(f"/valves/{vid}/measurements", json=body)
    assert r.status_code == 201, r.text


def _row(answer: dict[str, Any], vid: str) -> dict[str, Any]:
    return next(r for r in answer["data"] if r["valve_id"] == vid)


def test_a_measured_valve_is_ranked_and_listed_on_its_own_posterior(
    client: Any,
) -> None:
    ids = ["M-1", "U-1"]
    for i, vid in enumerate(ids):
        r = client.post("/valves", json=valve(vid, aircraft_registration=f"B-{i}"))
        assert r.status_code == 201, r.text
    batch = [
        sample(f"{vid}-S{i}", c, lv, valve_id=vid)
        for vid in ids
        for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
    ]
    r = client.post("/oil-samples/batch", json={"samples": batch})
    assert r.status_code == 201, r.text
    due_all = "/fleet/due?include_later=true"
    before = _row(_get(client, due_all), "M-1")
    oil_only = _get(client, "/valves/M-1/remaining-life")
    assert before["remaining_flight_cycles_p05"] != 0
    assert _row(_get(client, "/fleet/remaining-life"), "M-1")["measurements"] == 0

    _measure(client, "M-1", "TD-1", 55.0)
    own = _get(client, "/valves/M-1/remaining-life")
    assert own["basis"]["measurements"] == 1
    assert own["remaining_flight_cycles_p50"] < oil_only["remaining_flight_cycles_p50"]
    names = ("p05", "p50", "p95")
    for basis in ("p05", "p50"):
        row = _row(_get(client, f"{due_all}&basis={basis}"), "M-1")
        for q in names:
            key = f"remaining_flight_cycles_{q}"
            assert row[key] == own[key], (basis, q)
        assert (
            row["planning_remaining_flight_cycles"]
            == own[f"remaining_flight_cycles_{basis}"]
        )
        assert row["as_of_flight_cycles"] == own["as_of_flight_cycles"] == 4000
        assert (
            row["predicted_failure_flight_cycles"]
            == 4000 + row["planning_remaining_flight_cycles"]
        )
    # the deterministic fields stay the oil-only answer's, as in its own answer
    row = _row(_get(client, due_all), "M-1")
    assert row["remaining_flight_cycles"] == own["remaining_flight_cycles"]
    assert row["remaining_flight_cycles_p50"] < before["remaining_flight_cycles_p50"]
    # the probability of failure before a date is read off the posterior: at
    # the date its posterior median is reached, one half (a day is 100 cycles)
    p50_row = _row(_get(client, f"{due_all}&basis=p50"), "M-1")
    half = dt.date.fromisoformat(p50_row["due_date"])
    prob = _row(_get(client, f"{due_all}&before={half}"), "M-1")
    assert prob["probability_failure_before"] == pytest.approx(0.5, abs=0.04)
    later = half + dt.timedelta(days=400)
    assert _row(_get(client, f"{due_all}&before={later}"), "M-1")[
        "probability_failure_before"
    ] == pytest.approx(1.0, abs=0.06)

    ranked = _get(client, "/fleet/remaining-life")
    entry = _row(ranked, "M-1")
    assert entry["measurements"] == 1
    for q in names:
        key = f"remaining_flight_cycles_{q}"
        assert entry[key] == own[key]
    assert entry["remaining_flight_cycles"] == own["remaining_flight_cycles"]
    # the unmeasured valve: the fleet Monte Carlo's row, as the due list's
    u_due = _row(_get(client, due_all), "U-1")
    u_entry = _row(ranked, "U-1")
    assert u_entry["measurements"] == 0
    for q in names:
        key = f"remaining_flight_cycles_{q}"
        assert u_entry[key] == u_due[key]

    # a second reading changes both fleet answers at once (memo keys)
    _measure(client, "M-1", "TD-2", 54.5, flight_cycles=3000)
    own2 = _get(client, "/valves/M-1/remaining-life")
    assert own2["basis"]["measurements"] == 2
    assert own2["remaining_flight_cycles_p50"] != own["remaining_flight_cycles_p50"]
    row2 = _row(_get(client, due_all), "M-1")
    entry2 = _row(_get(client, "/fleet/remaining-life"), "M-1")
    for q in names:
        key = f"remaining_flight_cycles_{q}"
        assert row2[key] == own2[key] == entry2[key]
    assert entry2["measurements"] == 2

    # voided, the valve is back on the fleet's oil-only row
    for mid in ("TD-1", "TD-2"):
        r = client.post(f"/measurements/{mid}/void", json={"reason": "wrong valve"})
        assert r.status_code == 201, r.text
    assert _get(client, "/valves/M-1/remaining-life") == oil_only
    row3 = _row(_get(client, due_all), "M-1")
    assert row3 == before
    assert _row(_get(client, "/fleet/remaining-life"), "M-1")["measurements"] == 0
