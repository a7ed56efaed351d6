"""Fleet records through the real HTTP stack, on SQLite and PostgreSQL:
aircraft and counters, installations and moves, aircraft samples, shop visits,
voids, the audit trail and scoped keys."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.app.factories import assert_envelope, create_valve, sample

CSV = (
    "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
    "contamination_class\n"
    "{v},{p}-1,2026-01-10T09:00:00Z,0,GJB420B,6\n"
    "{v},{p}-2,2026-04-02T09:00:00Z,2000,GJB420B,7\n"
    "{v},{p}-3,2026-07-15T09:00:00Z,4000,GJB420B,8\n"
)


def _aircraft(client: Any, reg: str, cycles: int, **extra: Any) -> dict[str, Any]:
    r = client.post(
        "/aircraft",
        json={"registration": reg, "aircraft_type": "A320", "flight_cycles": cycles}
        | extra,
    )
    assert r.status_code == 201, r.text
    return dict(r.json())


def _readme_valve(client: Any, valve_id: str, reg: str, prefix: str) -> None:
    """The README's BV-0042 history: levels 6, 7, 8 at 0, 2000, 4000 cycles."""
    create_valve(client, valve_id, aircraft_registration=reg)
    r = client.post(
        "/oil-samples/batch",
        content=CSV.format(v=valve_id, p=prefix),
        headers={"Content-Type": "text/csv"},
    )
    assert r.json().items() >= {"created": 3, "unchanged": 0}.items(), r.text


def _clearance(client: Any, valve_id: str, **params: Any) -> dict[str, Any]:
    r = client.get(f"/valves/{valve_id}/clearance", params=params)
    assert r.status_code == 200, r.text
    return dict(r.json())


def test_a_move_steps_the_level_the_path_never_runs_across_aircraft(client):
    """Samples at 0 and 1000 (class 6) on A-1, a move at 2000 to A-2, a class-10
    sample at 3000 on A-2: the level holds at 6 up to the move and 10 holds back
    to it, instead of running from 6 to 10 across the move."""
    create_valve(client, "V-MOVE", aircraft_registration="A-1")
    for sid, c, lv in (("M-0", 0, 6), ("M-1", 1000, 6)):
        r = client.post("/valves/V-MOVE/oil-samples", json=sample(sid, c, lv))
        assert r.status_code == 201, r.text
    assert (
        client.patch("/aircraft/A-1", json={"flight_cycles": 2000}).status_code == 200
    )
    r = client.post(
        "/valves/V-MOVE/removals",
        json={"aircraft_flight_cycles": 2000, "removed_at": "2020-01-21T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    _aircraft(client, "A-2", 10_000)
    r = client.post(
        "/valves/V-MOVE/installations",
        json={
            "aircraft_registration": "A-2",
            "position": "left main gear",
            "aircraft_flight_cycles": 10_000,
            "installed_at": "2020-01-22T00:00:00Z",
        },
    )
    assert r.status_code == 201, r.text
    r = client.post("/valves/V-MOVE/oil-samples", json=sample("M-3", 3000, 10))
    assert r.status_code == 201, r.text
    first = _clearance(client, "V-MOVE", at_flight_cycles=1000)
    k = first["erosion_um"] / 1000  # um per cycle at level 6
    at_move = _clearance(client, "V-MOVE", at_flight_cycles=2000)
    # level 6 held from 1000 to the move (2000 cycles at level 6 in all); linear
    # from 6 to 10 over 1000-2000 would give 1000 k + 1000 k (2^2 - 1)/(2 ln 2)
    assert at_move["erosion_um"] == pytest.approx(2000 * k, rel=1e-9)
    end = _clearance(client, "V-MOVE", at_flight_cycles=3000)
    assert end["erosion_um"] == pytest.approx(2000 * k + 1000 * 16 * k, rel=1e-9)


def test_moved_valve_keeps_its_erosion(client):
    """4000 cycles on B-6021, moved to B-7000 at 30000: the clearance at the move
    is unchanged, and later wear counts only the cycles installed on B-7000."""
    _readme_valve(client, "BV-0042", "B-6021", "LAB")
    _readme_valve(client, "BV-TWIN", "B-6022", "TWN")  # never moves
    assert (
        client.patch("/aircraft/B-6021", json={"flight_cycles": 4000}).status_code
        == 200
    )
    assert client.get("/valves/BV-0042").json()["flight_cycles"] == 4000
    before = _clearance(client, "BV-0042")
    # Hand check: level linear in cycles, erosion n k (2^(b-6) - 2^(a-6))/((b-a) ln 2):
    # 0-2000 (6 -> 7) is 2000 k / ln 2, 2000-4000 (7 -> 8) is 2 x that.
    first, second = (row["erosion_um"] for row in before["ledger"])
    assert second == pytest.approx(2 * first, rel=1e-12)
    k = first * math.log(2) / 2000  # um per cycle at level 6
    assert before["erosion_um"] == pytest.approx(3 * 2000 * k / math.log(2), rel=1e-12)
    # README step 4 gives 53.896 um at 5000 (level 8 held 1000 cycles, 4 k each).
    assert before["clearance_um"] + 1000 * 4 * k == pytest.approx(53.896, abs=5e-4)
    assert round(before["clearance_um"], 2) == 52.67

    r = client.post(
        "/valves/BV-0042/removals",
        json={"aircraft_flight_cycles": 4000, "removed_at": "2026-08-01T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    assert r.json()["flight_cycles_at_removal"] == 4000
    _aircraft(client, "B-7000", 30000)
    move = {
        "aircraft_registration": "B-7000",
        "position": "right main gear",
        "aircraft_flight_cycles": 30000,
        "installed_at": "2026-08-02T00:00:00Z",
    }
    r = client.post("/valves/BV-0042/installations", json=move)
    assert r.status_code == 201, r.text
    again = client.post("/valves/BV-0042/installations", json=move)
    assert again.status_code == 200, again.text  # identical re-send
    valve = client.get("/valves/BV-0042").json()
    assert (valve["flight_cycles"], valve["aircraft_registration"]) == (4000, "B-7000")
    at_move = _clearance(client, "BV-0042")
    assert at_move["clearance_um"] == before["clearance_um"]
    assert round(at_move["clearance_um"], 2) == 52.67

    # 1000 cycles on B-7000 (30000 -> 31000) are 1000 cycles of the valve: the
    # same answer as the twin that stayed on its aircraft to 5000 (README 53.896).
    client.patch("/aircraft/B-7000", json={"flight_cycles": 31000})
    client.patch("/aircraft/B-6022", json={"flight_cycles": 5000})
    assert client.get("/valves/BV-0042").json()["flight_cycles"] == 5000
    moved, twin = _clearance(client, "BV-0042"), _clearance(client, "BV-TWIN")
    assert moved["clearance_um"] == twin["clearance_um"]
    assert moved["clearance_um"] == pytest.approx(
        50 + k * (3 * 2000 / math.log(2) + 1000 * 4), rel=1e-12
    )
    life = client.get("/valves/BV-0042/remaining-life").json()
    twin_life = client.get("/valves/BV-TWIN/remaining-life").json()
    assert life["remaining_flight_cycles"] == twin_life["remaining_flight_cycles"]
    installs = client.get("/valves/BV-0042/installations").json()
    assert [i["aircraft_registration"] for i in installs["data"]] == [
        "B-6021",
        "B-7000",
    ]
    kinds = [e["kind"] for e in client.get("/valves/BV-0042/history").json()["data"]]
    assert kinds[0] == "installed"
    assert kinds.count("installed") == 2
    assert kinds.count("removed") == 1
    assert kinds.count("oil_sample") == 3


def test_moving_needs_removal_and_installation(client):
    create_valve(client, "BV-1")
    body = assert_envelope(
        client.post(
            "/valves/BV-1/installations",
            json={
                "aircraft_registration": "B-1234",
                "aircraft_flight_cycles": 0,
                "installed_at": "2026-01-01T00:00:00Z",
            },
        ),
        409,
    )
    assert "removals" in body["detail"]
    assert_envelope(
        client.post(
            "/valves/BV-1/installations",
            json={
                "aircraft_registration": "B-NONE",
                "aircraft_flight_cycles": 0,
                "installed_at": "2026-01-01T00:00:00Z",
            },
        ),
        404,
    )
    # A removed valve's counter does not advance.
    client.post(
        "/valves/BV-1/removals",
        json={"aircraft_flight_cycles": 0, "removed_at": "2026-01-02T00:00:00Z"},
    )
    assert_envelope(client.patch("/valves/BV-1", json={"flight_cycles": 10}), 409)


def test_placeholder_then_first_installation(client):
    """A valve registered without aircraft erodes as today (its own counter);
    its first installation replaces the placeholder from that count."""
    create_valve(client, "BV-P", aircraft_registration=None)
    client.post("/valves/BV-P/oil-samples", json=sample("P-1", 0, 6))
    assert client.patch("/valves/BV-P", json={"flight_cycles": 1000}).status_code == 200
    at_1000 = _clearance(client, "BV-P")["clearance_um"]
    _aircraft(client, "B-9", 20000)
    r = client.post(
        "/valves/BV-P/installations",
        json={
            "aircraft_registration": "B-9",
            "aircraft_flight_cycles": 20000,
            "installed_at": "2026-02-01T00:00:00Z",
        },
    )
    assert r.status_code == 201, r.text
    assert r.json()["flight_cycles_at_install"] == 1000
    installs = client.get("/valves/BV-P/installations").json()["data"]
    assert [i["placeholder"] for i in installs] == [True, False]
    assert installs[0]["flight_cycles_at_removal"] == 1000
    assert _clearance(client, "BV-P")["clearance_um"] == at_1000
    client.patch("/aircraft/B-9", json={"flight_cycles": 21000})
    assert client.get("/valves/BV-P").json()["flight_cycles"] == 2000


def test_aircraft_sample_applies_to_every_valve_on_the_system(client):
    _aircraft(client, "B-2", 0)
    for vid in ("L", "R"):
        create_valve(client, vid, aircraft_registration="B-2")
        client.post(f"/valves/{vid}/oil-samples", json=sample(f"{vid}-1", 0, 6))
    create_valve(client, "OTHER", aircraft_registration="B-3")
    client.post("/valves/OTHER/oil-samples", json=sample("O-1", 0, 6))
    client.patch("/aircraft/B-2", json={"flight_cycles": 2000})
    client.patch("/aircraft/B-3", json={"flight_cycles": 2000})
    before = {v: _clearance(client, v)["clearance_um"] for v in ("L", "R", "OTHER")}
    r = client.post(
        "/aircraft/B-2/oil-samples",
        json={
            "sample_id": "SYS-1",
            "sampled_at": "2026-03-01T00:00:00Z",
            "aircraft_flight_cycles": 2000,
            "contamination_standard": "GJB420B",
            "contamination_class": "8",
        },
    )
    assert r.status_code == 201, r.text
    after = {v: _clearance(client, v) for v in ("L", "R", "OTHER")}
    for v in ("L", "R"):
        # 6 -> 8 linear over 2000 cycles: 2000 k (4 - 1) / (2 ln 2) vs 2000 k.
        ratio = (after[v]["clearance_um"] - 50) / (before[v] - 50)
        assert ratio == pytest.approx(3 / (2 * math.log(2)), rel=1e-12)
        assert after[v]["samples"] == 2
    assert after["L"]["clearance_um"] == after["R"]["clearance_um"]
    assert after["OTHER"]["clearance_um"] == before["OTHER"]


def test_an_overhauled_per_nozzle_valve_wears_both_gaps_from_the_stated_clearance(
    client,
):
    """After an overhaul to 49.0 µm, both gaps of a per-nozzle valve grow from
    49.0: the frequency response's gaps are the clearance answer's, and their
    mean is the clearance."""
    create_valve(
        client, "BV-SO", aircraft_registration="B-6031", valve_type="nfpsv-steel"
    )
    for sid, c, lv in (("SO-0", 0, 6), ("SO-1", 2000, 8)):
        r = client.post("/valves/BV-SO/oil-samples", json=sample(sid, c, lv))
        assert r.status_code == 201, r.text
    client.patch("/aircraft/B-6031", json={"flight_cycles": 3000})
    client.post(
        "/valves/BV-SO/removals",
        json={"aircraft_flight_cycles": 3000, "removed_at": "2026-08-01T00:00:00Z"},
    )
    visit = {
        "visit_id": "SV-SO",
        "performed_at": "2026-08-05T00:00:00Z",
        "work": "overhaul",
        "clearance_after_um": 49.0,
    }
    assert client.post("/valves/BV-SO/shop-visits", json=visit).status_code == 201
    _aircraft(client, "B-6032", 100)
    r = client.post(
        "/valves/BV-SO/installations",
        json={
            "aircraft_registration": "B-6032",
            "aircraft_flight_cycles": 100,
            "installed_at": "2026-08-10T00:00:00Z",
        },
    )
    assert r.status_code == 201, r.text
    r = client.post(
        "/valves/BV-SO/oil-samples",
        json=sample("SO-2", 3500, 8) | {"sampled_at": "2026-09-01T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    client.patch("/aircraft/B-6032", json={"flight_cycles": 2100})
    now = _clearance(client, "BV-SO")
    assert now["initial_clearance_um"] == 49.0
    g1, g2 = now["clearance_by_nozzle_um"]
    assert min(g1, g2) > 49.0
    assert 0.5 * (g1 + g2) == pytest.approx(now["clearance_um"], rel=1e-12)
    fr = client.get("/valves/BV-SO/frequency-response")
    assert fr.status_code == 200, fr.text
    assert fr.json()["clearance_um"] == pytest.approx(now["clearance_um"], rel=1e-12)
    assert fr.json()["clearance_by_nozzle_um"] == pytest.approx([g1, g2], rel=1e-12)


def test_overhaul_restarts_from_the_stated_clearance(client):
    _readme_valve(client, "BV-O", "B-6021", "OVH")
    client.patch("/aircraft/B-6021", json={"flight_cycles": 4000})
    worn = _clearance(client, "BV-O")["clearance_um"]
    visit = {
        "visit_id": "SV-1",
        "performed_at": "2026-08-05T00:00:00Z",
        "work": "overhaul",
        "clearance_found_um": 52.3,
        "clearance_after_um": 50.4,
        "findings": "flapper face eroded; lapped",
    }
    body = assert_envelope(client.post("/valves/BV-O/shop-visits", json=visit), 409)
    assert "removals" in body["detail"]
    client.post(
        "/valves/BV-O/removals",
        json={"aircraft_flight_cycles": 4000, "removed_at": "2026-08-01T00:00:00Z"},
    )
    r = client.post("/valves/BV-O/shop-visits", json=visit)
    assert r.status_code == 201, r.text
    assert client.post("/valves/BV-O/shop-visits", json=visit).status_code == 200
    now = _clearance(client, "BV-O")
    assert (now["initial_clearance_um"], now["erosion_um"]) == (50.4, 0.0)
    assert now["clearance_um"] == 50.4
    # Hindsight before the overhaul is unchanged.
    assert _clearance(client, "BV-O", at_flight_cycles=3999)["clearance_um"] < worn
    _aircraft(client, "B-8", 100)
    client.post(
        "/valves/BV-O/installations",
        json={
            "aircraft_registration": "B-8",
            "aircraft_flight_cycles": 100,
            "installed_at": "2026-08-10T00:00:00Z",
        },
    )
    r = client.post(
        "/valves/BV-O/oil-samples",
        json=sample("OVH-9", 4500, 6) | {"sampled_at": "2026-09-01T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    client.patch("/aircraft/B-8", json={"flight_cycles": 1100})
    later = _clearance(client, "BV-O")
    assert later["as_of_flight_cycles"] == 5000
    k = later["ledger"][0]["erosion_um"] / 500  # level 6 from 4000 to 4500
    assert later["clearance_um"] == pytest.approx(50.4 + 1000 * k, rel=1e-9)
    visits = client.get("/valves/BV-O/history").json()["data"]
    assert [e["detail"]["findings"] for e in visits if e["kind"] == "shop_visit"] == [
        "flapper face eroded; lapped"
    ]
    assert_envelope(
        client.post(
            "/valves/BV-O/shop-visits",
            json={**visit, "visit_id": "SV-2", "clearance_after_um": None},
        ),
        422,
    )


def test_future_sample_refused_and_void_as_if_never_posted(client):
    create_valve(client, "V-A")
    create_valve(client, "V-B", aircraft_registration="B-5678")
    for vid in ("V-A", "V-B"):
        client.post(f"/valves/{vid}/oil-samples", json=sample(f"{vid}-1", 0, 6))
        client.post(f"/valves/{vid}/oil-samples", json=sample(f"{vid}-2", 3000, 7))
    body = assert_envelope(
        client.post(
            "/valves/V-A/oil-samples",
            json=sample("V-A-X", 3500, 9) | {"sampled_at": "2031-01-01T00:00:00Z"},
        ),
        422,
    )
    assert "future" in body["detail"]
    r = client.post("/valves/V-A/oil-samples", json=sample("V-A-3", 3500, 11))
    assert r.status_code == 201, r.text
    void = client.post("/oil-samples/V-A-3/void", json={"reason": "lab mix-up"})
    assert void.status_code == 201, void.text
    assert void.json()["void_reason"] == "lab mix-up"
    again = client.post("/oil-samples/V-A-3/void", json={"reason": "lab mix-up"})
    assert again.status_code == 200
    a = client.get("/valves/V-A/remaining-life").json()
    b = client.get("/valves/V-B/remaining-life").json()
    assert {k: v for k, v in a.items() if k != "valve_id"} == {
        k: v for k, v in b.items() if k != "valve_id"
    }
    ca, cb = _clearance(client, "V-A"), _clearance(client, "V-B")
    assert {k: v for k, v in ca.items() if k != "valve_id"} == {
        k: v for k, v in cb.items() if k != "valve_id"
    }
    listed = client.get("/valves/V-A/oil-samples").json()["data"]
    voided = [s for s in listed if s["voided"]]
    assert [(s["sample_id"], s["void_reason"]) for s in voided] == [
        ("V-A-3", "lab mix-up")
    ]
    # A correction names the sample it supersedes, which is voided with it.
    r = client.post(
        "/valves/V-A/oil-samples",
        json=sample("V-A-2b", 3000, 8) | {"supersedes": "V-A-2"},
    )
    assert r.status_code == 201, r.text
    listed = {
        s["sample_id"]: s for s in client.get("/valves/V-A/oil-samples").json()["data"]
    }
    assert listed["V-A-2"]["void_reason"] == "superseded by V-A-2b"
    assert _clearance(client, "V-A")["ledger"][0]["level_end"] == 8.0


def test_as_known_uses_only_what_was_known(client):
    create_valve(client, "K")
    client.post("/valves/K/oil-samples", json=sample("K-1", 0, 6))
    client.post("/valves/K/oil-samples", json=sample("K-2", 2000, 6))
    client.post("/valves/K/oil-samples", json=sample("K-3", 4000, 10))
    hind = _clearance(client, "K", at_flight_cycles=3000)
    known = _clearance(client, "K", at_flight_cycles=3000, as_known="true")
    k = known["erosion_um"] / 3000  # level 6 throughout, as known then
    assert known["samples"] == 2
    assert hind["erosion_um"] > known["erosion_um"]
    assert known["erosion_um"] == pytest.approx(3000 * k)
    life = client.get(
        "/valves/K/remaining-life", params={"at_flight_cycles": 3000, "as_known": True}
    ).json()
    assert life["basis"]["samples"] == 2
    assert life["basis"]["last_level"] == 6.0


def test_counter_readings_and_import(client):
    _aircraft(client, "B-10", 100)
    _aircraft(client, "B-11", 100)
    create_valve(client, "C-1", aircraft_registration="B-10", flight_cycles=100)
    r = client.patch(
        "/aircraft/B-10",
        json={"flight_cycles": 500, "read_at": "2026-03-01T00:00:00Z"},
    )
    assert r.json()["flight_cycles"] == 500
    # An older reading, consistent with the others, is stored in its place.
    r = client.patch(
        "/aircraft/B-10",
        json={"flight_cycles": 300, "read_at": "2026-02-01T00:00:00Z"},
    )
    assert r.status_code == 200, r.text
    assert [x["flight_cycles"] for x in r.json()["readings"]] == [100, 300, 500]
    assert r.json()["flight_cycles"] == 500
    assert_envelope(
        client.patch(
            "/aircraft/B-10",
            json={"flight_cycles": 200, "read_at": "2026-03-05T00:00:00Z"},
        ),
        409,
    )
    assert_envelope(client.patch("/aircraft/B-10", json={"flight_cycles": 400}), 409)
    r = client.post(
        "/aircraft-counters",
        json={
            "readings": [
                {
                    "registration": "B-10",
                    "flight_cycles": 800,
                    "read_at": "2026-11-01T00:00:00Z",
                },
                {
                    "registration": "B-11",
                    "flight_cycles": 900,
                    "read_at": "2026-11-01T00:00:00Z",
                },
            ]
        },
    )
    assert r.json() == {"aircraft": 2, "readings": 2, "unchanged": 0}, r.text
    assert client.get("/valves/C-1").json()["flight_cycles"] == 800
    r = client.post(
        "/aircraft-counters",
        content="registration,flight_cycles\nB-10,800\nB-11,1000\n",
        headers={"Content-Type": "text/csv"},
    )
    assert r.json() == {"aircraft": 1, "readings": 1, "unchanged": 1}, r.text
    r = client.post(
        "/aircraft-counters",
        json={
            "readings": [
                {"registration": "B-11", "flight_cycles": 2000},
                {"registration": "NOPE", "flight_cycles": 1},
            ]
        },
    )
    assert_envelope(r, 404)
    assert client.get("/aircraft/B-11").json()["flight_cycles"] == 1000
    # A valve's PATCH is a reading of its aircraft's counter.
    client.patch("/valves/C-1", json={"flight_cycles": 1200})
    assert client.get("/aircraft/B-10").json()["flight_cycles"] == 1200


KEYS = "lims:lab:S-LAB,shop1:shop+lab:S-SHOP,planner:records:S-REC,ops:admin:S-ADM"


def _h(secret: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {secret}"}


def test_scoped_keys_and_audit_trail(make_client):
    client = make_client(api_keys=KEYS)
    body = assert_envelope(
        client.post("/valves", json={"valve_id": "X-1"}, headers=_h("S-LAB")),
        403,
        "Forbidden",
    )
    assert "'records'" in body["detail"]
    assert "S-LAB" not in body["detail"]
    assert_envelope(client.post("/valves", json={"valve_id": "X-1"}), 401)
    r = client.post(
        "/valves",
        json={"valve_id": "X-1", "aircraft_registration": "B-1"},
        headers=_h("S-REC"),
    )
    assert r.status_code == 201, r.text
    assert_envelope(
        client.post(
            "/valves/X-1/oil-samples", json=sample("X-S1", 0), headers=_h("S-REC")
        ),
        403,
    )
    r = client.post(
        "/valves/X-1/oil-samples", json=sample("X-S1", 0), headers=_h("S-LAB")
    )
    assert r.status_code == 201, r.text
    r = client.post(
        "/valves/X-1/oil-samples", json=sample("X-S2", 10), headers=_h("S-SHOP")
    )
    assert r.status_code == 201, r.text
    # lab voids only what it posted; shop any sample.
    assert_envelope(
        client.post(
            "/oil-samples/X-S2/void", json={"reason": "x"}, headers=_h("S-LAB")
        ),
        403,
    )
    ok = client.post(
        "/oil-samples/X-S1/void", json={"reason": "dup"}, headers=_h("S-LAB")
    )
    assert ok.status_code == 201, ok.text
    ok = client.post(
        "/oil-samples/X-S2/void", json={"reason": "bad"}, headers=_h("S-SHOP")
    )
    assert ok.status_code == 201, ok.text
    r = client.patch(
        "/valves/X-1",
        json={"flight_cycles": 50},
        headers=_h("S-REC") | {"X-Request-ID": "req-42"},
    )
    assert r.status_code == 200, r.text
    assert_envelope(client.get("/audit", headers=_h("S-REC")), 403)
    assert_envelope(client.get("/audit"), 401)
    trail = client.get("/audit", headers=_h("S-ADM")).json()["data"]
    who = [(e["action"], e["key_name"]) for e in trail]
    assert who == [
        ("valve.create", "planner"),
        ("oil_sample.create", "lims"),
        ("oil_sample.create", "shop1"),
        ("oil_sample.void", "lims"),
        ("oil_sample.void", "shop1"),
        ("valve.update", "planner"),
    ]
    assert trail[-1]["request_id"] == "req-42"
    assert trail[-1]["changes"] == {"flight_cycles": 50}
    only = client.get(
        "/audit",
        params={"resource_type": "oil_sample", "resource_id": "X-S2"},
        headers=_h("S-ADM"),
    ).json()["data"]
    assert [e["action"] for e in only] == ["oil_sample.create", "oil_sample.void"]
    schema = client.get("/openapi.json").json()
    assert schema["paths"]["/valves"]["post"]["x-required-roles"] == [
        "records",
        "admin",
    ]
    assert schema["paths"]["/oil-samples/batch"]["post"]["x-required-roles"] == [
        "lab",
        "admin",
    ]


def test_bare_key_is_admin_and_bad_entries_fail(make_client):
    from app.core.config import Settings
    from app.core.security import authenticate

    settings = Settings(api_keys="plain-secret,lims:lab:S1")
    key = authenticate("Bearer plain-secret", settings)
    assert key is not None
    assert key.name == "key1"
    assert key.roles == {"admin"}
    lab = authenticate("Bearer S1", settings)
    assert lab is not None
    assert (lab.name, set(lab.roles)) == ("lims", {"lab"})
    assert authenticate("Bearer S2", settings) is None
    assert authenticate("Basic S1", settings) is None
    assert "S1" not in repr(lab)
    with pytest.raises(ValueError, match="unknown roles"):
        Settings(api_keys="x:pilot:S3")
    client = make_client(api_keys="plain-secret")
    r = client.post("/valves", json={"valve_id": "A-1"}, headers=_h("plain-secret"))
    assert r.status_code == 201, r.text


def test_audit_is_append_only(client, db_url):
    from sqlalchemy import create_engine, text
    from sqlalchemy.exc import DBAPIError

    from app.core.db import normalise_url

    create_valve(client, "AU-1")
    engine = create_engine(normalise_url(db_url))
    try:
        for statement in (
            "UPDATE audit_events SET key_name = 'x'",
            "DELETE FROM audit_events",
        ):
            with pytest.raises(DBAPIError, match="append-only"), engine.begin() as conn:
                conn.execute(text(statement))
        with engine.connect() as conn:
            names = (
                conn.execute(text("SELECT key_name FROM audit_events")).scalars().all()
            )
        assert names == ["open"]
    finally:
        engine.dispose()


def test_flush_steps_the_level_and_keeps_the_wear_before_it(client):
    """Dirty oil (level 9) to 2000 cycles, a flush at 3000, a clean sample (5) at
    4000: the wear to 3000 is what it was before the clean sample arrived, and
    3000-4000 erodes at the clean level (no interpolation across the flush)."""
    create_valve(client, "F-1", aircraft_registration="B-F")
    client.post("/valves/F-1/oil-samples", json=sample("F-S1", 0, 9))
    client.post("/valves/F-1/oil-samples", json=sample("F-S2", 2000, 9))
    r = client.patch(
        "/aircraft/B-F",
        json={"flight_cycles": 3000, "read_at": "2026-05-01T00:00:00Z"},
    )
    assert r.status_code == 200, r.text
    flush = {
        "event_id": "FL-1",
        "kind": "flush",
        "aircraft_flight_cycles": 3000,
        "performed_at": "2026-05-01T00:00:00Z",
    }
    r = client.post("/aircraft/B-F/fluid-events", json=flush)
    assert r.status_code == 201, r.text
    assert client.post("/aircraft/B-F/fluid-events", json=flush).status_code == 200
    before = _clearance(client, "F-1", at_flight_cycles=3000)
    r = client.post(
        "/valves/F-1/oil-samples",
        json=sample("F-S3", 4000, 5) | {"sampled_at": "2026-06-01T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    after = _clearance(client, "F-1", at_flight_cycles=3000)
    assert after["erosion_um"] == before["erosion_um"]
    k = before["erosion_um"] / (3000 * 8)  # level 9 is 2^3 = 8 times level 6
    full = _clearance(client, "F-1", at_flight_cycles=4000)
    assert full["erosion_um"] == pytest.approx(3000 * 8 * k + 1000 * 0.5 * k, rel=1e-12)
    assert [r["level_start"] for r in full["ledger"]] == [9.0, 9.0, 5.0]
    # A stated class after a fluid change steps the level to it at once.
    change = {
        "event_id": "FC-1",
        "kind": "fluid_change",
        "aircraft_flight_cycles": 4500,
        "performed_at": "2026-06-10T00:00:00Z",
        "contamination_standard": "GJB420B",
        "contamination_class_after": "3",
    }
    r = client.patch("/aircraft/B-F", json={"flight_cycles": 5000})
    assert r.status_code == 200, r.text
    assert client.post("/aircraft/B-F/fluid-events", json=change).status_code == 201
    later = _clearance(client, "F-1")
    assert later["ledger"][-1]["level_start"] == 3.0
    assert later["erosion_um"] == pytest.approx(
        full["erosion_um"] + 500 * 0.5 * k + 500 * 0.125 * k, rel=1e-12
    )
    # Voiding the fluid change gives back the answer without it.
    client.post("/fluid-events/FC-1/void", json={"reason": "wrong aircraft"})
    assert _clearance(client, "F-1")["erosion_um"] == pytest.approx(
        full["erosion_um"] + 1000 * 0.5 * k, rel=1e-12
    )


def test_fleet_ranking_uses_the_records(client):
    """The fleet ranking gives a valve's own answer, system samples included."""
    _aircraft(client, "B-FL", 0)
    create_valve(client, "FL-1", aircraft_registration="B-FL")
    create_valve(client, "FL-2", aircraft_registration="B-OTHER")
    for vid in ("FL-1", "FL-2"):
        client.post(f"/valves/{vid}/oil-samples", json=sample(f"{vid}-S", 0, 6))
    client.patch("/aircraft/B-FL", json={"flight_cycles": 1000})
    client.post(
        "/aircraft/B-FL/oil-samples",
        json={
            "sample_id": "FL-SYS",
            "sampled_at": "2026-03-01T00:00:00Z",
            "aircraft_flight_cycles": 1000,
            "contamination_standard": "GJB420B",
            "contamination_class": "9",
        },
    )
    ranked = {
        e["valve_id"]: e for e in client.get("/fleet/remaining-life").json()["data"]
    }
    for vid in ("FL-1", "FL-2"):
        own = client.get(f"/valves/{vid}/remaining-life").json()
        assert ranked[vid]["remaining_flight_cycles"] == own["remaining_flight_cycles"]
        assert ranked[vid]["clearance_um"] == pytest.approx(
            own["clearance_um"], rel=1e-12
        )
    assert (
        ranked["FL-1"]["remaining_flight_cycles"]
        < ranked["FL-2"]["remaining_flight_cycles"]
    )


def test_batch_items_of_aircraft_json_and_csv(client):
    _aircraft(client, "B-BA", 0)
    create_valve(client, "BA-1", aircraft_registration="B-BA")
    client.patch("/aircraft/B-BA", json={"flight_cycles": 1000})
    aircraft_item = {
        "sample_id": "BA-SYS-1",
        "aircraft_registration": "B-BA",
        "aircraft_flight_cycles": 1000,
        "sampled_at": "2026-02-01T00:00:00Z",
        "contamination_standard": "GJB420B",
        "contamination_class": "8",
    }
    valve_item = sample("BA-OWN-1", 0, 6, valve_id="BA-1")
    r = client.post("/oil-samples/batch", json={"samples": [valve_item, aircraft_item]})
    assert r.json().items() >= {"created": 2, "unchanged": 0}.items(), r.text
    again = client.post(
        "/oil-samples/batch", json={"samples": [valve_item, aircraft_item]}
    )
    assert again.json().items() >= {"created": 0, "unchanged": 2}.items(), again.text
    got = _clearance(client, "BA-1")
    assert (got["samples"], got["ledger"][-1]["level_end"]) == (2, 8.0)
    # An item with both, or an aircraft item with flight_cycles, is a 422.
    for bad in (
        {**aircraft_item, "valve_id": "BA-1"},
        {**aircraft_item, "flight_cycles": 10},
        {**valve_item, "flight_cycles": None},
    ):
        assert_envelope(client.post("/oil-samples/batch", json={"samples": [bad]}), 422)
    # Unknown aircraft: nothing of the batch is stored.
    r = client.post(
        "/oil-samples/batch",
        json={
            "samples": [
                sample("BA-OWN-2", 500, 6, valve_id="BA-1"),
                {**aircraft_item, "sample_id": "X", "aircraft_registration": "NOPE"},
            ]
        },
    )
    assert_envelope(r, 404)
    assert client.get("/valves/BA-1/oil-samples").json()["count"] == 1
    csv_text = (
        "sample_id,aircraft_registration,aircraft_flight_cycles,system,sampled_at,"
        "contamination_standard,contamination_class,valve_id,flight_cycles\n"
        "BA-SYS-2,B-BA,1000,brake,2026-02-02T00:00:00Z,GJB420B,8,,\n"
        "BA-OWN-3,,,,2026-02-03T00:00:00Z,GJB420B,8,BA-1,1000\n"
    )
    r = client.post(
        "/oil-samples/batch", content=csv_text, headers={"Content-Type": "text/csv"}
    )
    assert r.json().items() >= {"created": 2, "unchanged": 0}.items(), r.text


def test_valve_found_by_part_and_serial_number(client):
    create_valve(client, "PN-1", part_number="PN-7731", serial_number="SN-1")
    create_valve(client, "PN-2", part_number="PN-7731", serial_number="SN-2")
    got = client.get(
        "/valves", params={"part_number": "PN-7731", "serial_number": "SN-2"}
    ).json()
    assert [v["valve_id"] for v in got["data"]] == ["PN-2"]
    assert client.get("/valves", params={"part_number": "PN-7731"}).json()["count"] == 2
