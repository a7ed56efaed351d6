"""Clearance, remaining life, fleet, simulations and the paper's calculators,
through the HTTP stack, against the engine's own answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine import life as engine_life
from engine import parameters
from engine import uncertainty as engine_uncertainty
from engine.units import MICROMETRE
from tests.app.factories import assert_envelope, create_valve, sample

PAPER = parameters.get_preset("nfpsv-paper")


def _post_batch(client, samples):
    r = client.post("/oil-samples/batch", json={"samples": samples})
    assert r.status_code == 201, r.text
    return r.json()


def test_whole_workflow(client):
    """Create a valve, post a lab batch, read clearance and remaining life, docs."""
    create_valve(client, "BV-7", aircraft_registration="B-6543")
    batch = [
        sample("LAB-1", 0, 6, valve_id="BV-7"),
        sample("LAB-2", 2000, 7, valve_id="BV-7"),
        sample("LAB-3", 4000, 8, valve_id="BV-7"),
    ]
    assert _post_batch(client, batch) == {"created": 3, "unchanged": 0}
    assert client.patch("/valves/BV-7", json={"flight_cycles": 5000}).status_code == 200
    c = client.get("/valves/BV-7/clearance")
    assert c.status_code == 200, c.text
    cl = c.json()
    assert cl["as_of_flight_cycles"] == 5000
    assert cl["clearance_um"] == pytest.approx(
        cl["initial_clearance_um"] + cl["erosion_um"]
    )
    assert sum(row["erosion_um"] for row in cl["ledger"]) == pytest.approx(
        cl["erosion_um"]
    )
    assert [row["to_flight_cycles"] for row in cl["ledger"]][-1] == 5000
    assert cl["clearance_p05_um"] <= cl["clearance_p50_um"] <= cl["clearance_p95_um"]
    r = client.get("/valves/BV-7/remaining-life")
    assert r.status_code == 200, r.text
    rl = r.json()
    assert rl["clearance_um"] == pytest.approx(cl["clearance_um"])
    assert rl["remaining_flight_cycles"] > 0
    assert rl["predicted_failure_flight_cycles"] == 5000 + rl["remaining_flight_cycles"]
    assert (
        rl["remaining_flight_cycles_p05"]
        <= rl["remaining_flight_cycles_p50"]
        <= rl["remaining_flight_cycles_p95"]
    )
    conditioning = rl["basis"].pop("conditioning")
    assert rl["basis"] == {
        "samples": 3,
        "last_sample_flight_cycles": 4000,
        "last_level": 8.0,
    }
    # in service, no failure report: known to work at its counter, 5000
    assert conditioning["conditioning"] == "survival"
    assert conditioning["survived_to_flight_cycles"] == 5000
    assert conditioning["failure_report_flight_cycles"] is None
    assert conditioning["probability_failed"] == 0.0
    assert 0.0 < conditioning["probability_failed_unconditioned"] < 0.1
    assert rl["model"]["valve_type"] == "nfpsv-paper"
    assert rl["failed"] is False
    schedule = client.get(
        "/valves/BV-7/remaining-life", params={"scenario": "schedule"}
    )
    assert schedule.json()["remaining_flight_cycles"] <= rl["remaining_flight_cycles"]
    sim = client.get("/valves/BV-7/simulated-response", params={"points": 101})
    assert sim.status_code == 200, sim.text
    assert sim.json()["clearance_um"] == pytest.approx(cl["clearance_um"])
    assert len(sim.json()["t_s"]) == 101
    assert client.get("/docs").status_code == 200
    spec = client.get("/openapi.json").json()
    assert "/valves/{valve_id}/remaining-life" in spec["paths"]
    assert "OilSampleBatch" in spec["components"]["schemas"]


def test_worsening_history_equals_engine(client):
    from app.records.type_registry import DISTRIBUTION, parameter_key, shipped_tables
    from engine.threshold_distribution import ThresholdDistribution

    create_valve(client, "BV-W", flight_cycles_at_install=100)
    history = [(100, 5), (1500, 6), (3200, 7), (4100, 7), (6000, 9)]
    _post_batch(
        client,
        [sample(f"W-{i}", c, lv, valve_id="BV-W") for i, (c, lv) in enumerate(history)],
    )
    client.patch("/valves/BV-W", json={"flight_cycles": 6500})
    got = client.get("/valves/BV-W/remaining-life").json()
    engine_inputs = {
        "install_cycles": 100,
        "initial_clearance": 50 * MICROMETRE,
        "as_of_cycles": 6500,
        # the service reads the type's threshold and draws its threshold
        # distribution from the shipped tables (tests/app/test_preset_tables.py
        # checks both against the engine's, within the searches' accuracy)
        "threshold": shipped_tables()[parameter_key(PAPER)]["threshold"][
            "threshold_clearance_um"
        ]
        * MICROMETRE,
        "depth_per_cycle": engine_life.valve_depth_per_cycle(PAPER),
        "threshold_distribution": ThresholdDistribution.from_dict(
            shipped_tables()[parameter_key(PAPER)][DISTRIBUTION]
        ),
    }
    args = ([c for c, _ in history], [float(lv) for _, lv in history])
    # in service without a failure report: conditioned on working at 6500
    expected = engine_uncertainty.remaining_life_distribution(
        PAPER, *args, **engine_inputs, survived_to_cycles=6500
    )
    plain = engine_uncertainty.remaining_life_distribution(
        PAPER, *args, **engine_inputs
    )
    unconditioned = client.get(
        "/valves/BV-W/remaining-life", params={"condition_on_survival": "false"}
    ).json()
    assert unconditioned["remaining_flight_cycles_p05"] == math.floor(
        plain.remaining_p05
    )
    assert unconditioned["remaining_flight_cycles_p50"] == math.floor(
        plain.remaining_p50
    )
    assert unconditioned["basis"]["conditioning"]["conditioning"] == "none"
    assert got["basis"]["conditioning"]["probability_failed_unconditioned"] == (
        pytest.approx(plain.probability_failed)
    )
    assert (
        got["remaining_flight_cycles_p50"]
        > unconditioned["remaining_flight_cycles_p50"]
    )
    det = expected.deterministic
    assert got["remaining_flight_cycles"] == det.remaining_flight_cycles
    assert got["clearance_um"] == pytest.approx(det.clearance / MICROMETRE, rel=1e-12)
    assert got["threshold_clearance_um"] == pytest.approx(det.threshold / MICROMETRE)
    assert got["remaining_flight_cycles_p50"] == math.floor(expected.remaining_p50)
    assert got["remaining_flight_cycles_p05"] == math.floor(expected.remaining_p05)
    # Out-of-order lab results give the same answer.
    # (on an aircraft of its own: on BV-W's, 6400 more cycles at once would be a
    # utilisation no aircraft flies, a 409)
    create_valve(
        client, "BV-X", flight_cycles_at_install=100, aircraft_registration="B-4321"
    )
    for i, (c, lv) in reversed(list(enumerate(history))):
        r = client.post("/valves/BV-X/oil-samples", json=sample(f"X-{i}", c, lv))
        assert r.status_code == 201, r.text
    r = client.patch("/valves/BV-X", json={"flight_cycles": 6500})
    assert r.status_code == 200, r.text
    again = client.get("/valves/BV-X/remaining-life").json()
    assert again["remaining_flight_cycles"] == got["remaining_flight_cycles"]
    assert again["clearance_um"] == pytest.approx(got["clearance_um"], rel=1e-12)


def test_model_md_worked_example(client):
    """model.md sec 7: threshold fixed at 61 um; hold 5768, schedule 4884."""
    r = client.post(
        "/valve-types",
        json={
            "type_id": "paper-61",
            "base_type": "nfpsv-paper",
            "parameter_overrides_si": {"wear.failure_threshold": 61e-6},
        },
    )
    assert r.status_code == 202, r.text
    assert r.json()["status"] == "ready"  # a fixed threshold: no tables to compute
    create_valve(client, "BV-E", valve_type="paper-61")
    _post_batch(
        client,
        [sample("E-0", 0, 6, valve_id="BV-E"), sample("E-1", 4000, 8, valve_id="BV-E")],
    )
    client.patch("/valves/BV-E", json={"flight_cycles": 5000})
    hold = client.get("/valves/BV-E/remaining-life").json()
    assert hold["clearance_um"] == pytest.approx(53.8965, abs=5e-4)
    assert hold["threshold_clearance_um"] == pytest.approx(61.0)
    assert hold["remaining_flight_cycles"] == 5768
    sched = client.get("/valves/BV-E/remaining-life?scenario=schedule").json()
    assert sched["remaining_flight_cycles"] == 4884
    ledger = client.get("/valves/BV-E/clearance").json()["ledger"]
    assert ledger[0]["erosion_um"] == pytest.approx(2.66500, abs=1e-5)
    assert ledger[1]["erosion_um"] == pytest.approx(1.23149, abs=1e-5)
    th = client.get("/valve-types/paper-61/threshold").json()
    assert th["governing_criterion"] == "fixed"


def test_table4_service_life(client):
    r = client.post("/service-life", json={})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["service_life_flight_cycles"] == 15091
    distances = [lv["erosion_um"] for lv in body["levels"]]
    np.testing.assert_allclose(distances, [1.5394, 3.0787, 6.1575, 0.2244], atol=5e-4)
    assert [lv["level"] for lv in body["levels"]] == [6, 7, 8, 9]
    expected = engine_life.service_life(PAPER)
    assert [lv["single_level_life_flight_cycles"] for lv in body["levels"]] == [
        math.floor(row.single_level_life) for row in expected.rows
    ]
    assert body["levels"][0]["single_level_life_flight_cycles"] == pytest.approx(
        35729, abs=1
    )
    assert client.post("/service-life").json()["service_life_flight_cycles"] == 15091
    model = client.post("/service-life", json={"erosion_allowance_um": "model"})
    assert model.status_code == 200, model.text
    assert model.json()["erosion_allowance_um"] > 0
    assert_envelope(client.post("/service-life", json={"start_level": 6.5}), 422)
    assert_envelope(
        client.post("/service-life", json={"flights_per_maintenance": True}), 422
    )
    assert_envelope(client.post("/service-life", json={"valve_type": "nope"}), 404)


def test_no_samples_is_409(client):
    create_valve(client, "BV-0")
    for path in ("/valves/BV-0/remaining-life", "/valves/BV-0/clearance"):
        body = assert_envelope(client.get(path), 409, "NoSamples")
        assert "sample" in body["detail"]
    assert_envelope(client.get("/valves/none/remaining-life"), 404, "ValveNotFound")
    sim = client.get("/valves/BV-0/simulated-response", params={"points": 51})
    assert sim.status_code == 200
    assert sim.json()["clearance_um"] == pytest.approx(50.0)


def test_remaining_life_never_increases_as_cycles_pass(client):
    create_valve(client, "BV-1")
    _post_batch(client, [sample("A", 0, 7, valve_id="BV-1")])
    last = math.inf
    for counter in (0, 1000, 3000, 6000):
        client.patch("/valves/BV-1", json={"flight_cycles": counter})
        now = client.get("/valves/BV-1/remaining-life").json()[
            "remaining_flight_cycles"
        ]
        assert now <= last
        last = now
    at = client.get("/valves/BV-1/remaining-life", params={"at_flight_cycles": 1000})
    assert at.json()["as_of_flight_cycles"] == 1000
    assert_envelope(
        client.get("/valves/BV-1/remaining-life", params={"at_flight_cycles": -1}), 422
    )
    assert_envelope(
        client.get("/valves/BV-1/remaining-life", params={"scenario": "hope"}), 422
    )


def test_failed_valve_has_zero_remaining(client):
    create_valve(client, "BV-F")
    _post_batch(
        client,
        [
            sample("F-0", 0, 12, valve_id="BV-F"),
            sample("F-1", 5000, 12, valve_id="BV-F"),
        ],
    )
    # unconditioned: the clearance is past the point threshold
    rl = client.get(
        "/valves/BV-F/remaining-life", params={"condition_on_survival": "false"}
    ).json()
    assert rl["failed"] is True
    assert rl["remaining_flight_cycles"] == 0
    assert rl["health"] == 0.0
    # in service without a failure report it works: its threshold is higher
    working = client.get("/valves/BV-F/remaining-life").json()
    assert working["failed"] is False
    assert working["basis"]["conditioning"]["conditioning"] == "survival"
    # a removal for a confirmed failure is the failure report
    r = client.post(
        "/valves/BV-F/removals",
        json={
            "aircraft_flight_cycles": 5000,
            "removed_at": "2026-08-01T10:00:00Z",
            "reason": "brake pressure error",
            "confirmed_failure": True,
        },
    )
    assert r.status_code in (200, 201), r.text
    reported = client.get("/valves/BV-F/remaining-life").json()
    assert reported["failed"] is True
    assert reported["remaining_flight_cycles"] == 0
    assert reported["basis"]["conditioning"]["conditioning"] == "failure_report"
    assert reported["basis"]["conditioning"]["failure_report_flight_cycles"] == 5000


def test_fleet_ranking(client):
    for vid, level in (("A", 6), ("B", 9), ("C", 7)):
        create_valve(client, vid)
        _post_batch(client, [sample(f"{vid}-0", 0, level, valve_id=vid)])
    create_valve(client, "D")
    r = client.get("/fleet/remaining-life")
    assert r.status_code == 200, r.text
    body = r.json()
    assert [e["valve_id"] for e in body["data"]] == ["B", "C", "A"]
    assert body["valves_without_samples"] == 1
    for e in body["data"]:
        single = client.get(f"/valves/{e['valve_id']}/remaining-life").json()
        assert single["remaining_flight_cycles"] == e["remaining_flight_cycles"]
    below = client.get(
        "/fleet/remaining-life",
        params={"below_flight_cycles": body["data"][1]["remaining_flight_cycles"]},
    )
    assert [e["valve_id"] for e in below.json()["data"]] == ["B"]
    assert client.get("/fleet/remaining-life", params={"limit": 1}).json()["count"] == 1


def test_simulations(client):
    r = client.post("/simulations/step-response", json={"points": 201})
    assert r.status_code == 200, r.text
    body = r.json()
    assert len(body["brake_pressure_mpa"]) == 201
    assert body["metrics"]["final_pressure_mpa"] == pytest.approx(21.0, abs=2.5)
    pc = client.post("/simulations/pressure-current", json={"points": 61})
    assert pc.status_code == 200, pc.text
    assert len(pc.json()["brake_pressure_rising_mpa"]) == 61
    assert pc.json()["dead_zone_ma"] > 0
    too_big = client.post("/simulations/step-response", json={"clearance_um": 500})
    body = assert_envelope(too_big, 422)
    assert body["fields"][0]["loc"] == ["clearance_um"]
    assert "µm" in body["detail"]
    assert_envelope(
        client.post("/simulations/step-response", json={"points": 2.5}), 422
    )
    zero = client.post(
        "/simulations/step-response", json={"current_ma": 0, "points": 11}
    )
    assert zero.status_code == 200
    assert zero.json()["metrics"]["rise_time_ms"] is None


def test_erosion_rate(client):
    r = client.post("/erosion-rate", json={"distance_um": 50})
    assert r.status_code == 200, r.text
    assert r.json()["erosion_rate_kg_m2_s"] == pytest.approx(1.35e-9, rel=1e-3)
    r7 = client.post("/erosion-rate", json={"distance_um": 50, "level": 7})
    assert r7.json()["erosion_rate_kg_m2_s"] == pytest.approx(2.7e-9, rel=1e-3)
    assert_envelope(client.post("/erosion-rate", json={"distance_um": -1}), 422)
    assert_envelope(client.post("/erosion-rate", json={}), 422)


def test_custom_type_and_persisted_threshold(make_client, monkeypatch):
    client = make_client(
        type_calibration_draws=4, type_unit_draws=2, type_measurement_units=2
    )
    body = {
        "type_id": "tight-overlap",
        "base_type": "nfpsv-paper",
        "description": "smaller spool overlap",
        "parameter_overrides_si": {"spool.overlap": 3.0e-5},
    }
    r = client.post("/valve-types", json=body)
    assert r.status_code == 202, r.text
    assert r.json()["status"] == "computing"
    assert r.json()["parameters_si"]["spool.overlap"] == 3.0e-5
    client.app.state.service.types.wait("tight-overlap", timeout=120)
    ready = client.get("/valve-types/tight-overlap").json()
    assert ready["status"] == "ready", ready
    assert client.post("/valve-types", json=body).status_code == 200
    other = {**body, "parameter_overrides_si": {"spool.overlap": 3.1e-5}}
    assert_envelope(client.post("/valve-types", json=other), 409)
    bad = {**body, "type_id": "bad", "parameter_overrides_si": {"spool.nope": 1.0}}
    err = assert_envelope(client.post("/valve-types", json=bad), 422)
    assert err["fields"][0]["loc"] == ["parameter_overrides_si", "spool.nope"]
    neg = {**body, "type_id": "neg", "parameter_overrides_si": {"spool.mass": -1.0}}
    assert_envelope(client.post("/valve-types", json=neg), 422)
    first = client.get("/valve-types/tight-overlap/threshold")
    assert first.status_code == 200, first.text
    assert first.json()["threshold_clearance_um"] > 50
    assert (
        client.get("/valve-types/tight-overlap").json()["threshold_clearance_um"]
        == (first.json()["threshold_clearance_um"])
    )
    # Another replica on the same database reads the stored value: no recompute.
    from app.prognosis import thresholds

    def no_compute(_vt):
        raise AssertionError("threshold recomputed")

    monkeypatch.setattr(thresholds, "_compute_threshold", no_compute)
    replica = make_client()
    again = replica.get("/valve-types/tight-overlap/threshold")
    assert again.status_code == 200, again.text
    assert again.json() == first.json()
    assert_envelope(
        replica.get("/valve-types/nope/threshold"), 404, "ValveTypeNotFound"
    )


def test_unusable_custom_type_is_rejected_at_creation(client):
    body = {"type_id": "broken", "parameter_overrides_si": {"spool.overlap": 1e300}}
    err = assert_envelope(client.post("/valve-types", json=body), 422)
    assert err["fields"][0]["loc"] == ["parameter_overrides_si", "spool.overlap"]
    assert "0 <= value <= 0.0005" in err["fields"][0]["msg"]
    assert_envelope(client.get("/valve-types/broken"), 404)


@pytest.mark.parametrize(
    ("key", "value", "allowed"),
    [
        ("torque_motor.flow_force_sign", 5.0, "exactly -1 or 1"),
        ("wear.eroded_density", 1e-3, "500 <= value <= 25000"),
        ("supply.return_pressure", 25e6, "return pressure below supply pressure"),
    ],
)
def test_out_of_range_override_is_a_422_naming_field_and_range(
    client, key, value, allowed
):
    body = {"type_id": "odd", "parameter_overrides_si": {key: value}}
    err = assert_envelope(client.post("/valve-types", json=body), 422)
    assert err["fields"][0]["loc"] == ["parameter_overrides_si", key]
    assert allowed in err["fields"][0]["msg"]
    assert key in err["detail"]
    assert_envelope(client.get("/valve-types/odd"), 404)


def test_type_that_fails_when_new_is_refused_with_the_reason(client):
    # K_t = 0.3 N m/A: the steady-state error exceeds 20 % on a new valve
    body = {
        "type_id": "weak",
        "parameter_overrides_si": {"torque_motor.torque_constant": 0.3},
    }
    err = assert_envelope(client.post("/valve-types", json=body), 422)
    assert err["fields"][0]["loc"] == ["parameter_overrides_si"]
    msg = err["fields"][0]["msg"]
    assert "threshold 50.00 um is not above the initial clearance 50.00 um" in msg
    assert "steady_state_error" in msg
    assert_envelope(client.get("/valve-types/weak"), 404)


def test_flow_gain_override_takes_effect(make_client):
    client = make_client(
        type_calibration_draws=4, type_unit_draws=2, type_measurement_units=2
    )
    body = {"type_id": "gain", "parameter_overrides_si": {"pilot.flow_gain": 0.085}}
    r = client.post("/valve-types", json=body)
    assert r.status_code == 202, r.text
    got = r.json()["parameters_si"]
    want = parameters.with_overrides(PAPER, {"pilot.flow_gain": 0.085})
    assert got["pilot.fixed_orifice_conductance"] == pytest.approx(
        want.pilot.fixed_orifice_conductance, rel=1e-12
    )
    assert got["pilot.fixed_orifice_conductance"] != pytest.approx(
        PAPER.pilot.fixed_orifice_conductance, rel=1e-3
    )


def test_fleet_leaves_out_a_type_the_model_cannot_evaluate(client, monkeypatch):
    from app.core.errors import UnprocessableInput
    from app.prognosis import wear

    create_valve(client, "OK")
    _post_batch(client, [sample("OK-0", 0, 6, valve_id="OK")])
    real = wear.threshold_m

    def failing(state, type_id, vt):
        if type_id == "nfpsv-steel":
            raise UnprocessableInput("cannot compute")
        return real(state, type_id, vt)

    monkeypatch.setattr(wear, "threshold_m", failing)
    create_valve(client, "STEEL", valve_type="nfpsv-steel")
    _post_batch(client, [sample("ST-0", 0, 6, valve_id="STEEL")])
    body = client.get("/fleet/remaining-life").json()
    assert [e["valve_id"] for e in body["data"]] == ["OK"]
    assert body["types_not_evaluated"] == [
        {"valve_type": "nfpsv-steel", "valves": 1, "detail": "cannot compute"}
    ]


def test_stored_type_outside_the_physical_ranges_is_a_422(make_client, db_url):
    # a custom type stored before model 0.2.0 checked ranges is refused, not a 500
    from sqlalchemy import create_engine
    from sqlalchemy.orm import Session

    from app.models import ValveType as Row
    from app.models.base import utcnow

    client = make_client()
    assert client.get("/valve-types").status_code == 200
    engine = create_engine(db_url)
    with Session(engine) as session, session.begin():
        session.add(
            Row(
                type_id="old-odd",
                base_type="nfpsv-paper",
                description="stored by model 0.1",
                is_preset=False,
                parameter_overrides_si={"torque_motor.flow_force_sign": 5.0},
                created_at=utcnow(),
            )
        )
    engine.dispose()
    err = assert_envelope(client.get("/valve-types/old-odd"), 422)
    assert "torque_motor.flow_force_sign" in err["detail"]
    assert "exactly -1 or 1" in err["detail"]
    assert err["fields"][0]["loc"] == ["type_id"]
