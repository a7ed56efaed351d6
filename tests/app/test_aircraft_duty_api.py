"""Per-aircraft duty through the real HTTP stack, on SQLite and
PostgreSQL: an aircraft's own duty scales its valves' wear by the hand-computed
ratio of the duties' rates, per installation for a valve that moved; removing it
gives the old answer byte for byte; validation, roles and the audit trail."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from app.records import aircraft_duty
from engine import duty as engine_duty
from engine import erosion, parameters
from engine import threshold as engine_threshold
from engine.units import MICROMETRE, MILLIAMPERE
from tests import accuracy
from tests.app.factories import assert_envelope, create_valve, sample

PAPER = parameters.get_preset("nfpsv-paper")
STEEL = parameters.get_preset("nfpsv-steel")
X0 = 50.0 * MICROMETRE

# nfpsv-paper under 60 mA for 120 s plus 30 mA for 300 s
MIXED = {
    "segments": [
        {"name": "parking brake", "current_ma": 60, "time_s": 120},
        {"name": "landing braking", "current_ma": 30, "time_s": 300},
        {"name": "unused", "current_ma": 15, "time_s": 0},
    ]
}
# nfpsv-steel's typical duty with the parking brake held five times as long
STEEL_LONG_PARK = {
    "segments": [
        {"name": "pressurised idle", "current_ma": 0, "time_s": 870},
        {"name": "taxi braking", "current_ma": 15, "time_s": 150},
        {"name": "landing braking", "current_ma": 30, "time_s": 60},
        {"name": "parking brake", "current_ma": 60, "time_s": 600},
    ]
}


def _readme_valve(client: Any, valve_id: str, reg: str, valve_type: str) -> None:
    """The README's BV-0042: levels 6, 7, 8 at 0, 2000, 4000 cycles, as of 5000."""
    create_valve(client, valve_id, aircraft_registration=reg, valve_type=valve_type)
    for j, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8))):
        r = client.post(
            f"/valves/{valve_id}/oil-samples", json=sample(f"{valve_id}-{j}", c, lv)
        )
        assert r.status_code == 201, r.text
    r = client.patch(f"/aircraft/{reg}", json={"flight_cycles": 5000})
    assert r.status_code == 200, r.text


def _get(client: Any, path: str, **params: Any) -> Any:
    r = client.get(path, params=params)
    assert r.status_code == 200, r.text
    return r


def _ready(client: Any) -> None:
    aircraft_duty.wait(client.app.state.service, timeout=120)


def _with_duty(vt: parameters.ValveType, body: dict[str, Any]) -> Any:
    segs = [s for s in body["segments"] if s["time_s"] > 0]
    return dataclasses.replace(
        vt,
        wear=dataclasses.replace(
            vt.wear,
            duty_names=tuple(s["name"] for s in segs),
            duty_currents=tuple(s["current_ma"] * MILLIAMPERE for s in segs),
            duty_times=tuple(float(s["time_s"]) for s in segs),
        ),
    )


def test_symmetric_type_scales_by_the_duties_rates_and_comes_back_exactly(client):
    """nfpsv-paper (symmetric): the erosion scales by (120 E(60) + 300 E(30)) /
    (T_0 E_d), the rates of each current (the approached face, Fig 13) at the
    install clearance; the threshold is the type's; DELETE gives the old bytes."""
    _readme_valve(client, "BV-0042", "B-1", "nfpsv-paper")
    before_rl = _get(client, "/valves/BV-0042/remaining-life").content
    before_cl = _get(client, "/valves/BV-0042/clearance").content
    base = _get(client, "/valves/BV-0042/clearance").json()
    base_rl = _get(client, "/valves/BV-0042/remaining-life").json()
    assert base_rl["remaining_flight_cycles"] == 5780  # the README

    r = client.put("/aircraft/B-1/duty", json=MIXED)
    assert r.status_code == 200, r.text
    assert r.json()["duty"]["total_time_s"] == 420.0
    _ready(client)
    e60 = engine_duty.face_erosion_rates(PAPER, 0.060, X0)[0]
    e30 = engine_duty.face_erosion_rates(PAPER, 0.030, X0)[0]
    ratio = (120.0 * e60 + 300.0 * e30) / (
        PAPER.wear.erosion_time_per_flight * erosion.dynamic_erosion_rate(PAPER)
    )
    assert ratio == pytest.approx(1 + 300 * 1.9673e-9 / (120 * 2.7452e-9), rel=1e-4)
    now = _get(client, "/valves/BV-0042/clearance").json()
    assert now["erosion_um"] == pytest.approx(base["erosion_um"] * ratio, rel=1e-9)
    for a, b in zip(now["ledger"], base["ledger"], strict=True):
        assert a["erosion_um"] == pytest.approx(b["erosion_um"] * ratio, rel=1e-9)
    assert now["threshold_clearance_um"] == base["threshold_clearance_um"]
    rl = _get(client, "/valves/BV-0042/remaining-life").json()
    # hold at level 8: the remaining allowance over the level-8 rate, which the
    # duty scales by the same ratio
    rate8 = (base_rl["threshold_clearance_um"] - base_rl["clearance_um"]) / (
        base_rl["remaining_flight_cycles"] + 0.5
    )
    expected = (rl["threshold_clearance_um"] - rl["clearance_um"]) / (rate8 * ratio)
    assert abs(rl["remaining_flight_cycles"] - expected) <= 1.0
    assert rl["remaining_flight_cycles"] < 5780
    # the fleet ranking takes the valve's own answer (its records path)
    ranked = _get(client, "/fleet/remaining-life").json()["data"]
    assert [(e["valve_id"], e["remaining_flight_cycles"]) for e in ranked] == [
        ("BV-0042", rl["remaining_flight_cycles"])
    ]
    # and the due list's Monte Carlo runs at the aircraft's duty
    (row,) = _get(client, "/fleet/due").json()["data"]
    assert row["clearance_um"] == pytest.approx(rl["clearance_um"], rel=1e-9)
    assert abs(row["remaining_flight_cycles"] - rl["remaining_flight_cycles"]) <= 1
    assert row["remaining_flight_cycles_p50"] < 0.9 * 4760  # the README's, no duty

    r = client.delete("/aircraft/B-1/duty")
    assert r.status_code == 200, r.text
    assert r.json()["duty"] is None
    assert _get(client, "/valves/BV-0042/remaining-life").content == before_rl
    assert _get(client, "/valves/BV-0042/clearance").content == before_cl


def test_per_nozzle_type_grows_each_gap_at_the_duty_k1_k2(client):
    """nfpsv-steel: each gap's growth scales by k_j(aircraft duty)/k_j(type duty)
    (``engine.duty.nozzle_depth_per_cycle``); the threshold is eq 24 on the
    aircraft duty's wear path."""
    _readme_valve(client, "S-1", "B-2", "nfpsv-steel")
    base = _get(client, "/valves/S-1/remaining-life").json()
    # from the shipped tables (7875 before the spool feedback spring, CHANGELOG.md)
    assert base["remaining_flight_cycles"] == 7776
    r = client.put("/aircraft/B-2/duty", json=STEEL_LONG_PARK)
    assert r.status_code == 200, r.text
    _ready(client)
    vt_d = _with_duty(STEEL, STEEL_LONG_PARK)
    k_type = engine_duty.nozzle_depth_per_cycle(STEEL, X0)
    k_duty = engine_duty.nozzle_depth_per_cycle(vt_d, X0)
    now = _get(client, "/valves/S-1/remaining-life").json()
    for j in (0, 1):
        # grown: from the shipped duty table; k_type: computed here, each within
        # the integrator's accuracy (tests/accuracy.py)
        grown = base["clearance_by_nozzle_um"][j] - 50.0
        assert now["clearance_by_nozzle_um"][j] - 50.0 == pytest.approx(
            grown * k_duty[j] / k_type[j], rel=2 * accuracy.DEPTH_REL
        )
    assert now["clearance_um"] == pytest.approx(
        sum(now["clearance_by_nozzle_um"]) / 2, rel=1e-12
    )
    th = engine_threshold.cached_failure_threshold(vt_d).clearance / MICROMETRE
    assert now["threshold_clearance_um"] == pytest.approx(th, rel=1e-12)
    assert now["threshold_clearance_um"] < base["threshold_clearance_um"]
    assert now["remaining_flight_cycles"] < base["remaining_flight_cycles"]
    clearance = _get(client, "/valves/S-1/clearance").json()
    assert clearance["clearance_by_nozzle_um"] == pytest.approx(
        now["clearance_by_nozzle_um"], rel=1e-12
    )
    # the due list runs the fleet Monte Carlo at the aircraft's duty and its
    # threshold: the deterministic fields are the valve's own answer's
    (row,) = _get(client, "/fleet/due").json()["data"]
    assert row["threshold_clearance_um"] == pytest.approx(
        now["threshold_clearance_um"], rel=1e-12
    )
    assert row["clearance_um"] == pytest.approx(now["clearance_um"], rel=1e-9)
    assert abs(row["remaining_flight_cycles"] - now["remaining_flight_cycles"]) <= 1
    assert row["remaining_flight_cycles_p05"] < row["remaining_flight_cycles_p95"]
    assert row["remaining_flight_cycles_p95"] < base["remaining_flight_cycles_p95"]
    r = client.delete("/aircraft/B-2/duty")
    assert r.status_code == 200, r.text
    assert _get(client, "/valves/S-1/remaining-life").json() == base


def test_a_valve_moved_between_duties_integrates_each_installation(client):
    """Level 6 throughout: 1000 cycles on A-1 at 60 mA for 240 s (2 x the
    paper's depth k_0, less the table's 1.6e-6), then 1000 cycles on A-2 at the
    type's duty: 50 + 1000 k_1 + 1000 k_0; the forecast runs at A-2's duty; a
    duty set on A-2 later moves both the past stretch there and the forecast."""
    park = {"segments": [{"name": "parking brake", "current_ma": 60, "time_s": 240}]}
    r = client.post(
        "/aircraft", json={"registration": "A-1", "flight_cycles": 0, "duty": park}
    )
    assert r.status_code == 201, r.text
    assert client.post(
        "/aircraft", json={"registration": "A-2", "flight_cycles": 500}
    ).status_code in (201,)
    create_valve(client, "V-M", aircraft_registration="A-1")
    for sid, c in (("M-0", 0), ("M-1", 1000)):
        r = client.post("/valves/V-M/oil-samples", json=sample(sid, c, 6))
        assert r.status_code == 201, r.text
    # the first GET starts A-1's tables: 503 with Retry-After, then ready
    r = client.get("/valves/V-M/clearance")
    body = assert_envelope(r, 503, "TypeNotReady")
    assert r.headers["Retry-After"] == "5"
    assert "A-1" in body["detail"]
    _ready(client)
    k0 = (
        PAPER.wear.erosion_time_per_flight
        * erosion.dynamic_erosion_rate(PAPER)
        / PAPER.wear.eroded_density
        / MICROMETRE
    )
    k1 = (
        240.0
        * engine_duty.face_erosion_rates(PAPER, 0.060, X0)[0]
        / PAPER.wear.eroded_density
        / MICROMETRE
    )
    assert k1 / k0 == pytest.approx(2.0, rel=1e-5)
    first = _get(client, "/valves/V-M/clearance").json()
    assert first["clearance_um"] == pytest.approx(50 + 1000 * k1, rel=1e-12)
    assert client.patch("/aircraft/A-1", json={"flight_cycles": 1000}).status_code
    r = client.post(
        "/valves/V-M/removals",
        json={"aircraft_flight_cycles": 1000, "removed_at": "2020-01-11T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    r = client.post(
        "/valves/V-M/installations",
        json={
            "aircraft_registration": "A-2",
            "position": "left main gear",
            "aircraft_flight_cycles": 500,
            "installed_at": "2020-01-12T00:00:00Z",
        },
    )
    assert r.status_code == 201, r.text
    assert client.patch("/aircraft/A-2", json={"flight_cycles": 1500}).status_code
    r = client.post("/valves/V-M/oil-samples", json=sample("M-2", 2000, 6))
    assert r.status_code == 201, r.text
    cl = _get(client, "/valves/V-M/clearance").json()
    x = 50 + 1000 * k1 + 1000 * k0
    assert cl["clearance_um"] == pytest.approx(x, rel=1e-12)
    assert cl["erosion_um"] == pytest.approx(1000 * (k1 + k0), rel=1e-9)
    assert sum(e["erosion_um"] for e in cl["ledger"]) == pytest.approx(
        cl["erosion_um"], rel=1e-9
    )
    rl = _get(client, "/valves/V-M/remaining-life").json()
    th = rl["threshold_clearance_um"]
    assert rl["clearance_um"] == pytest.approx(x, rel=1e-12)
    assert rl["remaining_flight_cycles"] == math.floor((th - x) / k0)
    assert rl["health"] == pytest.approx((th - x) / (th - 50), rel=1e-9)
    # the stretch on A-1 as of then is the one-aircraft answer
    then = _get(client, "/valves/V-M/clearance", at_flight_cycles=1000).json()
    assert then["clearance_um"] == pytest.approx(50 + 1000 * k1, rel=1e-12)

    # A-2 gets 60 mA for 360 s (3 k_0): its stretch and the forecast follow
    triple = {"segments": [{"name": "parking brake", "current_ma": 60, "time_s": 360}]}
    assert client.put("/aircraft/A-2/duty", json=triple).status_code == 200
    _ready(client)
    k3 = 1.5 * k1
    rl = _get(client, "/valves/V-M/remaining-life").json()
    x = 50 + 1000 * k1 + 1000 * k3
    assert rl["clearance_um"] == pytest.approx(x, rel=1e-12)
    assert rl["remaining_flight_cycles"] == math.floor((th - x) / k3)


def test_duty_validation_roles_and_audit(make_client):
    keys = "lims:lab:S-LAB,planner:records:S-REC,ops:admin:S-ADM"
    client = make_client(api_keys=keys)
    rec = {"Authorization": "Bearer S-REC"}
    r = client.post("/aircraft", json={"registration": "B-9"}, headers=rec)
    assert r.status_code == 201, r.text
    assert r.json()["duty"] is None
    park = {"segments": [{"name": "parking brake", "current_ma": 60, "time_s": 240}]}

    def put(body: Any, headers: Any = rec) -> Any:
        return client.put("/aircraft/B-9/duty", json=body, headers=headers)

    body = assert_envelope(
        put(park, {"Authorization": "Bearer S-LAB"}), 403, "Forbidden"
    )
    assert "'records'" in body["detail"]
    assert_envelope(put(park, {}), 401)
    bad = [
        (
            {"segments": [{"name": "a", "current_ma": 61, "time_s": 1}]},
            ["segments", 0, "current_ma"],
            "-60 to 60 mA",
        ),
        (
            {
                "segments": [
                    {"name": "a", "current_ma": 0, "time_s": 1},
                    {"name": "a", "current_ma": 10, "time_s": 1},
                ]
            },
            ["segments", 1, "name"],
            "unique",
        ),
        (
            {"segments": [{"name": "a", "current_ma": 10, "time_s": 0}]},
            ["segments"],
            "time > 0",
        ),
        (
            {"segments": [{"name": "a", "current_ma": 10, "time_s": 90_000}]},
            ["segments"],
            "86400",
        ),
        (
            {"segments": [{"name": "a", "current_ma": 10, "time_s": -1}]},
            ["segments", 0, "time_s"],
            "",
        ),
        ({"segments": []}, ["segments"], ""),
        (
            {"segments": [{"name": "a", "current_ma": 10, "time_s": 1, "x": 1}]},
            ["segments", 0, "x"],
            "",
        ),
    ]
    for payload, loc, words in bad:
        body = assert_envelope(put(payload), 422)
        assert any(f["loc"] == loc for f in body["fields"]), (payload, body)
        assert words in body["detail"], body
    # at creation too, with the same checks
    body = assert_envelope(
        client.post(
            "/aircraft",
            json={"registration": "B-10", "duty": bad[0][0]},
            headers=rec,
        ),
        422,
    )
    assert ["duty", "segments", 0, "current_ma"] in [f["loc"] for f in body["fields"]]
    assert client.get("/aircraft/B-10").status_code == 404

    r = put(park)
    assert r.status_code == 200, r.text
    assert r.json()["duty"] == {
        "segments": [{"name": "parking brake", "current_ma": 60.0, "time_s": 240.0}],
        "total_time_s": 240.0,
    }
    assert put(park).status_code == 200  # the same again: nothing changes
    assert client.get("/aircraft/B-9").json()["duty"]["total_time_s"] == 240.0
    r = client.delete("/aircraft/B-9/duty", headers=rec)
    assert r.status_code == 200, r.text
    assert client.get("/aircraft/B-9").json()["duty"] is None
    assert_envelope(client.delete("/aircraft/B-404/duty", headers=rec), 404)
    trail = client.get(
        "/audit",
        params={"resource_type": "aircraft", "resource_id": "B-9"},
        headers={"Authorization": "Bearer S-ADM"},
    ).json()["data"]
    assert [(e["action"], e["key_name"]) for e in trail] == [
        ("aircraft.create", "planner"),
        ("aircraft.duty", "planner"),
        ("aircraft.duty_cleared", "planner"),
    ]
    stored = park["segments"][0] | {"current_ma": 60.0, "time_s": 240.0}
    assert trail[1]["changes"] == {"duty": [None, {"segments": [stored]}]}
    assert trail[2]["changes"] == {"duty": [{"segments": [stored]}, None]}
    schema = client.get("/openapi.json").json()
    put_doc = schema["paths"]["/aircraft/{registration}/duty"]["put"]
    assert put_doc["x-required-roles"] == ["records", "admin"]


def test_a_duty_the_model_cannot_evaluate_is_a_422_naming_the_aircraft(client):
    """A stored failed table (the model could not evaluate the duty on the type)
    is a 422 for that type's valves on the aircraft, not a 500 or a 503 loop."""
    from app.models import AircraftDutyTable
    from app.models.base import utcnow
    from app.records.type_registry import parameter_key

    odd = {"segments": [{"name": "odd", "current_ma": 42, "time_s": 17}]}
    r = client.post(
        "/aircraft", json={"registration": "F-1", "flight_cycles": 0, "duty": odd}
    )
    assert r.status_code == 201, r.text
    create_valve(client, "V-F", aircraft_registration="F-1")
    assert client.post("/valves/V-F/oil-samples", json=sample("F-0", 0)).status_code
    state = client.app.state.service
    key = parameter_key(aircraft_duty.duty_type(PAPER, r.json()["duty"]))
    with state.db.write() as session, session.begin():
        session.add(
            AircraftDutyTable(
                key=key,
                type_id="nfpsv-paper",
                data={"failed": "IntegrationError: the step response diverged"},
                created_at=utcnow(),
            )
        )
    body = assert_envelope(client.get("/valves/V-F/remaining-life"), 422)
    assert "'F-1'" in body["detail"]
    assert "diverged" in body["detail"]
    assert body["fields"][0]["loc"] == ["aircraft", "F-1", "duty"]
