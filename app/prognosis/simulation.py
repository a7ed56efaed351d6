"""Simulated responses: step (pulse) response and the static characteristic."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.core.errors import UnprocessableInput, field_error
from app.prognosis.engine_errors import api_fields
from app.records.state import ServiceState
from engine import commands, dynamics, metrics, model, quasi_static
from engine.exceptions import InputRangeError, IntegrationError
from engine.parameters import ValveType
from engine.units import MEGAPASCAL, MICROMETRE, MILLIAMPERE, MILLISECOND

MIN_CLEARANCE_UM = 0.01
"""Smallest clearance simulated; a denormal one is 0 m in SI, a division by 0. [µm]"""

MIN_TIME_S = 1e-4
"""Shortest pulse width and duration simulated. [s]"""

MEMO_MAX_POINTS = 2001
"""Answers with more output points are not memoised (they would crowd memory)."""

STEP_FIELDS = {
    "clearance": "clearance_um",
    "amplitude": "current_ma",
    "current": "initial_current_ma",
    "width": "pulse_width_s",
    "duration": "duration_s",
    "points": "points",
}


def _round(values: np.ndarray, scale: float, digits: int = 6) -> list[float]:
    rounded: list[float] = np.round(values / scale, digits).tolist()
    return rounded


def _opt(value: float | None, scale: float) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return float(value / scale)


def check_clearance_um(vt: ValveType, clearance_um: float, field: str) -> float:
    """The clearance in metres, or a 422 in API units."""
    upper = model.MAX_CLEARANCE_FACTOR * vt.pilot.initial_clearance / MICROMETRE
    if not MIN_CLEARANCE_UM <= clearance_um <= upper:
        msg = (
            f"{clearance_um:g} µm is outside the model's range {MIN_CLEARANCE_UM:g} "
            "<= clearance <= "
            f"{upper:g} µm ({model.MAX_CLEARANCE_FACTOR:g} x the type's initial "
            "clearance)"
        )
        raise UnprocessableInput(f"{field}: {msg}", [field_error([field], msg)])
    return clearance_um * MICROMETRE


def _where(
    vt: ValveType, clearance: float, gaps: tuple[float, float] | None
) -> float | tuple[float, float]:
    """One clearance, or both gaps in metres (each checked, 422 in API units)."""
    if gaps is None:
        return clearance
    return (
        check_clearance_um(vt, gaps[0], "clearance_by_nozzle_um"),
        check_clearance_um(vt, gaps[1], "clearance_by_nozzle_um"),
    )


def _integration_failed(exc: IntegrationError) -> UnprocessableInput:
    return UnprocessableInput(
        "The simulation did not converge for these inputs "
        f"({exc}); try fewer points, a shorter duration or a clearance nearer the "
        "valve's nominal one.",
        [field_error(["clearance_um"], "simulation failed")],
    )


def _mirrored(res: dynamics.SimulationResult) -> dynamics.SimulationResult:
    """The response with the brake pressure negated (a down step as a rise)."""
    return dataclasses.replace(res, brake_pressure=-res.brake_pressure)


def step_response(
    state: ServiceState,
    vt: ValveType,
    *,
    clearance_um: float,
    current_ma: float,
    pulse_width_s: float,
    duration_s: float,
    points: int,
    gaps_um: Sequence[float] | None = None,
    initial_current_ma: float = 0.0,
) -> dict[str, Any]:
    """Simulate a square-wave pulse and its metrics (memoised per input).

    ``gaps_um``: the two nozzle gaps of a per-nozzle valve (their mean is
    ``clearance_um``), simulated instead of one clearance.
    ``initial_current_ma``: the current held (the valve settled at it) before
    the pulse and after it; a pulse below it is a down step, measured on the
    mirrored response (its fall as the rise, its undershoot as the overshoot).
    """
    gaps = None if gaps_um is None else (float(gaps_um[0]), float(gaps_um[1]))
    key = (
        "step",
        vt,
        clearance_um,
        gaps,
        current_ma,
        pulse_width_s,
        duration_s,
        points,
        initial_current_ma,
    )
    hit = state.simulations.get(key)
    if hit is not None:
        return hit
    clearance = check_clearance_um(vt, clearance_um, "clearance_um")
    where = _where(vt, clearance, gaps)
    for field, value in (("pulse_width_s", pulse_width_s), ("duration_s", duration_s)):
        if not value >= MIN_TIME_S:
            # Sub-denormal widths divide by zero in the command's segments.
            msg = f"{value:g} s is shorter than the smallest step, {MIN_TIME_S:g} s"
            raise UnprocessableInput(f"{field}: {msg}", [field_error([field], msg)])
    i0 = initial_current_ma * MILLIAMPERE
    with api_fields(STEP_FIELDS):
        command = commands.CurrentCommand.square_wave(
            current_ma * MILLIAMPERE, pulse_width_s
        )
        try:
            start = None
            if i0 != 0.0:
                start = dynamics.held_state(vt, i0, clearance=where)
                command = commands.CurrentCommand(
                    command.times, (i0, command.currents[1], command.currents[2], i0)
                )
            res = dynamics.simulate(
                vt,
                command,
                duration_s,
                clearance=where,
                points=points,
                initial_state=start,
            )
        except IntegrationError as exc:
            raise _integration_failed(exc) from None
    off = min(pulse_width_s, duration_s)
    down = current_ma < initial_current_ma
    try:
        m = metrics.step_metrics(
            _mirrored(res) if down else res,
            desired_pressure=vt.supply.rated_pressure,
            on=0.0,
            off=off,
        )
        metric_values: dict[str, float | None] = {
            "rise_time_ms": _opt(m.rise_time, MILLISECOND),
            "fall_time_ms": _opt(m.fall_time, MILLISECOND),
            "overshoot_pct": _opt(m.overshoot, 1e-2),
            "steady_state_error_pct": _opt(
                (vt.supply.rated_pressure + m.final_pressure) / vt.supply.rated_pressure
                if down
                else m.steady_state_error,
                1e-2,
            ),
            "regulation_time_ms": _opt(m.regulation_time, MILLISECOND),
            "final_pressure_mpa": _opt(
                -m.final_pressure if down else m.final_pressure, MEGAPASCAL
            ),
            "flapper_peak_um": _opt(m.flapper_peak, MICROMETRE),
            "flapper_steady_um": _opt(m.flapper_steady, MICROMETRE),
        }
    except InputRangeError:
        # No pressure rise (a current inside the dead zone): no step to measure.
        metric_values = dict.fromkeys(
            (
                "rise_time_ms",
                "fall_time_ms",
                "overshoot_pct",
                "steady_state_error_pct",
                "regulation_time_ms",
                "final_pressure_mpa",
                "flapper_peak_um",
                "flapper_steady_um",
            )
        )
        metric_values["final_pressure_mpa"] = float(
            np.interp(off, res.t, res.brake_pressure) / MEGAPASCAL
        )
    answer = {
        "valve_type": vt.name,
        "clearance_um": clearance / MICROMETRE,
        "clearance_by_nozzle_um": None if gaps is None else list(gaps),
        "t_s": _round(res.t, 1.0, 7),
        "current_ma": _round(res.current, MILLIAMPERE),
        "brake_pressure_mpa": _round(res.brake_pressure, MEGAPASCAL),
        "flapper_offset_um": _round(res.flapper_offset, MICROMETRE, 4),
        "spool_displacement_um": _round(res.spool_position, MICROMETRE, 4),
        "metrics": metric_values,
    }
    if points <= MEMO_MAX_POINTS:
        state.simulations.put(key, answer)
    return answer


def pressure_current(
    state: ServiceState,
    vt: ValveType,
    *,
    clearance_um: float,
    max_current_ma: float,
    points: int,
    gaps_um: Sequence[float] | None = None,
) -> dict[str, Any]:
    """The quasi-static pressure-current characteristic and its indices
    (``gaps_um`` as for :func:`step_response`)."""
    gaps = None if gaps_um is None else (float(gaps_um[0]), float(gaps_um[1]))
    key = ("static", vt, clearance_um, gaps, max_current_ma, points)
    hit = state.simulations.get(key)
    if hit is not None:
        return hit
    clearance = check_clearance_um(vt, clearance_um, "clearance_um")
    where = _where(vt, clearance, gaps)
    currents = np.linspace(0.0, max_current_ma * MILLIAMPERE, points)
    with api_fields({"clearance": "clearance_um", "currents": "max_current_ma"}):
        sc = quasi_static.static_characteristic(vt, currents, clearance=where)
    try:
        sm = metrics.static_metrics(
            sc,
            desired_pressure=vt.supply.rated_pressure,
            return_pressure=vt.supply.return_pressure,
        )
        indices: dict[str, float | None] = {
            "dead_zone_ma": _opt(sm.dead_zone, MILLIAMPERE),
            "hysteresis_pct": _opt(sm.hysteresis, 1e-2),
            "linearity_pct": _opt(sm.linearity, 1e-2),
        }
    except InputRangeError:
        # The sweep never leaves the dead zone: no indices to report.
        indices = {"dead_zone_ma": None, "hysteresis_pct": None, "linearity_pct": None}
    answer = {
        "valve_type": vt.name,
        "clearance_um": clearance / MICROMETRE,
        "clearance_by_nozzle_um": None if gaps is None else list(gaps),
        "current_ma": _round(sc.currents, MILLIAMPERE),
        "brake_pressure_rising_mpa": _round(sc.rising, MEGAPASCAL),
        "brake_pressure_falling_mpa": _round(sc.falling, MEGAPASCAL),
        **indices,
    }
    state.simulations.put(key, answer)
    return answer
