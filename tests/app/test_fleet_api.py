"""Fleet learning and the pictures of measurements,
through real HTTP on SQLite and PostgreSQL.

Every valve is the README's BV-0042 history (levels 6, 7, 8 at 0, 2000, 4000
cycles; oil-only clearance at 4000 is 52.67 µm); a teardown at 4000 cycles
reading 54-55 µm says the valve erodes faster than the model's default.
"""

from __future__ import annotations

from typing import Any

import pytest

from engine.population import MIN_VALVES
from tests.app.factories import assert_envelope, sample, valve

T = "2026-08-05T10:00:00Z"
KEYS = "adm:admin:S-ADM,shop1:shop:S-SHOP,rec:records:S-REC"
ADMIN = {"Authorization": "Bearer S-ADM"}
SHOP = {"Authorization": "Bearer S-SHOP"}
EF = "/valve-types/nfpsv-paper/erosion-factor"


def _valves(client: Any, ids: list[str], **fields: Any) -> None:
    for vid in ids:
        r = client.post("/valves", json=valve(vid, **fields), headers=ADMIN)
        assert r.status_code == 201, r.text
    batch = [
        sample(f"{vid}-S{i}", c, lv, valve_id=vid)
        for vid in ids
        for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
    ]
    r = client.post("/oil-samples/batch", json={"samples": batch}, headers=ADMIN)
    assert r.status_code == 201, r.text


def _measure(client: Any, vid: str, mid: str, value: float, **extra: Any) -> None:
    body = {
        "measurement_id": mid,
        "kind": "clearance_um",
        "value": value,
        "flight_cycles": 4000,
        "measured_at": T,
        "source": "inspection",
    } | extra
    r = client.post(f"/valves/{vid}/measurements", json=body, headers=SHOP)
    assert r.status_code == 201, r.text


def _get(client: Any, path: str) -> dict[str, Any]:
    r = client.get(path)
    assert r.status_code == 200, r.text
    return dict(r.json())


def test_the_fleet_prior_from_five_valves_moves_every_valve_of_the_type(make_client):
    client = make_client(api_keys=KEYS)
    ids = [f"F-{i}" for i in range(MIN_VALVES + 1)]
    b = ids[-1]  # never measured
    _valves(client, ids)
    ef = _get(client, EF)
    assert ef["valves"] == 0
    assert ef["enabled"] is False
    assert ef["prior"] == "default"
    assert ef["revision"] == 0
    assert ef["updated_at"] is None
    assert (ef["median"], ef["log_sigma"]) == (1.0, 0.35)
    life_before = _get(client, f"/valves/{b}/remaining-life")
    clear_before = _get(client, f"/valves/{b}/clearance")
    assert "prior" not in life_before["basis"]  # today's answer, unchanged

    for i, vid in enumerate(ids[: MIN_VALVES - 1]):
        _measure(client, vid, f"TD-{vid}", 54.0 + 0.25 * i)
    ef = _get(client, EF)
    assert ef["valves"] == MIN_VALVES - 1
    assert ef["measurements"] == MIN_VALVES - 1
    assert ef["enabled"] is False
    assert ef["revision"] == MIN_VALVES - 1
    assert ef["median"] > 1.0  # fitted, not yet the prior
    # below MIN_VALVES a valve without measurements answers as before
    assert _get(client, f"/valves/{b}/remaining-life") == life_before

    _measure(client, ids[MIN_VALVES - 1], "TD-5", 55.0)
    ef = _get(client, EF)
    assert ef["valves"] == MIN_VALVES
    assert ef["enabled"] is True
    assert ef["switch"] == "default"
    assert ef["prior"] == "fleet"
    assert ef["updated_at"] is not None
    assert ef["median_p05"] < ef["median"] < ef["median_p95"]
    median = ef["median"]
    assert 1.1 < median < 2.0
    life_after = _get(client, f"/valves/{b}/remaining-life")
    clear_after = _get(client, f"/valves/{b}/clearance")
    assert life_after["basis"]["prior"] == "fleet"
    assert (
        life_after["remaining_flight_cycles_p50"]
        < (life_before["remaining_flight_cycles_p50"])
    )
    # without measurements: the depth per cycle times the fleet median, exactly
    assert clear_after["erosion_um"] == pytest.approx(
        clear_before["erosion_um"] * median, rel=1e-9
    )
    # the fleet ranking answers B as its own remaining life does
    ranked = _get(client, "/fleet/remaining-life?limit=100")["data"]
    row = next(e for e in ranked if e["valve_id"] == b)
    assert row["remaining_flight_cycles"] == life_after["remaining_flight_cycles"]
    assert row["clearance_um"] == pytest.approx(clear_after["clearance_um"], rel=1e-9)
    # a measured valve's posterior uses the fleet prior too
    assert _get(client, f"/valves/{ids[0]}/remaining-life")["basis"]["prior"] == "fleet"

    # one more measurement on valve A is seen at once by valve B
    _measure(client, ids[0], "TD-A2", 56.0, flight_cycles=4000)
    ef2 = _get(client, EF)
    assert ef2["revision"] == ef["revision"] + 1
    assert ef2["measurements"] == MIN_VALVES + 1
    assert ef2["median"] > median
    clear_b2 = _get(client, f"/valves/{b}/clearance")
    assert clear_b2["erosion_um"] == pytest.approx(
        clear_before["erosion_um"] * ef2["median"], rel=1e-9
    )

    # the switch: admin only, audited; off gives today's answers back
    body = {"enabled": False}
    assert_envelope(client.patch(EF, json=body, headers=SHOP), 403)
    assert_envelope(client.patch(EF, json=body), 401)
    r = client.patch(EF, json=body, headers=ADMIN)
    assert r.status_code == 200, r.text
    assert r.json()["enabled"] is False
    assert r.json()["switch"] == "off"
    assert _get(client, f"/valves/{b}/remaining-life") == life_before
    audit = client.get("/audit", headers=ADMIN).json()["data"]
    switch = [e for e in audit if e["action"] == "valve_type.erosion_factor_switch"]
    assert switch[-1]["changes"] == {"enabled": {"from": None, "to": False}}
    assert switch[-1]["key_name"] == "adm"
    r = client.patch(EF, json={"enabled": None}, headers=ADMIN)
    assert r.json()["enabled"] is True
    assert r.json()["switch"] == "default"
    assert_envelope(client.get("/valve-types/NOPE/erosion-factor"), 404)

    # pictures with measurements (the valve page: the next test, and the browser)
    png = client.get(f"/valves/{ids[0]}/plots/clearance?format=png")
    assert png.headers["content-type"] == "image/png"
    assert len(png.content) > 20_000
    fan = client.get(f"/valves/{ids[0]}/plots/remaining-life")
    assert fan.headers["content-type"].startswith("image/svg+xml")
    assert "before (oil only)" in fan.text
    pop = client.get("/valve-types/nfpsv-paper/plots/erosion-factor")
    assert pop.headers["content-type"].startswith("image/svg+xml")
    assert len(pop.content) > 20_000
    assert f"fleet: median {ef2['median']:.3f}" in pop.text
    assert f"valves' own evidence ({MIN_VALVES}" in pop.text


def test_inconsistent_and_for_cause_measurements_are_left_out_of_the_fit(client):
    _valves(client, ["W-ODD", "W-OK"])
    r = client.post(
        "/aircraft",
        json={"registration": "B-7001", "aircraft_type": "A320", "flight_cycles": 0},
    )
    assert r.status_code == 201, r.text
    r = client.post("/valves", json=valve("W-CAUSE", aircraft_registration="B-7001"))
    assert r.status_code == 201, r.text
    assert (
        client.patch("/aircraft/B-7001", json={"flight_cycles": 4000}).status_code
        == 200
    )
    batch = [
        sample(f"W-CAUSE-S{i}", c, lv, valve_id="W-CAUSE")
        for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
    ]
    assert client.post("/oil-samples/batch", json={"samples": batch}).status_code == 201
    # 45 µm: below the installed 50, inconsistent with any erosion
    _measure(client, "W-ODD", "ODD", 45.0)
    life = _get(client, "/valves/W-ODD/remaining-life")
    assert life["inconsistent_measurements"] == ["ODD"]
    ef = _get(client, EF)
    assert (ef["valves"], ef["measurements"]) == (0, 0)
    # removed for cause, then torn down: kept, shown, not fitted
    r = client.post(
        "/valves/W-CAUSE/removals",
        json={
            "aircraft_flight_cycles": 4000,
            "removed_at": "2026-08-01T00:00:00Z",
            "reason": "brake pressure low",
            "for_cause": True,
        },
    )
    assert r.status_code == 201, r.text
    assert r.json()["removed_for_cause"] is True
    _measure(client, "W-CAUSE", "TD-CAUSE", 56.0)
    ef = _get(client, EF)
    assert (ef["valves"], ef["excluded_valves"]) == (0, 1)
    _measure(client, "W-OK", "TD-OK", 54.0)
    ef = _get(client, EF)
    assert (ef["valves"], ef["measurements"], ef["excluded_valves"]) == (1, 1, 1)
    assert ef["enabled"] is False
    page = client.get("/ui/valves/W-ODD").text
    assert "Inconsistent with the history:" in page
    assert "<strong>inconsistent</strong>" in page
    svg = client.get("/valves/W-ODD/plots/clearance").text
    assert "inconsistent teardown clearance" in svg
    assert "given the measurements: p05-p95 (default prior)" in svg
