"""Steps from a held current and the frequency response at a stated amplitude,
through the HTTP stack, against the engine's own answers."""

from __future__ import annotations

import numpy as np
import pytest

from engine import commands, dynamics, frequency, parameters
from engine.units import MEGAPASCAL, MICROMETRE, MILLIAMPERE
from tests.app.factories import assert_envelope, create_valve

STEEL = parameters.get_preset("nfpsv-steel")


def _post(client, **body):
    return client.post("/simulations/step-response", json=body)


def test_step_from_a_held_current_starts_settled_and_matches_the_engine(client):
    r = _post(
        client,
        valve_type="nfpsv-steel",
        initial_current_ma=25.0,
        current_ma=35.0,
        pulse_width_s=0.2,
        duration_s=0.4,
        points=401,
    )
    assert r.status_code == 200, r.text
    body = r.json()
    held = dynamics.held_state(STEEL, 25.0 * MILLIAMPERE)
    assert body["brake_pressure_mpa"][0] == pytest.approx(
        held[6] / MEGAPASCAL, abs=1e-6
    )
    assert body["current_ma"][0] == pytest.approx(35.0)  # right-continuous edge
    assert body["current_ma"][-1] == pytest.approx(25.0)  # back to the held current
    cmd = commands.CurrentCommand((0.0, 0.0, 0.2, 0.2), (0.025, 0.035, 0.035, 0.025))
    res = dynamics.simulate(STEEL, cmd, 0.4, points=401, initial_state=held)
    assert np.allclose(
        body["brake_pressure_mpa"], res.brake_pressure / MEGAPASCAL, atol=1e-6
    )
    m = body["metrics"]
    pb = res.brake_pressure
    final = float(np.interp(0.2, res.t, pb))
    assert m["final_pressure_mpa"] == pytest.approx(final / MEGAPASCAL, abs=1e-9)
    # the brake-valve target of the plausible preset: <= 10 % overshoot
    assert 0.0 <= m["overshoot_pct"] <= 10.0
    # the pressure change of a 10 mA step is about 3.6 MPa
    assert 3.0 < final / MEGAPASCAL - held[6] / MEGAPASCAL < 4.5


def test_down_step_is_measured_on_its_mirror(client):
    r = _post(
        client,
        valve_type="nfpsv-steel",
        initial_current_ma=35.0,
        current_ma=25.0,
        points=401,
    )
    assert r.status_code == 200, r.text
    body = r.json()
    m = body["metrics"]
    p = np.array(body["brake_pressure_mpa"])
    t = np.array(body["t_s"])
    start, final = p[0], float(np.interp(0.2, t, p))
    assert final < start - 3.0
    assert m["final_pressure_mpa"] == pytest.approx(final, abs=1e-5)
    # undershoot below the final pressure, as a fraction of the drop
    under = (final - p[t <= 0.2].min()) / (start - final) * 100.0
    assert m["overshoot_pct"] == pytest.approx(max(under, 0.0), abs=0.5)
    assert m["overshoot_pct"] <= 10.0
    assert m["rise_time_ms"] > 0.0
    assert m["steady_state_error_pct"] == pytest.approx(
        (21.0 - final) / 21.0 * 100.0, abs=1e-3
    )


def test_initial_current_is_checked(client):
    bad = _post(client, initial_current_ma=-5.0, points=11)
    body = assert_envelope(bad, 422)
    assert "initial_current_ma" in str(body["fields"][0]["loc"])
    # zero is the rest state: the old answer
    a = _post(client, points=101).json()
    b = _post(client, points=101, initial_current_ma=0.0).json()
    assert a == b


@pytest.mark.slow
def test_frequency_response_at_a_stated_amplitude(client):
    create_valve(client, "BV-A1", valve_type="nfpsv-steel")
    default = client.get("/valves/BV-A1/frequency-response")
    assert default.status_code == 200, default.text
    six = client.get("/valves/BV-A1/frequency-response", params={"amplitude_ma": 6})
    assert six.json() == default.json()
    three = client.get("/valves/BV-A1/frequency-response", params={"amplitude_ma": 3})
    assert three.status_code == 200, three.text
    body = three.json()
    assert body["amplitude_ma"] == 3.0
    table = frequency.frequency_table(STEEL, 3.0 * MILLIAMPERE)
    at = table.at(50.0 * MICROMETRE)
    assert body["bandwidth_new_hz"] == pytest.approx(at["bandwidth"], rel=1e-12)
    rows = body["by_amplitude"]
    assert [row["amplitude_ma"] for row in rows] == [1.5, 3.0, 6.0, 12.0]
    assert rows[1]["bandwidth_new_hz"] == body["bandwidth_new_hz"]
    assert rows[2]["bandwidth_new_hz"] == default.json()["bandwidth_new_hz"]
    assert rows[2]["phase_90_new_hz"] == default.json()["phase_90_new_hz"]
    for amplitude in (5.0, 0.0, 24.0):
        bad = client.get(
            "/valves/BV-A1/frequency-response", params={"amplitude_ma": amplitude}
        )
        err = assert_envelope(bad, 422)
        assert err["fields"][0]["loc"] == ["amplitude_ma"]
        assert "1.5, 3, 6, 12 mA" in err["detail"]
