"""Counter readings as dated records, and the records checked against them,
through the real HTTP stack on SQLite and PostgreSQL.

The cases are the records clerk's typos: a reading dated 2027 for 2026, a count
that goes back, a count no aircraft flies, an installation at a mistyped
aircraft count (21650 where the readings say 34960), a removal dated before its
installation, two valves at one position, a counter CSV with ``²`` or a
5000-digit count.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

from tests.app.factories import assert_envelope, create_valve, sample

KEYS = "lims:lab:S-LAB,planner:records:S-REC,ops:admin:S-ADM"
LAB, REC, ADM = ({"Authorization": f"Bearer {s}"} for s in ("S-LAB", "S-REC", "S-ADM"))


def _ok(r: Any, status: int = 201) -> dict[str, Any]:
    assert r.status_code == status, r.text
    return dict(r.json())


def _aircraft(client: Any, reg: str, cycles: int, **kw: Any) -> None:
    _ok(
        client.post(
            "/aircraft",
            json={
                "registration": reg,
                "aircraft_type": "A320",
                "flight_cycles": cycles,
            },
            **kw,
        )
    )


def _read(client: Any, reg: str, cycles: int, at: str | None, **kw: Any) -> Any:
    body: dict[str, Any] = {"flight_cycles": cycles}
    if at is not None:
        body["read_at"] = at
    return client.patch(f"/aircraft/{reg}", json=body, **kw)


def test_a_future_reading_is_a_422_naming_read_at(client: Any) -> None:
    _aircraft(client, "B-F1", 100)
    ahead = (datetime.now(UTC) + timedelta(days=365)).isoformat()
    body = assert_envelope(_read(client, "B-F1", 7400, ahead), 422)
    assert body["fields"][0]["loc"][-1] == "read_at", body
    assert "future" in body["detail"]
    r = client.post(
        "/aircraft-counters",
        json={
            "readings": [
                {
                    "registration": "B-F1",
                    "flight_cycles": 9000,
                    "read_at": "2030-01-01T00:00:00Z",
                }
            ]
        },
    )
    body = assert_envelope(r, 422)
    assert body["fields"][0]["loc"] == [0, "read_at"], body
    r = client.post(
        "/aircraft-counters",
        content="registration,flight_cycles,read_at\nB-F1,9000,2027-12-20T00:00:00Z\n",
        headers={"Content-Type": "text/csv"},
    )
    assert_envelope(r, 422)
    assert client.get("/aircraft/B-F1").json()["flight_cycles"] == 100


def test_an_undated_reading_is_stamped_and_listed(client: Any) -> None:
    create_valve(client, "BV-S1", aircraft_registration="B-S1")
    before = datetime.now(UTC)
    r = client.patch("/aircraft/B-S1", json={"flight_cycles": 5000})
    answer = _ok(r, 200)
    assert answer["read_at_source"] == "server clock"
    listed = _ok(client.get("/aircraft/B-S1/counter-readings"), 200)
    assert listed["count"] == 2
    first, second = listed["data"]
    # The registration's count: dated at registration, an estimate.
    assert (first["flight_cycles"], first["read_at_estimated"]) == (0, True)
    assert (second["flight_cycles"], second["read_at_estimated"]) == (5000, False)
    stamped = datetime.fromisoformat(second["read_at"])
    assert before - timedelta(seconds=1) <= stamped <= datetime.now(UTC)
    # Dated: the next one moments later may add a day's flying at most.
    assert_envelope(_read(client, "B-S1", 5100, None), 409, "RecordConflict")
    # A valve PATCH, too, is a dated reading of its aircraft.
    _ok(client.patch("/valves/BV-S1", json={"flight_cycles": 5030}), 200)
    assert client.get("/aircraft/B-S1").json()["flight_cycles"] == 5030
    assert client.get("/aircraft/B-S1/counter-readings").json()["count"] == 3
    assert_envelope(client.get("/aircraft/NOPE/counter-readings"), 404)


def test_a_count_that_goes_back_in_date_order_names_both_readings(
    client: Any,
) -> None:
    _aircraft(client, "B-G1", 30000)
    _ok(_read(client, "B-G1", 34960, "2026-06-01T00:00:00Z"), 200)
    _ok(_read(client, "B-G1", 36000, "2026-09-01T00:00:00Z"), 200)
    ids = {
        d["flight_cycles"]: d["id"]
        for d in client.get("/aircraft/B-G1/counter-readings").json()["data"]
    }
    # 34000 on 1 July lies between 34960 (June) and 36000 (September): refused.
    body = assert_envelope(
        _read(client, "B-G1", 34000, "2026-07-01T00:00:00Z"), 409, "RecordConflict"
    )
    assert f"reading {ids[34960]} (34960 flight cycles" in body["detail"], body
    assert "this reading (34000 flight cycles" in body["detail"]
    assert "never goes back" in body["detail"]
    # 35500 in July is consistent and stored in its place.
    _ok(_read(client, "B-G1", 35500, "2026-07-15T00:00:00Z"), 200)
    assert client.get("/aircraft/B-G1").json()["flight_cycles"] == 36000


def test_a_utilisation_no_aircraft_flies_names_both_readings(
    make_client: Any,
) -> None:
    client = make_client(max_cycles_per_day_by_aircraft_type={"ATR72": 14.0})
    _aircraft(client, "B-U1", 1000)  # an A320: the default, 40 a day
    _ok(_read(client, "B-U1", 2000, "2026-06-01T00:00:00Z"), 200)
    # 10 days later: at most 40 * (10 + 1) = 440 more.
    _ok(_read(client, "B-U1", 2440, "2026-06-11T00:00:00Z"), 200)
    body = assert_envelope(
        _read(client, "B-U1", 2900, "2026-06-21T00:00:00Z"), 409, "RecordConflict"
    )
    assert "460 flight cycles above reading" in body["detail"], body
    assert "(2440 flight cycles at 2026-06-11" in body["detail"]
    assert "40 flight cycles a day" in body["detail"]
    # A per-type limit: an ATR72 at 14 a day.
    _ok(
        client.post(
            "/aircraft",
            json={
                "registration": "B-U2",
                "aircraft_type": "ATR72",
                "flight_cycles": 100,
            },
        )
    )
    _ok(_read(client, "B-U2", 1000, "2026-06-01T00:00:00Z"), 200)
    _ok(_read(client, "B-U2", 1154, "2026-06-11T00:00:00Z"), 200)
    body = assert_envelope(_read(client, "B-U2", 1400, "2026-06-21T00:00:00Z"), 409)
    assert "14 flight cycles a day" in body["detail"], body
    # Import: the same rule, against the stored readings and earlier items.
    r = client.post(
        "/aircraft-counters",
        json={
            "readings": [
                {
                    "registration": "B-U1",
                    "flight_cycles": 2500,
                    "read_at": "2026-06-13T00:00:00Z",
                },
                {
                    "registration": "B-U1",
                    "flight_cycles": 9000,
                    "read_at": "2026-06-14T00:00:00Z",
                },
            ]
        },
    )
    body = assert_envelope(r, 409, "RecordConflict")
    assert "item 1 (9000 flight cycles" in body["detail"], body
    assert "item 0 (2500 flight cycles" in body["detail"]
    assert "Nothing was stored" in body["detail"]
    assert client.get("/aircraft/B-U1").json()["flight_cycles"] == 2440


def test_a_voided_reading_is_as_if_never_posted(make_client: Any) -> None:
    client = make_client(api_keys=KEYS)
    _ok(
        client.post(
            "/valves",
            json={"valve_id": "BV-V1", "aircraft_registration": "B-V1"},
            headers=REC,
        )
    )
    _ok(_read(client, "B-V1", 2000, "2026-06-01T00:00:00Z", headers=REC), 200)
    before = _ok(client.get("/valves/BV-V1"), 200)
    _ok(_read(client, "B-V1", 2300, "2026-06-30T00:00:00Z", headers=REC), 200)
    assert client.get("/valves/BV-V1").json()["flight_cycles"] == 2300
    listed = client.get("/aircraft/B-V1/counter-readings").json()["data"]
    wrong = next(r["id"] for r in listed if r["flight_cycles"] == 2300)
    void = {"reason": "typed 2300 for 2030"}
    url = f"/counter-readings/{wrong}/void"
    assert_envelope(client.post(url, json=void, headers=LAB), 403)
    done = _ok(client.post(url, json=void, headers=REC))
    assert (done["resource_type"], done["void_reason"]) == (
        "counter_reading",
        void["reason"],
    )
    assert _ok(client.post(url, json=void, headers=REC), 200) == done
    valve = _ok(client.get("/valves/BV-V1"), 200)
    assert valve["flight_cycles"] == before["flight_cycles"] == 2000
    ac = _ok(client.get("/aircraft/B-V1"), 200)
    assert ac["flight_cycles"] == 2000
    assert [r["flight_cycles"] for r in ac["readings"]] == [0, 2000]
    listed = client.get("/aircraft/B-V1/counter-readings").json()["data"]
    assert [(r["flight_cycles"], r["voided"]) for r in listed] == [
        (2000, False),
        (2300, True),
        (0, False),  # the registration's estimated date is its write time
    ]
    # The right reading after the void is accepted.
    _ok(_read(client, "B-V1", 2030, "2026-06-30T00:00:00Z", headers=REC), 200)
    trail = _ok(
        client.get("/audit", params={"resource_type": "counter_reading"}, headers=ADM),
        200,
    )["data"]
    assert trail[-1]["action"] == "counter_reading.void"
    assert trail[-1]["changes"]["aircraft_flight_cycles"] == [2300, 2000]
    # The only reading of an aircraft is not voided.
    _ok(
        client.post(
            "/aircraft", json={"registration": "B-V2", "flight_cycles": 5}, headers=REC
        )
    )
    only = client.get("/aircraft/B-V2/counter-readings").json()["data"][0]["id"]
    assert_envelope(
        client.post(f"/counter-readings/{only}/void", json=void, headers=REC), 409
    )
    assert_envelope(
        client.post("/counter-readings/999999/void", json=void, headers=REC), 404
    )


def test_records_are_checked_against_the_dated_readings(client: Any) -> None:
    """An installation, a removal and an aircraft sample at a mistyped aircraft
    count (21650 where the readings say 34960) are 409s naming the readings."""
    _aircraft(client, "B-R1", 30000)
    _ok(_read(client, "B-R1", 34960, "2026-06-01T00:00:00Z"), 200)
    _ok(_read(client, "B-R1", 36000, "2026-08-01T00:00:00Z"), 200)
    create_valve(client, "BV-R1", aircraft_registration=None)
    inst = {
        "aircraft_registration": "B-R1",
        "position": "left main gear",
        "aircraft_flight_cycles": 21650,
        "installed_at": "2026-06-15T00:00:00Z",
    }
    body = assert_envelope(
        client.post("/valves/BV-R1/installations", json=inst), 409, "RecordConflict"
    )
    assert "(34960 flight cycles at 2026-06-01" in body["detail"], body
    assert "(36000 flight cycles at 2026-08-01" in body["detail"]
    assert body["fields"][0]["loc"] == ["aircraft_flight_cycles"]
    inst["aircraft_flight_cycles"] = 35300
    _ok(client.post("/valves/BV-R1/installations", json=inst))
    smp = sample("R1-S", 0, 7) | {
        "flight_cycles": None,
        "aircraft_flight_cycles": 21650,
        "sampled_at": "2026-07-01T00:00:00Z",
    }
    body = assert_envelope(client.post("/aircraft/B-R1/oil-samples", json=smp), 409)
    assert "sample 'R1-S' at 21650" in body["detail"], body
    smp["aircraft_flight_cycles"] = 35600
    _ok(client.post("/aircraft/B-R1/oil-samples", json=smp))
    removal = {"aircraft_flight_cycles": 39650, "removed_at": "2026-07-20T00:00:00Z"}
    body = assert_envelope(client.post("/valves/BV-R1/removals", json=removal), 409)
    assert "the removal at 39650" in body["detail"], body
    assert "(36000 flight cycles at 2026-08-01" in body["detail"]
    # Never before its installation.
    early = {"aircraft_flight_cycles": 35900, "removed_at": "2026-06-10T00:00:00Z"}
    body = assert_envelope(client.post("/valves/BV-R1/removals", json=early), 409)
    assert body["fields"][0]["loc"] == ["removed_at"]
    assert "before the installation" in body["detail"]
    removal["aircraft_flight_cycles"] = 35900
    _ok(client.post("/valves/BV-R1/removals", json=removal))


def test_one_valve_per_position_and_installations_only_by_installation(
    client: Any,
) -> None:
    create_valve(client, "BV-P1", aircraft_registration="B-P1")
    create_valve(client, "BV-P2", aircraft_registration=None)
    inst = {
        "aircraft_registration": "B-P1",
        "position": "left main gear",
        "aircraft_flight_cycles": 0,
        "installed_at": "2026-06-15T00:00:00Z",
    }
    body = assert_envelope(client.post("/valves/BV-P2/installations", json=inst), 409)
    assert "BV-P1" in body["detail"]
    assert "/valves/BV-P1/removals" in body["detail"]
    assert body["fields"][0]["loc"] == ["position"]
    _ok(
        client.post(
            "/valves/BV-P2/installations", json=inst | {"position": "right main gear"}
        )
    )
    # A PATCH of aircraft_registration on a valve with no installation: 409.
    create_valve(client, "BV-P3", aircraft_registration=None)
    body = assert_envelope(
        client.patch("/valves/BV-P3", json={"aircraft_registration": "B-P9"}),
        409,
        "ValveConflict",
    )
    assert "/installations" in body["detail"]
    assert client.get("/valves/BV-P3").json()["aircraft_registration"] is None
    assert_envelope(client.get("/aircraft/B-P9"), 404)


def test_counter_csv_numbers_are_ascii_digits_within_a_bound(client: Any) -> None:
    _aircraft(client, "B-C1", 10)
    for cell in ("1_000", "²", "١٢٣", "9" * 5000, "11 073"):
        r = client.post(
            "/aircraft-counters",
            content=f"registration,flight_cycles\nB-C1,{cell}\n".encode(),
            headers={"Content-Type": "text/csv"},
        )
        body = assert_envelope(r, 422)
        assert body["fields"], (cell, body)
    assert client.get("/aircraft/B-C1").json()["flight_cycles"] == 10
