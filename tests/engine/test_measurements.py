"""Measurement models of a type (engine.measurements): the tables agree with the
solvers they come from, the sensitivities docs/model.md states, the stored form, and
the refusal of kinds and conditions without a table."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import pytest

from engine.acceptance import acceptance_limits, screen
from engine.exceptions import InputRangeError
from engine.measurements import (
    KINDS,
    TABLE_FORMAT,
    MeasurementTable,
    _apply,
    _unit_deviations,
    measure_unit,
    unit_parameter_draws,
)
from engine.metrics import pulse_metrics, valve_static_metrics
from engine.parameters import NO_ACCEPTANCE_TEST, PAPER_VALVE
from engine.quasi_static import static_characteristic
from engine.threshold import cached_failure_threshold
from engine.threshold_distribution import DEFAULT_SEED, draw_valves, fast_threshold
from tests.engine._measurement_tables import small_table

UM = 1e-6


def test_nominal_table_is_the_solvers_at_the_nodes() -> None:
    t = small_table()
    i50 = int(np.argmin(np.abs(t.clearances - 50 * UM)))
    assert t.clearances[i50] == pytest.approx(50 * UM)
    dz = t.observable("dead_zone_ma")
    assert dz is not None
    # Table 2's 3.2 mA dead zone (the calibration target) from the static solver
    assert dz.nominal[i50] == pytest.approx(
        valve_static_metrics(PAPER_VALVE).dead_zone * 1e3, abs=2e-3
    )
    assert dz.nominal[i50] == pytest.approx(3.2, abs=0.01)
    p60 = t.observable("brake_pressure_mpa", current_ma=60.0)
    assert p60 is not None
    assert p60.nominal[i50] == pytest.approx(21.0, abs=1e-9)
    rise = t.observable("rise_time_ms")
    fall = t.observable("fall_time_ms")
    assert rise is not None
    assert fall is not None
    assert rise.nominal[i50] == pytest.approx(44.0, abs=0.1)  # Table 2
    assert fall.nominal[i50] == pytest.approx(45.0, abs=0.1)
    i60 = int(np.argmin(np.abs(t.clearances - 60 * UM)))
    for kind, cur in (
        ("dead_zone_ma", None),
        ("brake_pressure_mpa", 30.0),
        ("quiescent_flow_lpm", None),
        ("rise_time_ms", None),
    ):
        obs = t.observable(kind, current_ma=cur)
        assert obs is not None
        direct = measure_unit(
            PAPER_VALVE, float(t.clearances[i60]), kind, current_ma=cur
        )
        assert obs.nominal[i60] == pytest.approx(direct, rel=1e-3), kind


def test_the_tables_cheaper_solves_give_the_full_ones() -> None:
    """The table's rising-only sweep is the full characteristic's rising branch,
    bit for bit; its pulse (output points 0.2 ms apart) gives the rise and fall
    times of ``pulse_metrics`` (20 µs) within 0.002 ms (docs/model.md)."""
    cur = np.linspace(0.0, PAPER_VALVE.supply.rated_current, 601)
    for x in (50 * UM, 58 * UM):
        full = static_characteristic(PAPER_VALVE, cur, clearance=x)
        rising = static_characteristic(PAPER_VALVE, cur, clearance=x, falling=False)
        assert np.array_equal(rising.rising, full.rising)
        assert np.isnan(rising.falling).all()
    for x in (50 * UM, 62 * UM):
        ref = pulse_metrics(PAPER_VALVE, x)
        rise = measure_unit(PAPER_VALVE, x, "rise_time_ms")
        fall = measure_unit(PAPER_VALVE, x, "fall_time_ms")
        assert ref.fall_time is not None
        assert rise == pytest.approx(ref.rise_time * 1e3, abs=2e-3)
        assert fall == pytest.approx(ref.fall_time * 1e3, abs=2e-3)


def test_sensitivities_stated_in_model_md() -> None:
    q50 = measure_unit(PAPER_VALVE, 50 * UM, "quiescent_flow_lpm")
    q61 = measure_unit(PAPER_VALVE, 61 * UM, "quiescent_flow_lpm")
    assert 0.015 < (q61 - q50) / q50 < 0.025  # about 2 %: the fixed orifice dominates
    flat = [
        measure_unit(PAPER_VALVE, x * UM, "brake_pressure_mpa", current_ma=60.0)
        for x in (45.0, 50.0, 50.2)
    ]
    assert flat == pytest.approx([21.0, 21.0, 21.0], abs=0.01)  # at the supply
    p51 = measure_unit(PAPER_VALVE, 51 * UM, "brake_pressure_mpa", current_ma=60.0)
    p61 = measure_unit(PAPER_VALVE, 61 * UM, "brake_pressure_mpa", current_ma=60.0)
    assert p51 == pytest.approx(20.635, abs=0.01)
    assert p61 == pytest.approx(16.41, abs=0.01)
    assert measure_unit(PAPER_VALVE, 56 * UM, "clearance_um") == pytest.approx(56.0)


def test_unit_thresholds_centre_on_eq_24() -> None:
    t = small_table()
    assert t.nominal_threshold == pytest.approx(
        cached_failure_threshold(PAPER_VALVE).clearance, abs=1e-12
    )
    assert t.n_unit == 12
    assert t.parameters == PAPER_VALVE.tolerances.parameters
    assert t.unit_deviations.shape == (12, len(PAPER_VALVE.tolerances.parameters))
    assert np.all(np.abs(t.unit_deviations) <= 0.05)
    # +-5 % tolerances move the threshold by micrometres, not tenths
    assert 1.5 * UM < np.std(t.unit_thresholds) < 6 * UM
    assert abs(np.mean(t.unit_thresholds) - t.nominal_threshold) < 3 * UM


def test_units_are_the_threshold_distributions_unit_draws() -> None:
    """The table's units are the first of the type's unit-to-unit Sobol stream
    (the threshold distribution's: same tolerances and seed) that pass its
    acceptance test, applied to the calibrated values; each unit's threshold
    is that distribution's own eq 24 search."""
    t = small_table()
    tol = PAPER_VALVE.tolerances
    stream = _unit_deviations(6 * 12, tol, DEFAULT_SEED)
    dev = np.asarray(t.unit_deviations)
    at = [int(np.flatnonzero(np.all(stream == d, axis=1))[0]) for d in dev]
    assert at == sorted(at)  # in stream order
    limits = acceptance_limits(PAPER_VALVE)
    passed = {
        k: screen((_apply(PAPER_VALVE, tol.parameters, stream[k]), limits))
        for k in range(at[-1] + 1)
    }
    assert [k for k, ok in passed.items() if ok] == at  # none skipped that passes
    # the same stream as the distribution's round 0 (its first row)
    row = draw_valves(PAPER_VALVE, 1, 12, DEFAULT_SEED)[0]
    for k, name in enumerate(t.parameters):
        got = np.array([_get(u, name) for u in row]) / _get(row[0], name)
        want = (1 + stream[:12, k]) / (1 + stream[0, k])
        assert got == pytest.approx(want, rel=1e-12)
    units = unit_parameter_draws(PAPER_VALVE, 12)
    for u, rel in zip(units[:2], dev[:2], strict=True):
        for name, r in zip(t.parameters, rel, strict=True):
            assert _get(u, name) == pytest.approx(_get(PAPER_VALVE, name) * (1 + r))
    assert t.unit_thresholds[0] == pytest.approx(fast_threshold(units[0])[0], abs=1e-12)


def _get(valve: Any, name: str) -> float:
    comp, attr = name.split(".")
    return float(getattr(getattr(valve, comp), attr))


def test_unit_draws_are_within_tolerance() -> None:
    untested = dataclasses.replace(PAPER_VALVE, acceptance=NO_ACCEPTANCE_TEST)
    units = unit_parameter_draws(untested, 8, tolerance=0.05, seed=3)
    ratios = np.array([u.torque_motor.torque_constant for u in units])
    ratios /= PAPER_VALVE.torque_motor.torque_constant
    assert np.all(np.abs(ratios - 1.0) <= 0.05 + 1e-12)
    # Sobol points: 8 units, one in each eighth of the range
    bins = np.floor((ratios - 0.95) / 0.1 * 8).astype(int)
    assert sorted(bins.tolist()) == list(range(8))
    assert units[0].pilot.initial_clearance == PAPER_VALVE.pilot.initial_clearance
    assert units[0].spool.spring_preload == PAPER_VALVE.spool.spring_preload


def test_round_trip_through_json() -> None:
    t = small_table()
    back = MeasurementTable.from_dict(json.loads(json.dumps(t.to_dict())))
    assert back.to_dict() == t.to_dict()
    v, e = back.predict("brake_pressure_mpa", 55.3 * UM, current_ma=60.0)
    v0, e0 = t.predict("brake_pressure_mpa", 55.3 * UM, current_ma=60.0)
    assert float(v) == float(v0)
    assert float(e) == float(e0)
    with pytest.raises(InputRangeError, match="measurement_table"):
        MeasurementTable.from_dict({"valve_type": "x"})
    assert t.to_dict()["format"] == TABLE_FORMAT == 2
    # a table stored by the first version (no format, uniform units) still reads
    old = {k: v for k, v in t.to_dict().items() if k not in ("format", "unit_shape")}
    first = MeasurementTable.from_dict(old)
    assert (first.format, first.unit_shape) == (1, "uniform")
    assert first.unit_sd == pytest.approx(np.full(len(t.parameters), 0.05 / 3**0.5))


def test_kinds_and_conditions_without_table_are_refused() -> None:
    t = small_table()
    assert set(KINDS) == {o.kind for o in t.observables} | {"clearance_um"}
    with pytest.raises(InputRangeError, match=r"conditions\.current_ma"):
        t.observable("brake_pressure_mpa", current_ma=35.0)
    with pytest.raises(InputRangeError, match=r"conditions\.current_ma"):
        t.observable("brake_pressure_mpa")
    with pytest.raises(InputRangeError, match=r"conditions\.supply_pressure_mpa"):
        t.observable("quiescent_flow_lpm", supply_pressure_mpa=14.0)
    with pytest.raises(InputRangeError, match="rated current"):
        t.observable("rise_time_ms", current_ma=30.0)
    with pytest.raises(InputRangeError, match="kind"):
        t.observable("temperature_c")
    assert t.observable("clearance_um") is None


def test_values_outside_the_model_are_flagged_not_refused() -> None:
    t = small_table()
    assert t.in_range("brake_pressure_mpa", 19.0, current_ma=60.0)
    assert not t.in_range("brake_pressure_mpa", 30.0, current_ma=60.0)
    assert not t.in_range("dead_zone_ma", -1.0)
    assert t.in_range("clearance_um", 58.0)
    assert not t.in_range("clearance_um", 120.0)
    assert not t.in_range("rise_time_ms", float("nan"))
