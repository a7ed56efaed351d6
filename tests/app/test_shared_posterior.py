"""One posterior per valve state for every answer that needs it, and the fleet's
bulk reads of measured valves, through real HTTP on
SQLite and PostgreSQL.

A second client on the same database is a second replica with an empty memo:
an answer computed one way on one replica is compared byte for byte with the
same answer computed another way on the other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from app.prognosis import inputs, measurement_posterior
from app.records import measurement_rows, records, valve_history
from tests.app.factories import create_valve, sample

T = "2026-08-05T10:00:00Z"


def _reading(mid: str, cycles: int, value: float) -> dict[str, Any]:
    return {
        "measurement_id": mid,
        "kind": "clearance_um",
        "value": value,
        "flight_cycles": cycles,
        "measured_at": T,
        "source": "inspection",
    }


def _post(client: Any, path: str, body: dict[str, Any]) -> None:
    r = client.post(path, json=body)
    assert r.status_code == 201, r.text


def _readme_history(client: Any, vid: str, reg: str) -> None:
    """The README's BV-0042 history: levels 6, 7, 8 at 0, 2000, 4000 cycles."""
    create_valve(client, vid, aircraft_registration=reg)
    batch = [
        sample(f"{vid}-S{i}", c, lv, valve_id=vid)
        for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
    ]
    r = client.post("/oil-samples/batch", json={"samples": batch})
    assert r.status_code == 201, r.text


def _body(client: Any, path: str) -> bytes:
    r = client.get(path)
    assert r.status_code == 200, r.text
    return bytes(r.content)


@pytest.fixture
def assimilations(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the posterior computations (``engine.assimilation.assimilate``
    as the service calls it): one entry per call."""
    calls: list[int] = []
    real = measurement_posterior.assimilate

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(measurement_posterior, "assimilate", counted)
    return calls


def test_clearance_and_remaining_life_share_one_posterior_whichever_comes_first(
    make_client: Callable[..., Any], assimilations: list[int]
) -> None:
    a = make_client()
    _readme_history(a, "M-1", "B-1")
    _post(a, "/valves/M-1/measurements", _reading("TD-1", 2000, 51.5))
    _post(a, "/valves/M-1/measurements", _reading("TD-2", 4000, 55.0))
    paths = ("/valves/M-1/clearance", "/valves/M-1/remaining-life")
    asof = "?at_flight_cycles=3000"

    first = {p: _body(a, p) for p in paths}  # clearance first
    assert len(assimilations) == 1
    assert {p: _body(a, p) for p in paths} == first  # memoised: no more
    assert len(assimilations) == 1
    b = make_client()  # a second replica, remaining life first
    second = {p: _body(b, p) for p in reversed(paths)}
    assert len(assimilations) == 2
    assert second == first
    # at another count: one more posterior for both answers, in either order
    at_a = {p: _body(a, p + asof) for p in paths}
    at_b = {p: _body(b, p + asof) for p in reversed(paths)}
    assert at_a == at_b
    assert len(assimilations) == 4

    clearance = a.get(paths[0]).json()
    rest = a.get(paths[1]).json()
    assert clearance["basis"]["measurements"] == rest["basis"]["measurements"] == 2
    assert clearance["clearance_um"] == rest["clearance_um"]
    assert clearance["basis"]["oil_only"]["clearance_um"] != clearance["clearance_um"]
    # oil only needs no posterior; the other scenario has its own
    oil = b.get(paths[1] + "?use_measurements=false").json()
    assert "inconsistent_with_history" not in oil
    assert oil["clearance_um"] == rest["basis"]["oil_only"]["clearance_um"]
    assert len(assimilations) == 4
    assert _body(b, paths[1] + "?scenario=schedule")
    assert len(assimilations) == 5

    # The due list's row of the valve is its remaining-life answer, from the
    # posterior its clearance answer computed (a third replica)
    c = make_client()
    _body(c, paths[0])
    assert len(assimilations) == 6
    due = c.get("/fleet/due?include_later=true").json()
    assert len(assimilations) == 6
    row = next(r for r in due["data"] if r["valve_id"] == "M-1")
    for q in ("p05", "p50", "p95"):
        key = f"remaining_flight_cycles_{q}"
        assert row[key] == rest[key]
    assert row["clearance_um"] == rest["clearance_um"]
    assert _body(c, paths[1]) == first[paths[1]]
    assert len(assimilations) == 6

    # A new reading is a new valve revision: one new posterior for both
    _post(a, "/valves/M-1/measurements", _reading("TD-3", 4000, 55.2))
    after = {p: _body(b, p) for p in paths}
    assert len(assimilations) == 7
    assert after != first
    assert {p: _body(a, p) for p in reversed(paths)} == after


def _records_fleet(client: Any) -> list[str]:
    """Measured valves with every kind of record the bulk read gathers, and one
    without readings: returns the valve ids."""
    # plain: its own samples, two readings
    _readme_history(client, "M-A", "B-1")
    _post(client, "/valves/M-A/measurements", _reading("A-1", 2000, 51.4))
    _post(client, "/valves/M-A/measurements", _reading("A-2", 4000, 54.0))
    # on a system with its own sample and a flush (aircraft records)
    _readme_history(client, "M-B", "B-2")
    client.patch("/aircraft/B-2", json={"flight_cycles": 4500})
    _post(
        client,
        "/aircraft/B-2/oil-samples",
        {
            "sample_id": "SYS-B",
            "sampled_at": "2026-03-01T00:00:00Z",
            "aircraft_flight_cycles": 3000,
            "contamination_standard": "GJB420B",
            "contamination_class": "9",
        },
    )
    _post(
        client,
        "/aircraft/B-2/fluid-events",
        {
            "event_id": "FL-B",
            "kind": "flush",
            "aircraft_flight_cycles": 3500,
            "performed_at": "2026-05-01T00:00:00Z",
        },
    )
    _post(client, "/valves/M-B/measurements", _reading("B-1", 4500, 53.0))
    # overhauled (an as-found reading, a restart), then on another aircraft
    _readme_history(client, "M-C", "B-3")
    client.patch("/aircraft/B-3", json={"flight_cycles": 4000})
    _post(
        client,
        "/valves/M-C/removals",
        {"aircraft_flight_cycles": 4000, "removed_at": "2026-08-01T00:00:00Z"},
    )
    _post(
        client,
        "/valves/M-C/shop-visits",
        {
            "visit_id": "SV-C",
            "performed_at": "2026-08-05T00:00:00Z",
            "work": "overhaul",
            "clearance_found_um": 53.1,
            "clearance_after_um": 50.4,
        },
    )
    _post(
        client,
        "/aircraft",
        {"registration": "B-4", "aircraft_type": "A320", "flight_cycles": 100},
    )
    _post(
        client,
        "/valves/M-C/installations",
        {
            "aircraft_registration": "B-4",
            "aircraft_flight_cycles": 100,
            "installed_at": "2026-08-10T00:00:00Z",
        },
    )
    r = client.post(
        "/valves/M-C/oil-samples",
        json=sample("M-C-S9", 6000, 8) | {"sampled_at": "2026-12-01T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    _post(client, "/valves/M-C/measurements", _reading("C-1", 6000, 51.6))
    # no readings: the fleet's Monte Carlo row
    _readme_history(client, "U-1", "B-5")
    return ["M-A", "M-B", "M-C", "U-1"]


def test_bulk_reads_give_each_measured_valve_its_own_answer(
    make_client: Callable[..., Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    a = make_client()
    ids = _records_fleet(a)
    state = a.app.state.service
    # the bulk reads are the per-valve reads, record for record, also when the
    # ids and the installations' windows are read in several slices
    for chunk, windows in ((500, 100), (2, 1)):
        monkeypatch.setattr(records, "CHUNK", chunk)
        monkeypatch.setattr(valve_history, "WINDOWS", windows)
        with state.db.engine.connect() as conn:
            rows = inputs.read_valves(conn, [*ids, "NO-SUCH-VALVE"])
            assert [r.valve_id for r in rows] == sorted(ids)
            many = valve_history.load_many(conn, rows)
            assert many == {r.valve_id: valve_history.load(conn, r) for r in rows}
            assert "SYS-B" in many["M-B"].ids  # its system's sample
            assert many["M-B"].level_steps == [3500]  # the flush
            assert len(many["M-C"].restarts) == 1
            readings = measurement_rows.load_many(conn, ids)
            assert readings == {v: measurement_rows.load(conn, v) for v in ids}
            found = [m.measurement_id for m in readings["M-C"]]
            assert found == ["C-1", "SV-C (as found)"]
            assert readings["U-1"] == []
    monkeypatch.undo()

    # Replica a: the due list first (the measured valves' answers computed from
    # the bulk reads), then each valve's own answer (memoised by the due list)
    due = a.get("/fleet/due?include_later=true").json()
    ranking_a = _body(a, "/fleet/remaining-life")
    own_a = {v: _body(a, f"/valves/{v}/remaining-life") for v in ids}
    # Replica b: each valve's own answer first, read valve by valve
    b = make_client()
    own_b = {v: _body(b, f"/valves/{v}/remaining-life") for v in ids}
    for v in ("M-B", "M-C"):  # the ranking's per-valve rows (records paths)
        _body(b, f"/valves/{v}/remaining-life?use_measurements=false")
    ranking_b = _body(b, "/fleet/remaining-life")
    assert own_a == own_b
    assert ranking_a == ranking_b

    rows_by_id = {r["valve_id"]: r for r in due["data"]}
    assert set(rows_by_id) == set(ids)
    for v in ("M-A", "M-B", "M-C"):
        own = b.get(f"/valves/{v}/remaining-life").json()
        row = rows_by_id[v]
        assert own["basis"]["measurements"] >= 1, v
        for key in (
            "as_of_flight_cycles",
            "clearance_um",
            "remaining_flight_cycles",
            "remaining_flight_cycles_p05",
            "remaining_flight_cycles_p50",
            "remaining_flight_cycles_p95",
            "failed",
        ):
            assert row[key] == own[key], (v, key)
        assert (
            row["planning_remaining_flight_cycles"]
            == own["remaining_flight_cycles_p05"]
        )
    assert due == b.get("/fleet/due?include_later=true").json()
