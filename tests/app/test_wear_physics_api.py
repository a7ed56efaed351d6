"""Per-nozzle erosion, duty profiles and the frequency response through the HTTP
stack (SQLite and PostgreSQL), against the engine's own answers."""

from __future__ import annotations

import pytest

from engine import duty, frequency, parameters
from engine.threshold import cached_failure_threshold
from engine.units import MICROMETRE
from tests import accuracy
from tests.app.factories import assert_envelope, create_valve, sample

STEEL = parameters.get_preset("nfpsv-steel")
PAPER = parameters.get_preset("nfpsv-paper")


def _history(client, valve_id):
    batch = [
        sample(f"{valve_id}-1", 0, 6, valve_id=valve_id),
        sample(f"{valve_id}-2", 4000, 7, valve_id=valve_id),
        sample(f"{valve_id}-3", 8000, 8, valve_id=valve_id),
    ]
    r = client.post("/oil-samples/batch", json={"samples": batch})
    assert r.status_code == 201, r.text


def test_per_nozzle_clearance_gives_both_gaps(client):
    """clearance_um is the mean of clearance_by_nozzle_um; nozzle 1 leads."""
    create_valve(client, "BV-S1", valve_type="nfpsv-steel")
    create_valve(client, "BV-P1", valve_type="nfpsv-paper")
    for v in ("BV-S1", "BV-P1"):
        _history(client, v)
    c = client.get("/valves/BV-S1/clearance")
    assert c.status_code == 200, c.text
    cl = c.json()
    g1, g2 = cl["clearance_by_nozzle_um"]
    assert 0.5 * (g1 + g2) == pytest.approx(cl["clearance_um"], rel=1e-12)
    k1, k2 = duty.nozzle_depth_per_cycle(STEEL)
    # each gap's growth is in the ratio of its face's depth per cycle: the
    # service's from the shipped duty table, k1/k2 computed here, each within
    # the integrator's accuracy (tests/accuracy.py)
    assert (g1 - 50.0) / (g2 - 50.0) == pytest.approx(
        k1 / k2, rel=2 * accuracy.DEPTH_REL
    )
    assert g1 > cl["clearance_um"] > g2 > 50.0
    rl = client.get("/valves/BV-S1/remaining-life").json()
    assert rl["clearance_by_nozzle_um"] == pytest.approx([g1, g2], rel=1e-12)
    th = cached_failure_threshold(STEEL)  # the shipped one searched again
    assert rl["threshold_clearance_um"] == pytest.approx(
        th.clearance / MICROMETRE, abs=accuracy.SEARCH_UM
    )
    paper = client.get("/valves/BV-P1/clearance").json()
    assert paper["clearance_by_nozzle_um"] is None
    assert (
        client.get("/valves/BV-P1/remaining-life").json()["clearance_by_nozzle_um"]
        is None
    )


def test_per_nozzle_threshold_in_the_two_gap_plane(client):
    r = client.get("/valve-types/nfpsv-steel/threshold")
    assert r.status_code == 200, r.text
    body = r.json()
    g1, g2 = body["threshold_clearance_by_nozzle_um"]
    assert 0.5 * (g1 + g2) == pytest.approx(body["threshold_clearance_um"], rel=1e-9)
    assert g1 > g2
    paper = client.get("/valve-types/nfpsv-paper/threshold").json()
    assert paper["threshold_clearance_by_nozzle_um"] is None
    assert paper["threshold_clearance_um"] == pytest.approx(61.015625)


def test_duty_settings_are_not_overridable(client):
    r = client.post(
        "/valve-types",
        json={
            "type_id": "my-steel",
            "base_type": "nfpsv-steel",
            "parameter_overrides_si": {"wear.duty_times": 10.0},
        },
    )
    body = assert_envelope(r, 422)
    assert "duty" in body["detail"]


def test_frequency_response_now_and_new(client):
    """Bandwidth now vs new from the type's table; new equals the engine's."""
    create_valve(client, "BV-F1", valve_type="nfpsv-steel")
    r = client.get("/valves/BV-F1/frequency-response")
    assert r.status_code == 200, r.text
    fresh = r.json()
    table = frequency.frequency_table(STEEL)
    at_new = table.at(50.0 * MICROMETRE)
    assert fresh["bandwidth_new_hz"] == pytest.approx(at_new["bandwidth"], rel=1e-12)
    # no samples: the valve is as new
    assert fresh["bandwidth_hz"] == pytest.approx(fresh["bandwidth_new_hz"])
    assert fresh["now"]["gain_db"] == pytest.approx(fresh["new"]["gain_db"])
    assert fresh["frequencies_hz"] == list(frequency.DEFAULT_FREQUENCIES)
    assert fresh["bias_ma"] == pytest.approx(30.0)
    assert fresh["amplitude_ma"] == pytest.approx(6.0)
    assert fresh["new"]["gain_db"][0] == pytest.approx(0.0, abs=1e-12)
    _history(client, "BV-F1")
    worn = client.get("/valves/BV-F1/frequency-response").json()
    clearance = client.get("/valves/BV-F1/clearance").json()
    assert worn["clearance_um"] == pytest.approx(clearance["clearance_um"])
    assert worn["clearance_by_nozzle_um"] == pytest.approx(
        clearance["clearance_by_nozzle_um"]
    )
    expected = table.at(clearance["clearance_um"] * MICROMETRE)["bandwidth"]
    assert worn["bandwidth_hz"] == pytest.approx(expected, rel=1e-12)
    # wear lowers the gain against the new valve's (with the spool feedback
    # spring the -3 dB frequency, normalised to the valve's own 1 Hz gain, rises
    # slightly: the low-frequency gain falls most; docs/model.md)
    assert worn["now"]["gain_db"][0] < -0.1
    assert worn["bandwidth_hz"] > worn["bandwidth_new_hz"]
    assert worn["bandwidth_new_hz"] == pytest.approx(fresh["bandwidth_new_hz"])


def test_frequency_response_unknown_valve_is_404(client):
    assert_envelope(client.get("/valves/NOPE/frequency-response"), 404)


def test_frequency_table_is_persisted_with_the_type(make_client):
    """A second service on the same database reads the table, not recomputes."""
    first = make_client()
    create_valve(first, "BV-F2", valve_type="nfpsv-paper")
    a = first.get("/valves/BV-F2/frequency-response")
    assert a.status_code == 200, a.text
    from sqlalchemy import create_engine, text

    url = str(first.app.state.service.db.engine.url.render_as_string(False))
    engine = create_engine(url)
    with engine.connect() as conn:
        derived = conn.execute(
            text("SELECT derived FROM valve_types WHERE type_id = 'nfpsv-paper'")
        ).scalar_one()
    engine.dispose()
    if isinstance(derived, str):
        import json

        derived = json.loads(derived)
    stored = frequency.FrequencyTable.from_dict(derived["frequency_table"])
    assert stored == frequency.frequency_table(PAPER)
    second = make_client()
    b = second.get("/valves/BV-F2/frequency-response")
    assert b.json() == a.json()


def test_frequency_and_clearance_pictures(client):
    create_valve(client, "BV-F3", valve_type="nfpsv-steel")
    r = client.get("/valves/BV-F3/plots/frequency-response")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("image/svg+xml")
    assert b"No oil samples yet" in r.content or b"new, 50.00" in r.content
    _history(client, "BV-F3")
    r = client.get("/valves/BV-F3/plots/frequency-response")
    assert b"bandwidth" in r.content
    assert b"now," in r.content
    png = client.get("/valves/BV-F3/plots/frequency-response", params={"format": "png"})
    assert png.content.startswith(b"\x89PNG")
    clearance = client.get("/valves/BV-F3/plots/clearance")
    assert clearance.status_code == 200
    assert b"gap of nozzle 1" in clearance.content
    assert b"nozzle 2 gap" in clearance.content


def test_simulated_response_of_a_per_nozzle_valve_uses_both_gaps(client):
    create_valve(client, "BV-S2", valve_type="nfpsv-steel")
    _history(client, "BV-S2")
    cl = client.get("/valves/BV-S2/clearance").json()
    sim = client.get("/valves/BV-S2/simulated-response", params={"points": 101})
    assert sim.status_code == 200, sim.text
    body = sim.json()
    assert body["clearance_by_nozzle_um"] == pytest.approx(cl["clearance_by_nozzle_um"])
    assert body["clearance_um"] == pytest.approx(cl["clearance_um"])
    # the same mean clearance simulated symmetrically settles elsewhere
    sym = client.post(
        "/simulations/step-response",
        json={
            "valve_type": "nfpsv-steel",
            "clearance_um": cl["clearance_um"],
            "points": 101,
        },
    ).json()
    assert sym["clearance_by_nozzle_um"] is None
    assert body["metrics"]["flapper_steady_um"] != pytest.approx(
        sym["metrics"]["flapper_steady_um"], rel=1e-3
    )


def test_frequency_response_of_a_valve_worn_past_the_table_is_422(client):
    create_valve(client, "BV-W1")
    batch = [
        sample("W-1", 0, 12, valve_id="BV-W1"),
        sample("W-2", 3000, 12, valve_id="BV-W1"),
    ]
    assert client.post("/oil-samples/batch", json={"samples": batch}).status_code == 201
    assert client.get("/valves/BV-W1/clearance").json()["clearance_um"] > 80.0
    body = assert_envelope(client.get("/valves/BV-W1/frequency-response"), 422)
    assert "worn far past its failure threshold" in body["detail"]
    picture = client.get("/valves/BV-W1/plots/frequency-response")
    assert picture.status_code == 200
    assert b"worn far past" in picture.content
    assert b"new, 50.00" in picture.content
    page = client.get("/ui/valves/BV-W1")
    assert page.status_code == 200
    assert "worn far past its failure threshold" in page.text
