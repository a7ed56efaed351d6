"""Corrections through the real HTTP stack, on SQLite and PostgreSQL: a
voided installation leaves the valve as if it had never been
recorded, or is refused while later records count through it; a valve type and
its audit row commit together or not at all."""

from __future__ import annotations

from typing import Any

from tests.app.factories import assert_envelope, create_valve, sample

KEYS = "lims:lab:S-LAB,planner:records:S-REC,ops:admin:S-ADM"
LAB, REC, ADM = ({"Authorization": f"Bearer {s}"} for s in ("S-LAB", "S-REC", "S-ADM"))


def _ok(r: Any, status: int = 201) -> dict[str, Any]:
    assert r.status_code == status, r.text
    return dict(r.json())


def _install(client: Any, valve_id: str, reg: str, at: int, **kw: Any) -> int:
    body = {
        "aircraft_registration": reg,
        "aircraft_flight_cycles": at,
        "installed_at": "2026-08-02T00:00:00Z",
    }
    return int(
        _ok(client.post(f"/valves/{valve_id}/installations", json=body, **kw))["id"]
    )


def _void(client: Any, inst: int, reason: str = "wrong aircraft", **kw: Any) -> Any:
    return client.post(f"/installations/{inst}/void", json={"reason": reason}, **kw)


def test_a_voided_move_leaves_the_valve_as_before_it(make_client):
    """BV-V: levels 6, 7, 8 at 0, 2000, 4000 on B-1, removed at 4000, installed
    on B-2 at 30000 by mistake, a class-10 system sample and 1000 cycles there.
    Voiding that installation puts back the valve's counter, clearance and
    remaining life exactly; B-2 no longer moves it; then a later installation
    with a sample on it cannot be voided until the sample is."""
    client = make_client(api_keys=KEYS)
    _ok(
        client.post(
            "/valves",
            json={"valve_id": "BV-V", "aircraft_registration": "B-1"},
            headers=REC,
        )
    )
    for sid, cycles, level in (("V-0", 0, 6), ("V-1", 2000, 7), ("V-2", 4000, 8)):
        _ok(
            client.post(
                "/valves/BV-V/oil-samples",
                json=sample(sid, cycles, level),
                headers=LAB,
            )
        )
    _ok(client.patch("/aircraft/B-1", json={"flight_cycles": 4000}, headers=REC), 200)
    _ok(
        client.post(
            "/valves/BV-V/removals",
            json={"aircraft_flight_cycles": 4000, "removed_at": "2026-08-01T00:00:00Z"},
            headers=REC,
        )
    )
    before = _ok(client.get("/valves/BV-V/clearance"), 200)
    life_before = _ok(client.get("/valves/BV-V/remaining-life"), 200)
    _ok(
        client.post(
            "/aircraft",
            json={"registration": "B-2", "flight_cycles": 30000},
            headers=REC,
        )
    )
    wrong = _install(client, "BV-V", "B-2", 30000, headers=REC)
    _ok(
        client.post(
            "/aircraft/B-2/oil-samples",
            json=sample("B2-S", 0, 10)
            | {"flight_cycles": None, "aircraft_flight_cycles": 30500},
            headers=LAB,
        )
    )
    _ok(
        client.patch(
            "/aircraft/B-2",
            json={"flight_cycles": 31000, "read_at": "2026-10-01T00:00:00Z"},
            headers=REC,
        ),
        200,
    )
    assert client.get("/valves/BV-V").json()["flight_cycles"] == 5000
    worn = _ok(client.get("/valves/BV-V/clearance"), 200)
    assert worn["clearance_um"] > before["clearance_um"]

    body = assert_envelope(_void(client, wrong, headers=LAB), 403, "Forbidden")
    assert "'records'" in body["detail"]
    done = _ok(_void(client, wrong, headers=REC))
    assert done | {"voided_at": None} == {
        "resource_type": "installation",
        "resource_id": str(wrong),
        "voided": True,
        "void_reason": "wrong aircraft",
        "voided_by": "planner",
        "voided_at": None,
    }
    assert _ok(_void(client, wrong, headers=REC), 200) == done  # re-send: no-op
    assert_envelope(_void(client, wrong, "other", headers=REC), 409)

    valve = client.get("/valves/BV-V").json()
    assert (valve["flight_cycles"], valve["aircraft_registration"]) == (4000, None)
    assert _ok(client.get("/valves/BV-V/clearance"), 200) == before
    life = _ok(client.get("/valves/BV-V/remaining-life"), 200)
    assert life["remaining_flight_cycles"] == life_before["remaining_flight_cycles"]
    assert client.get("/aircraft/B-2").json()["installed_valves"] == []
    _ok(client.patch("/aircraft/B-2", json={"flight_cycles": 32000}, headers=REC), 200)
    assert client.get("/valves/BV-V").json()["flight_cycles"] == 4000
    listed = client.get("/valves/BV-V/installations").json()["data"]
    assert [(i["voided"], i["void_reason"]) for i in listed] == [
        (False, None),
        (True, "wrong aircraft"),
    ]
    history = client.get("/valves/BV-V/history").json()["data"]
    voids = [e for e in history if e["kind"] == "void"]
    assert [(e["record_id"], e["flight_cycles"], e["detail"]) for e in voids] == [
        (str(wrong), 4000, {"reason": "wrong aircraft", "by": "planner"})
    ]
    assert "system_oil_sample" not in {e["kind"] for e in history}
    trail = client.get(
        "/audit", params={"resource_type": "installation"}, headers=ADM
    ).json()["data"]
    assert [(a["action"], a["key_name"]) for a in trail][-1] == (
        "installation.void",
        "planner",
    )
    assert trail[-1]["changes"] == {
        "reason": "wrong aircraft",
        "flight_cycles": [5000, 4000],
        "reopened_placeholder": None,
    }

    # The right aircraft: the counter continues from 4000.
    _ok(client.post("/aircraft", json={"registration": "B-3"}, headers=REC))
    right = _install(client, "BV-V", "B-3", 0, headers=REC)
    _ok(client.patch("/aircraft/B-3", json={"flight_cycles": 200}, headers=REC), 200)
    _ok(
        client.post(
            "/valves/BV-V/oil-samples", json=sample("V-3", 4200, 8), headers=LAB
        )
    )
    first = listed[0]["id"]
    body = assert_envelope(_void(client, first, headers=REC), 409)
    assert f"installation {right}" in body["detail"]
    assert body["fields"][0]["loc"] == ["path", "installation_id"]
    body = assert_envelope(_void(client, right, headers=REC), 409)
    assert "'V-3' at 4200" in body["detail"]
    _ok(client.post("/oil-samples/V-3/void", json={"reason": "x"}, headers=LAB))
    _ok(_void(client, right, headers=REC))
    assert client.get("/valves/BV-V").json()["flight_cycles"] == 4000
    assert_envelope(_void(client, 999_999, headers=REC), 404)
    assert_envelope(_void(client, "abc", headers=REC), 422)  # type: ignore[arg-type]


def test_a_voided_first_installation_reopens_the_placeholder(client):
    """A valve registered without aircraft, installed on B-9, removed and
    inspected: the installation's void waits for the inspection's; then the
    valve erodes on its placeholder again, as its twin that never moved."""
    for vid in ("BV-P", "BV-Q"):
        create_valve(client, vid, aircraft_registration=None)
        _ok(client.post(f"/valves/{vid}/oil-samples", json=sample(f"{vid}-1", 0, 6)))
        _ok(client.patch(f"/valves/{vid}", json={"flight_cycles": 1000}), 200)
    _ok(client.post("/aircraft", json={"registration": "B-9", "flight_cycles": 20000}))
    inst = _install(client, "BV-P", "B-9", 20000)
    placeholder = client.get("/valves/BV-P/installations").json()["data"][0]
    body = assert_envelope(_void(client, placeholder["id"]), 409)
    assert "placeholder" in body["detail"]
    _ok(client.patch("/aircraft/B-9", json={"flight_cycles": 21000}), 200)
    _ok(
        client.post(
            "/valves/BV-P/removals",
            json={
                "aircraft_flight_cycles": 21000,
                "removed_at": "2026-09-01T00:00:00Z",
            },
        )
    )
    visit = {"visit_id": "SV-P", "performed_at": "2026-09-02T00:00:00Z"}
    _ok(client.post("/valves/BV-P/shop-visits", json=visit | {"work": "inspection"}))
    body = assert_envelope(_void(client, inst), 409)
    assert "'SV-P'" in body["detail"]
    _ok(client.post("/shop-visits/SV-P/void", json={"reason": "other valve"}))
    reading = {
        "measurement_id": "M-P",
        "kind": "clearance_um",
        "value": 50.4,
        "flight_cycles": 2000,
        "measured_at": "2026-09-02T00:00:00Z",
        "source": "inspection",
    }
    _ok(client.post("/valves/BV-P/measurements", json=reading))
    body = assert_envelope(_void(client, inst), 409)
    assert "measurement 'M-P' at 2000 flight cycles" in body["detail"]
    _ok(client.post("/measurements/M-P/void", json={"reason": "other valve"}))
    _ok(_void(client, inst))
    listed = client.get("/valves/BV-P/installations").json()["data"]
    assert [(i["placeholder"], i["flight_cycles_at_removal"]) for i in listed] == [
        (True, None),  # open again
        (False, 2000),
    ]
    assert client.get("/valves/BV-P").json()["flight_cycles"] == 1000
    for vid in ("BV-P", "BV-Q"):
        _ok(client.patch(f"/valves/{vid}", json={"flight_cycles": 1500}), 200)
    p, q = (client.get(f"/valves/{v}/clearance").json() for v in ("BV-P", "BV-Q"))
    assert p["clearance_um"] == q["clearance_um"]
    assert (p["as_of_flight_cycles"], p["erosion_um"] > 0) == (1500, True)
    voids = {
        e["record_id"]
        for e in client.get("/valves/BV-P/history").json()["data"]
        if e["kind"] == "void"
    }
    assert voids == {"SV-P", "M-P", str(inst)}


def test_type_and_its_audit_row_commit_together(make_client, monkeypatch):
    """A failure after the audit row's insert rolls the type back too; the
    type's creation then writes exactly one audit row."""
    from app.records import audit

    client = make_client(
        raise_server_exceptions=False,
        type_calibration_draws=4,
        type_unit_draws=2,
        type_measurement_units=2,
    )
    body = {"type_id": "tx-type", "parameter_overrides_si": {}}
    real = audit.record

    def record_then_fail(*args: Any, **kwargs: Any) -> None:
        real(*args, **kwargs)
        raise RuntimeError("injected failure after the audit insert")

    monkeypatch.setattr(audit, "record", record_then_fail)
    assert client.post("/valve-types", json=body).status_code == 500
    monkeypatch.setattr(audit, "record", real)
    assert_envelope(client.get("/valve-types/tx-type"), 404)
    query = {"resource_type": "valve_type", "resource_id": "tx-type"}
    assert client.get("/audit", params=query).json()["count"] == 0
    assert client.post("/valve-types", json=body).status_code == 202
    assert client.post("/valve-types", json=body).status_code == 200
    trail = client.get("/audit", params=query).json()["data"]
    assert [(a["action"], a["key_name"]) for a in trail] == [
        ("valve_type.create", "open")
    ]
