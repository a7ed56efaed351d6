"""The acceptance test of a new unit (engine.acceptance) and the rejection sampling
of the threshold distribution's units on their own Sobol stream."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from engine import threshold_distribution as td
from engine.acceptance import acceptance_limits, acceptance_readings, passes, screen
from engine.exceptions import InputRangeError
from engine.parameters import NO_ACCEPTANCE_TEST, PAPER_VALVE, AcceptanceTest
from engine.units import MEGAPASCAL, MILLIAMPERE, MILLISECOND


def test_the_paper_valve_reads_table_2_and_passes_its_own_test() -> None:
    r = acceptance_readings(PAPER_VALVE)
    # Table 2 (simulation column): rise 44 ms, dead zone 3.2 mA, rated 21 MPa
    assert r.rise_time / MILLISECOND == pytest.approx(44.0, abs=0.5)
    assert r.dead_zone / MILLIAMPERE == pytest.approx(3.2, abs=0.1)
    assert r.brake_pressure / MEGAPASCAL == pytest.approx(21.0, abs=0.05)
    limits = acceptance_limits(PAPER_VALVE)
    assert limits["brake_pressure_min"] == pytest.approx(0.98 * 21.0 * MEGAPASCAL)
    assert (
        limits["quiescent_flow_min"] < r.quiescent_flow < limits["quiescent_flow_max"]
    )
    assert passes(limits, r)
    assert screen((PAPER_VALVE, limits))


@pytest.mark.parametrize(
    "fields",
    [
        {"rise_time_min": 50 * MILLISECOND, "rise_time_max": 40 * MILLISECOND},
        {"dead_zone_max": -1.0},
        {"brake_pressure_fraction": 1.2},
        {"quiescent_flow_relative": float("nan")},
    ],
)
def test_bad_limits_are_refused(fields: dict[str, float]) -> None:
    with pytest.raises(InputRangeError) as err:
        AcceptanceTest(**fields)
    assert err.value.name.startswith("acceptance.")


def test_rejection_keeps_the_first_passing_units_of_each_row() -> None:
    n_cal, n_unit = 2, 4
    units = td.screened_valves(PAPER_VALVE, n_cal, n_unit)
    limits = acceptance_limits(PAPER_VALVE)
    cands = td.screened_valves(
        dataclasses.replace(PAPER_VALVE, acceptance=NO_ACCEPTANCE_TEST), n_cal, n_unit
    )
    # round 0 of the stream is the untested draw, draw_valves'
    plain = td.draw_valves(PAPER_VALVE, n_cal, n_unit)
    assert [[u.pilot for u in row] for row in cands.rows] == [
        [u.pilot for u in row] for row in plain
    ]
    assert cands.acceptance_yield is None
    assert units.screened == 2 * n_cal * n_unit
    for row, dev in zip(units.rows, units.deviations, strict=True):
        assert len(row) == n_unit
        assert all(screen((u, limits)) for u in row)
        assert np.all(np.abs(dev) <= PAPER_VALVE.tolerances.relative + 1e-12)
    # the yield: the share of the first two rounds (every row's) that pass
    stream = td._unit_factors(PAPER_VALVE, n_cal * n_unit * 6, td.DEFAULT_SEED)
    cals = td._calibration_draws(PAPER_VALVE, n_cal, td.DEFAULT_SEED)
    names = PAPER_VALVE.tolerances.parameters
    ok = [
        screen(
            (
                td._unit(cals[i], names, stream[r * n_cal * n_unit + i * n_unit + j]),
                limits,
            )
        )
        for i in range(n_cal)
        for r in range(2)
        for j in range(n_unit)
    ]
    assert units.acceptance_yield == pytest.approx(sum(ok) / len(ok))
    assert 0.0 < sum(ok) < len(ok)  # the test rejects some units, not all


def test_a_test_no_unit_passes_is_refused() -> None:
    never = dataclasses.replace(
        PAPER_VALVE,
        acceptance=AcceptanceTest(
            rise_time_min=1 * MILLISECOND, rise_time_max=2 * MILLISECOND
        ),
    )
    with pytest.raises(InputRangeError) as err:
        td.screened_valves(never, 1, 2)
    assert err.value.name == "acceptance"
