"""Measurements: storage, batches, roles, the posterior in the
clearance and remaining-life answers, through real HTTP on SQLite and PostgreSQL.

The valve is the README's BV-0042 (levels 6, 7, 8 at 0, 2000, 4000 cycles; the
oil-only clearance at 4000 is 52.67 µm)."""

from __future__ import annotations

from typing import Any

import pytest

from app.prognosis import measurement_posterior
from app.prognosis import measurements as service
from app.schemas.measurement import MeasurementKind
from engine.measurements import DEFAULT_SIGMA, KINDS
from tests.app.factories import assert_envelope, create_valve, sample

T = "2026-08-05T10:00:00Z"


def _valve(client: Any, valve_id: str = "BV-0042", **fields: Any) -> None:
    create_valve(client, valve_id, **fields)
    r = client.post(
        "/oil-samples/batch",
        json={
            "samples": [
                sample(f"{valve_id}-S{i}", c, lv, valve_id=valve_id)
                for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
            ]
        },
    )
    assert r.status_code == 201, r.text


def _m(mid: str, kind: str = "clearance_um", value: float = 55.0, **extra: Any):
    body: dict[str, Any] = {
        "measurement_id": mid,
        "kind": kind,
        "value": value,
        "flight_cycles": 4000,
        "measured_at": T,
        "source": "inspection",
    }
    body.update(extra)
    return body


def _get(client: Any, path: str, **params: Any) -> dict[str, Any]:
    r = client.get(path, params=params)
    assert r.status_code == 200, r.text
    return dict(r.json())


def test_the_api_kinds_are_the_engines() -> None:
    assert set(MeasurementKind.__args__) == set(KINDS)  # type: ignore[attr-defined]
    assert set(service.CONDITIONS) == set(KINDS)


def test_post_list_resend_conflict_void_and_history(client):
    _valve(client)
    r = client.post("/valves/BV-0042/measurements", json=_m("TD-1"))
    assert r.status_code == 201, r.text
    got = r.json()
    assert got["sigma"] == DEFAULT_SIGMA["clearance_um"] == 0.5  # the default
    assert (got["kind"], got["value"], got["flight_cycles"]) == (
        "clearance_um",
        55.0,
        4000,
    )
    assert got["in_model_range"] is True
    assert got["record"] == "measurement"
    # identical re-send (sigma given equal to the default is the same content)
    again = client.post("/valves/BV-0042/measurements", json=_m("TD-1", sigma=0.5))
    assert again.status_code == 200, again.text
    body = assert_envelope(
        client.post("/valves/BV-0042/measurements", json=_m("TD-1", value=56.0)), 409
    )
    assert "TD-1" in body["detail"]
    listed = _get(client, "/valves/BV-0042/measurements")
    assert [m["measurement_id"] for m in listed["data"]] == ["TD-1"]

    hist = _get(client, "/valves/BV-0042/history")
    kinds = [(e["kind"], e["record_id"]) for e in hist["data"]]
    assert ("measurement", "TD-1") in kinds

    void = client.post("/measurements/TD-1/void", json={"reason": "wrong valve"})
    assert void.status_code == 201, void.text
    assert (
        client.post(
            "/measurements/TD-1/void", json={"reason": "wrong valve"}
        ).status_code
        == 200
    )
    assert_envelope(client.post("/measurements/NOPE/void", json={"reason": "x"}), 404)
    listed = _get(client, "/valves/BV-0042/measurements")
    assert listed["data"][0]["voided"] is True
    assert listed["data"][0]["void_reason"] == "wrong valve"
    hist = _get(client, "/valves/BV-0042/history")
    assert ("void", "TD-1") in [(e["kind"], e["record_id"]) for e in hist["data"]]
    audit = _get(client, "/audit", resource_type="measurement", resource_id="TD-1")
    assert [a["action"] for a in audit["data"]] == [
        "measurement.create",
        "measurement.void",
    ]


def test_refusals_name_the_field_and_what_is_allowed(client):
    _valve(client)

    def post(body: dict[str, Any], status: int = 422) -> dict[str, Any]:
        return assert_envelope(
            client.post("/valves/BV-0042/measurements", json=body), status
        )

    err = post(_m("X", kind="gap_um"))
    assert err["fields"][0]["loc"][-1] == "kind"
    assert "clearance_um" in err["fields"][0]["msg"]
    err = post(_m("X", kind="brake_pressure_mpa", value=20.0, source="bite"))
    assert err["fields"][0]["loc"] == ["conditions", "current_ma"]
    err = post(
        _m(
            "X",
            "brake_pressure_mpa",
            20.0,
            source="bite",
            conditions={"current_ma": 45},
        )
    )
    assert err["fields"][0]["loc"] == ["conditions", "current_ma"]
    assert "10, 20, 30, 40, 50, 60 mA" in err["fields"][0]["msg"]
    err = post(_m("X", "dead_zone_ma", 3.2, conditions={"current_ma": 60.0}))
    assert err["fields"][0]["loc"] == ["conditions", "current_ma"]
    assert "no conditions" in err["fields"][0]["msg"]
    err = post(
        _m("X", "quiescent_flow_lpm", 0.55, conditions={"supply_pressure_mpa": 30.0})
    )
    assert err["fields"][0]["loc"] == ["conditions", "supply_pressure_mpa"]
    assert "21 MPa" in err["fields"][0]["msg"]
    err = post(_m("X", flight_cycles=4001))
    assert err["fields"][0]["loc"] == ["flight_cycles"]
    assert "4000" in err["detail"]
    err = post(_m("X", sigma=0.0))
    assert err["fields"][0]["loc"][-1] == "sigma"
    assert_envelope(client.post("/valves/NOPE/measurements", json=_m("X")), 404)
    assert _get(client, "/valves/BV-0042/measurements")["count"] == 0


def test_batches_json_and_csv_all_or_nothing(client):
    _valve(client, "BV-A")
    _valve(client, "BV-B")
    items = [
        _m("B-1", valve_id="BV-A"),
        _m(
            "B-2",
            "brake_pressure_mpa",
            20.9,
            valve_id="BV-B",
            source="bench",
            conditions={"current_ma": 60},
        ),
    ]
    r = client.post("/measurements/batch", json={"measurements": items})
    assert r.status_code == 201, r.text
    assert r.json() == {"created": 2, "unchanged": 0, "out_of_model_range": []}
    r = client.post("/measurements/batch", json={"measurements": items})
    assert r.json() == {"created": 0, "unchanged": 2, "out_of_model_range": []}
    # one bad item (an unknown valve): nothing of the batch is stored
    bad = [_m("B-3", valve_id="BV-A"), _m("B-4", valve_id="NOPE")]
    err = assert_envelope(
        client.post("/measurements/batch", json={"measurements": bad}), 404
    )
    assert err["fields"][0]["loc"] == [1, "valve_id"]
    assert _get(client, "/valves/BV-A/measurements")["count"] == 1
    # a reused id with other content: 409, nothing stored
    clash = [_m("B-5", valve_id="BV-A"), _m("B-1", valve_id="BV-A", value=54.0)]
    assert_envelope(
        client.post("/measurements/batch", json={"measurements": clash}), 409
    )
    assert _get(client, "/valves/BV-A/measurements")["count"] == 1

    csv = (
        "measurement_id,valve_id,kind,value,sigma,flight_cycles,measured_at,source,"
        "current_ma,supply_pressure_mpa\n"
        f"C-1,BV-A,dead_zone_ma,3.3,,4000,{T},bench,,\n"
        f"C-2,BV-A,brake_pressure_mpa,20.8,0.2,4000,{T},bench,60,\n"
        f"C-3,BV-B,quiescent_flow_lpm,0.553,,4000,{T},bench,,21\n"
        f"C-4,BV-B,clearance_um,400,,4000,{T},inspection,,\n"
    )
    r = client.post(
        "/measurements/batch", content=csv, headers={"Content-Type": "text/csv"}
    )
    assert r.status_code == 201, r.text
    assert r.json() == {"created": 4, "unchanged": 0, "out_of_model_range": ["C-4"]}
    listed = {
        m["measurement_id"]: m
        for m in _get(client, "/valves/BV-A/measurements")["data"]
    }
    assert listed["C-1"]["sigma"] == DEFAULT_SIGMA["dead_zone_ma"]
    assert listed["C-2"]["sigma"] == 0.2
    assert listed["C-2"]["conditions"] == {
        "current_ma": 60.0,
        "supply_pressure_mpa": None,
    }
    out = {
        m["measurement_id"]: m
        for m in _get(client, "/valves/BV-B/measurements")["data"]
    }
    assert out["C-4"]["in_model_range"] is False  # stored and flagged, not refused
    # a bad row names its line; nothing of the file is stored
    bad_csv = (
        "measurement_id,valve_id,kind,value,flight_cycles,measured_at,source\n"
        f"C-5,BV-A,clearance_um,55,4000,{T},inspection\n"
        f"C-6,BV-A,clearance_um,abc,4000,{T},inspection\n"
    )
    err = assert_envelope(
        client.post(
            "/measurements/batch", content=bad_csv, headers={"Content-Type": "text/csv"}
        ),
        422,
    )
    assert err["fields"][0]["loc"] == [1, "value"]
    assert "line 3" in err["detail"]
    # a body the CSV reader cannot split (a bare carriage return inside a field,
    # as the fuzzer sent) is a 422 naming the line, not a 500
    err = assert_envelope(
        client.post(
            "/measurements/batch",
            content=bad_csv.replace("C-6", "C\r6"),
            headers={"Content-Type": "text/csv"},
        ),
        422,
    )
    assert "malformed near line 3" in err["detail"]
    assert "C-5" not in {
        m["measurement_id"] for m in _get(client, "/valves/BV-A/measurements")["data"]
    }


def test_a_teardown_clearance_moves_the_answer_and_voiding_restores_it(client):
    _valve(client)
    rl0 = client.get("/valves/BV-0042/remaining-life")
    cl0 = client.get("/valves/BV-0042/clearance")
    oil_rl, oil_cl = rl0.json(), cl0.json()
    assert round(oil_cl["clearance_um"], 2) == 52.67  # the README's
    assert "inconsistent_with_history" not in oil_rl
    assert "measurements" not in oil_rl["basis"]
    assert "basis" not in oil_cl

    # measured 2.3 µm above the oil-only estimate, at sigma 0.5
    r = client.post("/valves/BV-0042/measurements", json=_m("TD-1", value=55.0))
    assert r.status_code == 201, r.text
    cl = _get(client, "/valves/BV-0042/clearance")
    rl = _get(client, "/valves/BV-0042/remaining-life")
    assert cl["basis"]["measurements"] == rl["basis"]["measurements"] == 1
    assert rl["basis"]["prior"] == "default"
    assert rl["inconsistent_with_history"] is False
    assert rl["inconsistent_measurements"] == []
    # the posterior clearance sits near the reading, far from the oil-only one
    assert cl["clearance_p50_um"] == pytest.approx(55.0, abs=0.6)
    assert cl["clearance_p50_um"] > oil_cl["clearance_p50_um"] + 1.5
    assert cl["clearance_p95_um"] - cl["clearance_p05_um"] < 2.5
    # a faster-eroding valve: a factor above 1, and less life left
    ef = rl["basis"]["erosion_factor"]
    assert ef["p05"] < ef["p50"] < ef["p95"]
    assert ef["p50"] > 1.3
    assert (
        rl["remaining_flight_cycles_p50"] < 0.8 * oil_rl["remaining_flight_cycles_p50"]
    )
    assert rl["basis"]["effective_sample_size"] >= 500
    # the deterministic fields follow the posterior medians: the clearance at its
    # median, eroding at the median factor at the held level; oil-only in basis
    assert cl["clearance_um"] == rl["clearance_um"] == cl["clearance_p50_um"]
    assert cl["erosion_um"] == pytest.approx(
        oil_cl["erosion_um"] + cl["clearance_um"] - oil_cl["clearance_um"], abs=1e-9
    )
    assert cl["basis"]["oil_only"] == {
        "clearance_um": oil_cl["clearance_um"],
        "erosion_um": oil_cl["erosion_um"],
    }
    assert rl["basis"]["oil_only"] == {
        "clearance_um": oil_rl["clearance_um"],
        "remaining_flight_cycles": oil_rl["remaining_flight_cycles"],
        "predicted_failure_flight_cycles": oil_rl["predicted_failure_flight_cycles"],
    }
    th = rl["threshold_clearance_um"]
    # the oil-only rate at the held level, from the oil-only deterministic answer
    oil_rate = (th - oil_rl["clearance_um"]) / oil_rl["remaining_flight_cycles"]
    left = (th - rl["clearance_um"]) / (oil_rate * ef["p50"])
    assert rl["remaining_flight_cycles"] == pytest.approx(left, abs=1.5)
    assert (
        rl["predicted_failure_flight_cycles"]
        == rl["as_of_flight_cycles"] + rl["remaining_flight_cycles"]
    )
    assert rl["health"] == pytest.approx(
        (th - rl["clearance_um"]) / (th - oil_cl["initial_clearance_um"])
    )
    assert rl["failed"] is False
    assert rl["model"] == oil_rl["model"]

    # use_measurements=false: the oil-only answer, byte for byte
    assert (
        client.get("/valves/BV-0042/remaining-life?use_measurements=false").content
        == rl0.content
    )
    assert (
        client.get("/valves/BV-0042/clearance?use_measurements=false").content
        == cl0.content
    )
    # as known at 3999 cycles: the reading at 4000 is not known yet
    early = _get(
        client, "/valves/BV-0042/remaining-life", at_flight_cycles=3999, as_known=True
    )
    assert "measurements" not in early["basis"]
    # hindsight at 3000: the reading at 4000 is after the answer's count, unused
    back = _get(client, "/valves/BV-0042/clearance", at_flight_cycles=3000)
    assert "basis" not in back

    client.post("/measurements/TD-1/void", json={"reason": "wrong valve"})
    assert client.get("/valves/BV-0042/remaining-life").content == rl0.content
    assert client.get("/valves/BV-0042/clearance").content == cl0.content


@pytest.mark.parametrize("backend", ["sqlite"])
def test_the_schedule_scenario_uses_the_posterior(client):
    """``scenario=schedule`` with a teardown: the same posterior draws as under
    ``hold`` (the reading is at the last sample), each draw's remaining life
    mapped through the schedule: level 8 for the first period (5000 cycles from
    the last sample, at the as-of count 4000), then level 9 at half the rate."""
    _valve(client)
    at = {"at_flight_cycles": 4000}
    path = "/valves/BV-0042/remaining-life"
    oil = _get(client, path, scenario="schedule", **at)
    client.post("/valves/BV-0042/measurements", json=_m("TD-1", value=55.0))
    hold = _get(client, path, **at)
    sched = _get(client, path, scenario="schedule", **at)
    assert sched["scenario"] == "schedule"
    assert sched["basis"]["measurements"] == 1
    assert sched["basis"]["erosion_factor"] == hold["basis"]["erosion_factor"]
    assert sched["inconsistent_with_history"] is False

    def mapped(r: float) -> float:  # hold's cycles -> the schedule's
        return r if r <= 5000 else 5000 + (r - 5000) / 2

    for q in ("p05", "p50", "p95"):
        r = hold[f"remaining_flight_cycles_{q}"]
        assert sched[f"remaining_flight_cycles_{q}"] == pytest.approx(
            mapped(r), abs=1.0
        ), q
    assert hold["remaining_flight_cycles_p95"] > 5000  # the step is seen
    # the headline: the same median clearance, its hold cycles mapped likewise
    assert sched["clearance_um"] == hold["clearance_um"]
    assert sched["remaining_flight_cycles"] == pytest.approx(
        mapped(hold["remaining_flight_cycles"]), abs=1.0
    )
    assert sched["remaining_flight_cycles_p50"] < oil["remaining_flight_cycles_p50"]
    # without the measurements: the oil-only schedule answer, unchanged
    again = client.get(
        path, params={"scenario": "schedule", "use_measurements": "false", **at}
    )
    assert again.json() == oil


def test_an_absurd_reading_is_flagged_and_an_out_of_range_one_kept_unused(client):
    _valve(client)
    oil = client.get("/valves/BV-0042/remaining-life").content
    # out of the model's range: stored, flagged, no posterior (the answer stands)
    r = client.post("/valves/BV-0042/measurements", json=_m("FAR", value=400.0))
    assert r.status_code == 201, r.text
    assert r.json()["in_model_range"] is False
    assert client.get("/valves/BV-0042/remaining-life").content == oil
    # 45 µm at 4000 cycles on a valve installed at 50 µm: within the model's
    # range, but no erosion path gives it
    r = client.post("/valves/BV-0042/measurements", json=_m("ODD", value=45.0))
    assert r.status_code == 201, r.text
    rl = _get(client, "/valves/BV-0042/remaining-life")
    assert rl["inconsistent_with_history"] is True
    assert rl["inconsistent_measurements"] == ["ODD"]
    assert rl["basis"]["measurements"] == 1
    assert rl["basis"]["measurements_out_of_model_range"] == ["FAR"]


def test_a_shop_visits_as_found_clearance_counts_as_a_teardown(client):
    _valve(client, aircraft_registration="B-6021")
    client.patch("/aircraft/B-6021", json={"flight_cycles": 4000})
    oil = _get(client, "/valves/BV-0042/clearance")
    r = client.post(
        "/valves/BV-0042/removals",
        json={"aircraft_flight_cycles": 4000, "removed_at": "2026-08-01T00:00:00Z"},
    )
    assert r.status_code == 201, r.text
    visit = {
        "visit_id": "SV-1",
        "performed_at": T,
        "work": "inspection",
        "clearance_found_um": 55.0,
    }
    assert client.post("/valves/BV-0042/shop-visits", json=visit).status_code == 201
    listed = _get(client, "/valves/BV-0042/measurements")["data"]
    assert [(m["measurement_id"], m["record"], m["source"]) for m in listed] == [
        ("SV-1 (as found)", "shop_visit", "inspection")
    ]
    cl = _get(client, "/valves/BV-0042/clearance")
    assert cl["basis"]["measurements"] == 1
    assert cl["clearance_p50_um"] == pytest.approx(55.0, abs=0.6)
    assert cl["clearance_p50_um"] > oil["clearance_p50_um"] + 1.5


KEYS = "shop1:shop:S-SHOP,planner:records:S-REC,lims:lab:S-LAB"


def _h(secret: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {secret}"}


def test_roles_shop_every_source_records_bite_only(make_client):
    client = make_client(api_keys=KEYS)
    assert (
        client.post(
            "/valves",
            json={"valve_id": "BV-R", "flight_cycles": 4000},
            headers=_h("S-REC"),
        ).status_code
        == 201
    )
    bite = _m(
        "BITE-1",
        "brake_pressure_mpa",
        20.9,
        source="bite",
        conditions={"current_ma": 60},
    )
    url = "/valves/BV-R/measurements"
    assert client.post(url, json=bite, headers=_h("S-REC")).status_code == 201
    err = assert_envelope(
        client.post(url, json=_m("BENCH-1", source="bench"), headers=_h("S-REC")), 403
    )
    assert "'shop'" in err["detail"]
    assert_envelope(client.post(url, json=_m("LAB-1"), headers=_h("S-LAB")), 403)
    assert_envelope(client.post(url, json=_m("NOKEY")), 401)
    assert client.post(url, json=_m("TD-1"), headers=_h("S-SHOP")).status_code == 201
    # records voids only what it posted; shop any
    assert_envelope(
        client.post(
            "/measurements/TD-1/void", json={"reason": "x"}, headers=_h("S-REC")
        ),
        403,
    )
    assert (
        client.post(
            "/measurements/BITE-1/void", json={"reason": "sensor"}, headers=_h("S-REC")
        ).status_code
        == 201
    )
    assert (
        client.post(
            "/measurements/TD-1/void", json={"reason": "x"}, headers=_h("S-SHOP")
        ).status_code
        == 201
    )


def test_the_posteriors_path_keeps_level_steps_and_cuts_at_the_count() -> None:
    """A step at 1500 (between samples at 1000 and 2000): level 6 held to it, 9
    from it; a hindsight answer at 2500 (a sample at 3000) ends at the path's level
    there."""
    from app.records.valve_history import History

    h = History(
        valve=None,
        cycles=[0, 1000, 2000, 3000],
        levels=[6.0, 6.0, 9.0, 7.0],
        ids=["a", "b", "c", "d"],
        install_cycles=0,
        initial_clearance_um=50.0,
        latest=3000,
        level_steps=[1500],
    )
    c, lv, ids = measurement_posterior._path_to(h, 2500)
    assert c == [0.0, 1000.0, 1499.5, 1500.0, 2000.0, 2500.0]
    assert lv == [6.0, 6.0, 6.0, 9.0, 9.0, 8.0]
    assert ids[2:4] == ["b (held to 1500)", "c (held back to 1500)"]
    assert ids[-1] == "d (level at 2500)"
    # the whole path, and no step past the last sample
    h.level_steps = [1500, 3500]
    assert measurement_posterior._path_to(h, 3000)[0] == [
        0.0,
        1000.0,
        1499.5,
        1500.0,
        2000.0,
        3000.0,
    ]


def test_a_teardown_past_the_threshold_fails_the_valve_where_it_crossed(client):
    _valve(client)
    oil = _get(client, "/valves/BV-0042/remaining-life")
    assert oil["failed"] is False
    th = oil["threshold_clearance_um"]
    r = client.post(
        "/valves/BV-0042/measurements", json=_m("TD-X", value=th + 1.0, sigma=0.2)
    )
    assert r.status_code == 201, r.text
    # in service without a failure report it works: its unit's threshold is
    # above the measured clearance, so it is not failed
    working = _get(client, "/valves/BV-0042/remaining-life")
    assert working["failed"] is False
    assert working["basis"]["conditioning"]["conditioning"] == "survival"
    assert working["basis"]["conditioning"]["probability_failed"] < 0.05
    # unconditioned: past the point threshold, failed
    plain = {"condition_on_survival": "false"}
    rl = _get(client, "/valves/BV-0042/remaining-life", **plain)
    cl = _get(client, "/valves/BV-0042/clearance", **plain)
    assert rl["clearance_um"] == cl["clearance_um"] > th
    assert rl["failed"] is True
    assert rl["remaining_flight_cycles"] == 0
    assert rl["health"] == 0.0 == cl["health"]
    # the unit threshold is uncertain: the type's acceptance-screened
    # distribution (a reading flagged inconsistent does not steer it), whose
    # quartiles bracket the clearance, so failed with a probability between them
    assert rl["inconsistent_measurements"] == ["TD-X"]
    q = _get(client, "/valve-types/nfpsv-paper/threshold")["distribution"]
    q = q["quantiles_um"]
    assert q["p25"] < rl["clearance_um"] < q["p75"]
    assert 0.25 < rl["basis"]["probability_failed"] < 0.75
    # crossed before the count of the answer, at the present (posterior) rate
    oil_rate = (th - oil["clearance_um"]) / oil["remaining_flight_cycles"]
    since = (rl["clearance_um"] - th) / (
        oil_rate * rl["basis"]["erosion_factor"]["p50"]
    )
    assert rl["predicted_failure_flight_cycles"] == pytest.approx(
        rl["as_of_flight_cycles"] - since, abs=1.5
    )
    assert (
        rl["basis"]["oil_only"]["remaining_flight_cycles"]
        == (oil["remaining_flight_cycles"])
    )


def test_one_answer_per_valve_across_endpoints(client):
    # after a teardown, every endpoint reads the posterior clearance (not the
    # oil history's), the same as the remaining life's
    _valve(client)
    client.patch("/valves/BV-0042", json={"flight_cycles": 5500})
    oil = _get(client, "/valves/BV-0042/remaining-life")
    r = client.post(
        "/valves/BV-0042/measurements",
        json=_m("TD-1", value=57.0, flight_cycles=5500),
    )
    assert r.status_code == 201, r.text
    rl = _get(client, "/valves/BV-0042/remaining-life")
    cl = _get(client, "/valves/BV-0042/clearance")
    sim = _get(client, "/valves/BV-0042/simulated-response", points=51)
    fr = _get(client, "/valves/BV-0042/frequency-response")
    assert rl["clearance_um"] > oil["clearance_um"] + 1.0  # the teardown moved it
    assert sim["clearance_um"] == pytest.approx(rl["clearance_um"], abs=1e-9)
    assert fr["clearance_um"] == pytest.approx(rl["clearance_um"], abs=1e-9)
    assert cl["clearance_um"] == pytest.approx(rl["clearance_um"], abs=1e-9)


def test_a_later_count_moves_the_failure_count_only_as_the_forecast_says(client):
    # no new record: under hold the predicted failure count stays where the
    # valve's own answer puts it; the remaining cycles shrink by the difference
    _valve(client)
    client.patch("/valves/BV-0042", json={"flight_cycles": 5500})
    r = client.post(
        "/valves/BV-0042/measurements",
        json=_m("TD-1", value=57.0, flight_cycles=5500),
    )
    assert r.status_code == 201, r.text
    now = _get(client, "/valves/BV-0042/remaining-life")
    for later in (5600, 6000, 7000):
        at = _get(client, "/valves/BV-0042/remaining-life", at_flight_cycles=later)
        assert at["predicted_failure_flight_cycles"] == pytest.approx(
            now["predicted_failure_flight_cycles"], abs=1
        ), later
        assert at["remaining_flight_cycles"] == pytest.approx(
            now["predicted_failure_flight_cycles"] - later, abs=1
        )
