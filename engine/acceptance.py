"""The factory acceptance test of a new unit: which units of a type are fitted.

A unit is built within its type's tolerances (:class:`engine.parameters.
UnitTolerances`), and the factory measures it at the install clearance before it
is fitted: the settled brake pressure at the rated current, the rise (and, when
tested, regulation) time of the rated-current step, the dead zone of the
pressure-current characteristic and the pilot's null-current flow. Units outside
the type's limits (:class:`engine.parameters.AcceptanceTest`) are rejected, so
the population in service is the units that pass: the threshold distribution
(:mod:`engine.threshold_distribution`) and the measurement tables
(:mod:`engine.measurements`) are made of them by rejection sampling on their own
Sobol stream, and report the yield.

The readings are those of the measurement kinds (``brake_pressure_mpa``,
``rise_time_ms``, ``dead_zone_ma``, ``quiescent_flow_lpm``): one rated-current
pulse (0.2 s on, 0.2 s off), one quasi-static sweep of the rising branch and the
analytic pilot flow, all at the type's initial clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine.exceptions import InputRangeError, IntegrationError
from engine.parameters import ValveType
from engine.units import MEGAPASCAL

__all__ = [
    "AcceptanceReadings",
    "acceptance_limits",
    "acceptance_readings",
    "passes",
    "screen",
]

_SWEEP_POINTS = 121  # currents of the dead-zone sweep (0.5 mA apart at 60 mA)


@dataclass(frozen=True, slots=True)
class AcceptanceReadings:
    """What the factory measures of one unit at its install clearance.

    Attributes
    ----------
    brake_pressure : float
        Brake pressure at the end of the 0.2 s rated-current pulse (settled). [Pa]
    rise_time : float
        10-90 % rise time of the rated-current step. [s]
    regulation_time : float
        Regulation time (±5 % band) of the rated-current step. [s]
    dead_zone : float
        Dead zone of the rising pressure-current characteristic. [A]
    quiescent_flow : float
        Pilot-stage flow at null current and rated supply. [m³/s]
    """

    brake_pressure: float
    rise_time: float
    regulation_time: float
    dead_zone: float
    quiescent_flow: float


def acceptance_readings(unit: ValveType) -> AcceptanceReadings:
    """Simulate a unit's acceptance test at its initial clearance.

    Parameters
    ----------
    unit : ValveType
        The unit (a type, or a unit of it with its own parameters).

    Returns
    -------
    AcceptanceReadings
        Its readings.

    Raises
    ------
    IntegrationError
        If a simulation fails.
    """
    # (imported here: engine.measurements imports the threshold distribution,
    # which screens with this module)
    from engine import static_characteristic
    from engine.measurements import _dead_zone, _pulse, _quiescent

    x0 = unit.pilot.initial_clearance
    pm = _pulse(unit, x0)
    cur = np.linspace(0.0, unit.supply.rated_current, _SWEEP_POINTS)
    sc = static_characteristic(unit, cur, clearance=x0, falling=False)
    flow_lpm = _quiescent(unit, x0, unit.supply.supply_pressure / MEGAPASCAL)
    return AcceptanceReadings(
        brake_pressure=float(pm.final_pressure),
        rise_time=float(pm.rise_time),
        regulation_time=float(pm.regulation_time),
        dead_zone=float(_dead_zone(unit, sc)),
        quiescent_flow=float(flow_lpm) * 1e-3 / 60.0,
    )


def acceptance_limits(valve: ValveType) -> dict[str, float | None]:
    """The type's acceptance limits in absolute terms (SI; None: not tested).

    Parameters
    ----------
    valve : ValveType
        The nominal type (its rated pressure and its own quiescent flow set the
        relative limits).

    Returns
    -------
    dict of str to float or None
        ``brake_pressure_min`` [Pa], ``rise_time_min``, ``rise_time_max``,
        ``regulation_time_max`` [s], ``dead_zone_max`` [A],
        ``quiescent_flow_min``, ``quiescent_flow_max`` [m³/s] and the nominal
        type's ``quiescent_flow_nominal`` [m³/s].
    """
    from engine.measurements import _quiescent

    t = valve.acceptance
    x0 = valve.pilot.initial_clearance
    q0 = _quiescent(valve, x0, valve.supply.supply_pressure / MEGAPASCAL) * 1e-3 / 60
    rel = t.quiescent_flow_relative
    return {
        "brake_pressure_min": None
        if t.brake_pressure_fraction is None
        else t.brake_pressure_fraction * valve.supply.rated_pressure,
        "rise_time_min": t.rise_time_min,
        "rise_time_max": t.rise_time_max,
        "regulation_time_max": t.regulation_time_max,
        "dead_zone_max": t.dead_zone_max,
        "quiescent_flow_min": None if rel is None else q0 * (1.0 - rel),
        "quiescent_flow_max": None if rel is None else q0 * (1.0 + rel),
        "quiescent_flow_nominal": q0,
    }


def passes(limits: dict[str, float | None], r: AcceptanceReadings) -> bool:
    """Tell whether readings pass limits (:func:`acceptance_limits`).

    Parameters
    ----------
    limits : dict
        Absolute limits, as :func:`acceptance_limits` gives.
    r : AcceptanceReadings
        A unit's readings.

    Returns
    -------
    bool
        True when every tested limit is met (a NaN reading fails).
    """

    def within(value: float, lo: float | None, hi: float | None) -> bool:
        if not math.isfinite(value):
            return False
        return (lo is None or value >= lo) and (hi is None or value <= hi)

    return (
        within(r.brake_pressure, limits["brake_pressure_min"], None)
        and within(r.rise_time, limits["rise_time_min"], limits["rise_time_max"])
        and within(r.regulation_time, None, limits["regulation_time_max"])
        and within(r.dead_zone, None, limits["dead_zone_max"])
        and within(
            r.quiescent_flow, limits["quiescent_flow_min"], limits["quiescent_flow_max"]
        )
    )


def screen(job: tuple[ValveType, dict[str, float | None]]) -> bool:
    """Make one unit's acceptance test (a picklable job for a process pool).

    Parameters
    ----------
    job : tuple of (ValveType, dict)
        The unit and its type's absolute limits (:func:`acceptance_limits`).

    Returns
    -------
    bool
        Whether it passes; False also when its simulation fails (a unit the
        model cannot evaluate is not fitted).
    """
    unit, limits = job
    if not isinstance(limits, dict):
        raise InputRangeError("limits", type(limits).__name__, "a dict of limits")
    try:
        return passes(limits, acceptance_readings(unit))
    except (IntegrationError, ArithmeticError, ValueError, RuntimeError):
        return False
