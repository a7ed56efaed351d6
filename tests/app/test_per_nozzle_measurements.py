"""A per-nozzle type's measurement models are on its two-gap wear path (the
service's gaps): ``nfpsv-steel``'s predicted brake pressure at 60 mA for a valve is
the direct simulation at that valve's two gaps (those its clearance answer
reports), not at equal gaps. Through real HTTP on SQLite and PostgreSQL."""

from __future__ import annotations

from typing import Any

import pytest

from app.prognosis import measurement_table, wear
from engine.measurements import measure_unit
from engine.parameters import STEEL_VALVE
from engine.units import MICROMETRE

P60 = {"kind": "brake_pressure_mpa", "current_ma": 60.0}


def _p60(clearance: Any) -> float:
    return measure_unit(STEEL_VALVE, clearance, **P60)  # type: ignore[arg-type]


def test_a_steel_valve_s_predicted_pressure_is_its_two_gap_simulation(
    client: Any,
) -> None:
    r = client.post(
        "/valves",
        json={
            "valve_id": "S-1",
            "valve_type": "nfpsv-steel",
            "initial_clearance_um": 50,
        },
    )
    assert r.status_code == 201, r.text
    for i, (cycles, level) in enumerate(((0, 8), (3000, 8), (6000, 8))):
        r = client.post(
            "/valves/S-1/oil-samples",
            json={
                "sample_id": f"S-1-{i}",
                "sampled_at": f"2026-0{i + 1}-01T00:00:00Z",
                "flight_cycles": cycles,
                "contamination_standard": "GJB420B",
                "contamination_class": str(level),
            },
        )
        assert r.status_code == 201, r.text
    answer = client.get("/valves/S-1/clearance").json()
    mean = answer["clearance_um"]
    g1, g2 = answer["clearance_by_nozzle_um"]
    assert 54.0 < mean < 62.0
    assert g1 - g2 > 1.0  # the gaps have parted
    state = client.app.state.service
    vt = state.types.resolve(None, "nfpsv-steel")
    table = measurement_table.table_of(state, "nfpsv-steel", vt)
    predicted = float(table.predict(clearance=mean * MICROMETRE, **P60)[0])
    direct = _p60((g1 * MICROMETRE, g2 * MICROMETRE))
    equal = _p60(mean * MICROMETRE)
    # linear between the table's 2 um nodes: within 0.05 MPa of the direct
    # simulation at the valve's gaps; equal gaps are further off than that
    assert predicted == pytest.approx(direct, abs=0.05)
    assert abs(equal - direct) > 0.3
    # at a node of the table's grid, exactly the two-gap simulation there
    node = 56.0
    j = round(float(node * MICROMETRE - table.clearances[0]) / (2 * MICROMETRE))
    assert table.clearances[j] == pytest.approx(node * MICROMETRE, rel=1e-12)
    gaps = wear.clearance_by_nozzle_um(state, "nfpsv-steel", vt, 50.0, node)
    assert gaps is not None
    at_node = float(table.predict(clearance=table.clearances[j], **P60)[0])
    assert at_node == pytest.approx(
        _p60((gaps[0] * MICROMETRE, gaps[1] * MICROMETRE)), rel=1e-6
    )
    # a teardown clearance is the mean gap
    assert measure_unit(
        STEEL_VALVE, (g1 * MICROMETRE, g2 * MICROMETRE), "clearance_um"
    ) == (pytest.approx((g1 + g2) / 2, rel=1e-12))
