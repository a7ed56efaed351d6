"""Service life and the wear of a valve per flight cycle (eqs 19, 25-27, Table 4).

Erosion deepens the nozzle-flapper clearance :math:`x_{d0} = x'_{d0} + L_e` (eq 19)
until it reaches the failure threshold of eq 24 (:mod:`engine.threshold`). The
depth eroded per flight cycle at contamination level :math:`l` is

.. math:: \\Delta L(l) = T_0 E_d(l) / \\rho_e = k\\, 2^{l - 6},

with :math:`E_d` the dynamic erosion rate (:mod:`engine.erosion`), :math:`T_0` the
erosion time per flight and :math:`\\rho_e` the eroded density (``valve.wear``);
:math:`k` is the *depth per cycle at level 6*.

This module provides

- :func:`service_life`: the paper's calculator, eqs 25-27 dimensionally
  corrected, which reproduces Table 4 (15091 flight cycles) with ``nfpsv-paper``;
- :func:`paper_depth_per_cycle`, :func:`valve_depth_per_cycle` and
  :func:`failure_threshold_clearance`: :math:`k` and the failure clearance;
- :func:`wear_map`: the map between exposure (level-6-equivalent cycles) and
  clearance, in the paper's mode or with the clearance feedback of eq 19.

A valve's own oil-sample history is in :mod:`engine.history`, its remaining life
under a forecast in :mod:`engine.forecast`, the Monte Carlo uncertainty in
:mod:`engine.uncertainty` and the vectorised fleet in :mod:`engine.fleet`; they all
build on the closed forms here. Every function can run without the dynamics: pass
``depth_per_cycle`` and ``threshold`` explicitly (the paper's numbers:
:func:`paper_depth_per_cycle`).

References
----------
.. [1] Paper, sec 4.2 and Table 4.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from engine.duty import duty_rate_table, mean_depth_per_cycle, uses_duty_model
from engine.erosion import TABLE4_DYNAMIC_RATE, dynamic_erosion_rate, dynamic_rate_table
from engine.exceptions import InputRangeError
from engine.parameters import ValveType
from engine.threshold import cached_failure_threshold
from engine.units import MICROMETRE

__all__ = [
    "MAX_LEVEL",
    "MIN_LEVEL",
    "ServiceLife",
    "ServiceLifeRow",
    "WearMap",
    "failure_threshold_clearance",
    "paper_depth_per_cycle",
    "service_life",
    "valve_depth_per_cycle",
    "wear_map",
]

FloatArray = npt.NDArray[np.float64]

MIN_LEVEL = -2.0
"""Cleanest level (class 000). [1]"""
MAX_LEVEL = 12.0
"""Dirtiest level of the tables (class 12); forecasts never go above it. [1]"""

_LN2 = math.log(2.0)


# ----------------------------------------------------------------------- helpers
def _phi(y: FloatArray) -> FloatArray:
    """expm1(y)/y, 1 at y = 0 (a new array)."""
    y = np.asarray(y, dtype=np.float64)
    out = np.expm1(y)
    zero = y == 0.0
    # divide by 1 where y is 0 (expm1(0) = 0), then set those to 1: the same
    # values as a masked divide, faster (the Monte Carlo calls this per answer)
    np.divide(out, np.where(zero, 1.0, y), out=out)
    np.copyto(out, 1.0, where=zero)
    return out


def _psi(x: FloatArray) -> FloatArray:
    """log1p(x)/x, 1 at x = 0."""
    safe = np.where(x == 0.0, 1.0, x)
    return np.where(x == 0.0, 1.0, np.log1p(safe) / safe)


def _exposure(n: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Level-6-equivalent cycles of n cycles with the level linear from a to b.

    :math:`\\int_0^n 2^{l(c) - 6} dc = n\\,2^{a-6}(2^{b-a} - 1)/((b-a)\\ln 2)`.
    (Written with in-place operations: the Monte Carlo calls it on large arrays.)
    """
    y = np.subtract(b, a, dtype=np.float64)
    y *= _LN2
    out = _phi(y)
    rate = np.subtract(a, 6.0, dtype=np.float64)
    np.exp2(rate, out=rate)
    out *= rate
    out *= n
    return out


def _cycles_for(exposure: FloatArray, a: FloatArray, slope: FloatArray) -> FloatArray:
    """Cycles from level a (rising ``slope`` per cycle) that accumulate ``exposure``."""
    rate = np.exp2(a - 6.0)
    x = np.maximum(exposure * slope * _LN2 / rate, -1.0 + 1e-15)
    return (exposure / rate) * _psi(x)


def _array(name: str, value: object) -> FloatArray:
    """A flat float array, or an InputRangeError naming the argument."""
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputRangeError(name, value, "an array of numbers") from None
    return arr


def _finite(name: str, value: object, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise InputRangeError(name, value, allowed)
    number = float(value)
    if not math.isfinite(number):
        raise InputRangeError(name, value, allowed)
    return number


def _positive(name: str, value: object, unit: str) -> float:
    number = _finite(name, value, f"a finite number > 0 [{unit}]")
    if number <= 0.0:
        raise InputRangeError(name, value, f"a finite number > 0 [{unit}]")
    return number


# --------------------------------------------------------------------- wear rate
def paper_depth_per_cycle(
    erosion_rate: float = TABLE4_DYNAMIC_RATE,
    erosion_time_per_flight: float = 120.0,
    eroded_density: float = 1070.0,
) -> float:
    """Depth eroded per flight cycle at level 6, :math:`k = T_0 E_d / \\rho_e`.

    Parameters
    ----------
    erosion_rate : float, optional
        Dynamic erosion rate at level 6 (default Table 4's 2.7452e-9).
        [kg m⁻² s⁻¹]
    erosion_time_per_flight : float, optional
        :math:`T_0` (default the paper's 120 s). [s]
    eroded_density : float, optional
        :math:`\\rho_e` (default the paper's 1070 kg/m³). [kg m⁻³]

    Returns
    -------
    float
        :math:`k` (3.07873e-10 m with the defaults). [m per flight cycle]

    Raises
    ------
    InputRangeError
        If an argument is not a finite positive number.
    """
    rate = _positive("erosion_rate", erosion_rate, "kg m^-2 s^-1")
    t0 = _positive("erosion_time_per_flight", erosion_time_per_flight, "s")
    rho = _positive("eroded_density", eroded_density, "kg m^-3")
    return t0 * rate / rho


def valve_depth_per_cycle(valve: ValveType, clearance: float | None = None) -> float:
    """Depth eroded per flight cycle at level 6 for a valve type (eq 25 corrected).

    Parameters
    ----------
    valve : ValveType
        Valve type (its dynamics, erosion curve and ``wear`` settings).
    clearance : float or None, optional
        Zero-position clearance at which the dynamic rate is taken (paper mode:
        the valve's clearance at install); default the type's initial clearance.
        [m]

    Returns
    -------
    float
        :math:`k = T_0 E_d(x_{d0}, 6)/\\rho_e`. [m per flight cycle]

    Raises
    ------
    InputRangeError
        If the clearance is outside the dynamic-rate table.
    IntegrationError
        If the dynamics fail.

    Notes
    -----
    At the type's initial clearance the rate is simulated (cached); elsewhere it
    is read from :func:`engine.erosion.dynamic_rate_table` (computed once per
    type), so a request never runs a simulation of its own. A type with its own
    duty profile or per-nozzle erosion (:func:`engine.duty.uses_duty_model`)
    gives the growth of its mean gap, :math:`(k_1 + k_2)/2` summed over the duty
    (:func:`engine.duty.mean_depth_per_cycle`, :func:`engine.duty.duty_rate_table`).
    """
    wear = valve.wear
    if uses_duty_model(valve):
        # the type's duty profile and/or per-nozzle erosion: the mean gap's rate
        if clearance is None or clearance == valve.pilot.initial_clearance:
            return mean_depth_per_cycle(valve)
        k1, k2 = duty_rate_table(valve)(_positive("clearance", clearance, "m"))
        return 0.5 * (k1 + k2)
    if clearance is None or clearance == valve.pilot.initial_clearance:
        rate = dynamic_erosion_rate(valve)
    else:
        rate = float(dynamic_rate_table(valve)(_positive("clearance", clearance, "m")))
    return wear.erosion_time_per_flight * rate / wear.eroded_density


def failure_threshold_clearance(valve: ValveType) -> float:
    """Failure clearance of a valve type: fixed, or eq 24 (cached per type).

    Parameters
    ----------
    valve : ValveType
        Valve type; ``valve.wear.failure_threshold`` fixes the value when set.

    Returns
    -------
    float
        Threshold clearance. [m]

    Raises
    ------
    IntegrationError
        If the threshold search fails.
    """
    if valve.wear.failure_threshold is not None:
        return float(valve.wear.failure_threshold)
    return float(cached_failure_threshold(valve).clearance)


@dataclass(frozen=True, slots=True, eq=False)
class WearMap:
    """Map between exposure (level-6-equivalent cycles) and clearance.

    Paper mode (no feedback): :math:`x = x_0 + k \\Lambda`. With clearance
    feedback (eq 19) the rate follows the clearance, :math:`dx/d\\Lambda = k(x)`,
    so :math:`G(x) = \\int dx/k(x)` is tabulated and :math:`G(x) = G(x_0) +
    \\Lambda`.

    Attributes
    ----------
    depth_per_cycle : float or None
        Paper mode: :math:`k`. [m per flight cycle]
    grid : ndarray or None
        Feedback mode: clearances of the :math:`G` table. [m]
    potential : ndarray or None
        Feedback mode: :math:`G` at ``grid``. [flight cycles]
    """

    depth_per_cycle: float | None = None
    grid: FloatArray | None = None
    potential: FloatArray | None = None

    def exposure_between(
        self, start: FloatArray | float, end: FloatArray | float
    ) -> FloatArray:
        """Exposure that erodes the clearance from ``start`` to ``end``.

        Parameters
        ----------
        start, end : float or ndarray
            Clearances. [m]

        Returns
        -------
        ndarray
            Level-6-equivalent flight cycles. [flight cycles]
        """
        s = np.asarray(start, dtype=np.float64)
        e = np.asarray(end, dtype=np.float64)
        if self.depth_per_cycle is not None:
            return np.asarray((e - s) / self.depth_per_cycle)
        return self._g(e) - self._g(s)

    def clearance_after(
        self, start: FloatArray | float, exposure: FloatArray | float
    ) -> FloatArray:
        """Clearance after an exposure from a start clearance.

        Parameters
        ----------
        start : float or ndarray
            Clearance before. [m]
        exposure : float or ndarray
            Level-6-equivalent flight cycles (times the erosion factor).

        Returns
        -------
        ndarray
            Clearance after. [m]
        """
        s = np.asarray(start, dtype=np.float64)
        lam = np.asarray(exposure, dtype=np.float64)
        if self.depth_per_cycle is not None:
            return np.asarray(s + self.depth_per_cycle * lam)
        return self._g_inv(self._g(s) + lam)

    def _g(self, x: FloatArray) -> FloatArray:
        assert self.grid is not None
        assert self.potential is not None
        g, p = self.grid, self.potential
        inside = np.interp(x, g, p)
        k_lo = (g[1] - g[0]) / (p[1] - p[0])
        k_hi = (g[-1] - g[-2]) / (p[-1] - p[-2])
        return np.where(
            x < g[0],
            p[0] + (x - g[0]) / k_lo,
            np.where(x > g[-1], p[-1] + (x - g[-1]) / k_hi, inside),
        )

    def _g_inv(self, y: FloatArray) -> FloatArray:
        assert self.grid is not None
        assert self.potential is not None
        g, p = self.grid, self.potential
        inside = np.interp(y, p, g)
        k_lo = (g[1] - g[0]) / (p[1] - p[0])
        k_hi = (g[-1] - g[-2]) / (p[-1] - p[-2])
        return np.where(
            y < p[0],
            g[0] + (y - p[0]) * k_lo,
            np.where(y > p[-1], g[-1] + (y - p[-1]) * k_hi, inside),
        )


def wear_map(
    valve: ValveType | None,
    *,
    initial_clearance: float | None = None,
    feedback: bool = False,
    depth_per_cycle: float | None = None,
) -> WearMap:
    """The exposure-clearance map of a valve in paper or feedback mode.

    Parameters
    ----------
    valve : ValveType or None
        Valve type; may be ``None`` in paper mode with ``depth_per_cycle`` given.
    initial_clearance : float or None, optional
        Clearance at install (paper mode takes the rate there); default the
        type's. [m]
    feedback : bool, optional
        Clearance feedback (eq 19): the dynamic rate follows the clearance as it
        erodes (default False, the paper's mode).
    depth_per_cycle : float or None, optional
        Paper mode: use this :math:`k` instead of the valve's. [m per flight cycle]

    Returns
    -------
    WearMap
        The map.

    Raises
    ------
    InputRangeError
        If neither a valve nor a depth per cycle is given, or feedback is asked
        without a valve.
    """
    if feedback:
        if valve is None:
            raise InputRangeError("valve", None, "a ValveType when feedback=True")
        if depth_per_cycle is not None:
            raise InputRangeError(
                "depth_per_cycle", depth_per_cycle, "None when feedback=True"
            )
        return _feedback_map(valve)
    if depth_per_cycle is not None:
        return WearMap(
            depth_per_cycle=_positive("depth_per_cycle", depth_per_cycle, "m")
        )
    if valve is None:
        raise InputRangeError("depth_per_cycle", None, "a depth per cycle or a valve")
    return WearMap(depth_per_cycle=valve_depth_per_cycle(valve, initial_clearance))


@functools.lru_cache(maxsize=64)
def _feedback_map(valve: ValveType) -> WearMap:
    """G(x) = integral of dx / k(x) over the dynamic-rate table (trapezoid, 4001)."""
    if uses_duty_model(valve):
        duty = duty_rate_table(valve)
        grid = np.linspace(duty.clearances[0], duty.clearances[-1], 4001)
        k = duty.mean_depth(grid)
    else:
        table = dynamic_rate_table(valve)
        lo, hi = table.clearances[0], table.clearances[-1]
        grid = np.linspace(lo, hi, 4001)
        k = valve.wear.erosion_time_per_flight * table(grid)
        k /= valve.wear.eroded_density
    inv = 1.0 / k
    steps = np.diff(grid) * 0.5 * (inv[1:] + inv[:-1])
    potential = np.concatenate(([0.0], np.cumsum(steps)))
    grid.setflags(write=False)
    potential.setflags(write=False)
    return WearMap(grid=grid, potential=potential)


# ----------------------------------------------------------------- service life
@dataclass(frozen=True, slots=True)
class ServiceLifeRow:
    """One contamination level of the service-life calculation (Table 4 column).

    Attributes
    ----------
    level : int
        Contamination level. [1]
    erosion_rate : float
        Dynamic erosion rate :math:`E_i` at the level. [kg m⁻² s⁻¹]
    single_level_life : int
        Flight cycles to erode the whole allowance at this level only,
        :math:`L \\rho_e / (T_0 E_i)`, to the nearest cycle as Table 4's "life
        under single oil level" prints it. [flight cycles]
    single_level_life_exact : float
        The same as a real number. [flight cycles]
    flight_cycles : float
        Flight cycles spent at this level. [flight cycles]
    erosion : float
        Depth eroded at this level, :math:`L_i` (Table 4's "erosion distance").
        [m]
    """

    level: int
    erosion_rate: float
    single_level_life: int
    single_level_life_exact: float
    flight_cycles: float
    erosion: float


@dataclass(frozen=True, slots=True)
class ServiceLife:
    """Result of :func:`service_life`.

    Attributes
    ----------
    service_life_flight_cycles : int
        Service life, the whole flight cycles before the allowance is used
        (floor of ``exact``). [flight cycles]
    exact : float
        Service life as a real number. [flight cycles]
    rows : tuple of ServiceLifeRow
        One row per level used, from the start level up.
    erosion_allowance : float
        Depth allowed before failure, :math:`L`. [m]
    erosion_rate : float
        Dynamic erosion rate at level 6 used. [kg m⁻² s⁻¹]
    erosion_time_per_flight : float
        :math:`T_0`. [s]
    eroded_density : float
        :math:`\\rho_e`. [kg m⁻³]
    valve_type : str
        Name of the valve type.
    """

    service_life_flight_cycles: int
    exact: float
    rows: tuple[ServiceLifeRow, ...]
    erosion_allowance: float
    erosion_rate: float
    erosion_time_per_flight: float
    eroded_density: float
    valve_type: str


def service_life(
    valve: ValveType,
    start_level: int = 6,
    flights_per_maintenance: int = 500,
    maintenances_per_level: int = 10,
    erosion_allowance: float | None = 11.0 * MICROMETRE,
    *,
    erosion_rate: float | None = None,
) -> ServiceLife:
    """Service life under the paper's contamination schedule (eqs 25-27, Table 4).

    Parameters
    ----------
    valve : ValveType
        Valve type: its ``wear.erosion_time_per_flight`` (:math:`T_0`) and
        ``wear.eroded_density`` (:math:`\\rho_e`), and its dynamic erosion rate.
    start_level : int, optional
        Contamination level at the start, -2 to 12 (default 6). [1]
    flights_per_maintenance : int, optional
        :math:`M`, flight cycles per maintenance, >= 1 (default 500).
    maintenances_per_level : int, optional
        :math:`n_i`, maintenances before the oil gets one level worse, >= 1
        (default 10).
    erosion_allowance : float or None, optional
        Depth allowed before failure, :math:`L` (default the paper's 11 µm);
        ``None`` takes the live threshold minus the initial clearance. [m]
    erosion_rate : float or None, optional
        Dynamic erosion rate at level 6; default the valve's own at its initial
        clearance (:func:`engine.erosion.dynamic_erosion_rate`). [kg m⁻² s⁻¹]

    Returns
    -------
    ServiceLife
        Per-level rows and the total.

    Raises
    ------
    InputRangeError
        On an argument out of range (named in the message).

    Notes
    -----
    Eq 25 as printed, :math:`(L_i/T_0)/(E_i/\\rho)`, is dimensionally wrong; the
    life under one level is

    .. math:: N_i = \\frac{L \\rho_e}{T_0 E_i}, \\qquad E_i = E_6\\, 2^{i - 6}.

    Eqs 26-27: the oil stays at level :math:`i` for :math:`M n_i` flights, eroding
    :math:`L_i = M n_i T_0 E_i/\\rho_e`, until the remaining allowance is used
    within a level (eq 27: then :math:`L_{i+1} = 0`); that level contributes the
    remaining depth divided by its depth per cycle. The schedule stops worsening at
    level 12 (the end of eq 25's sum); it holds there until the allowance is used.
    The paper's Table 4 is reproduced exactly with ``nfpsv-paper``: 1.5394,
    3.0787, 6.1575 and 0.2244 µm at levels 6-9, 15091 flight cycles.
    """
    if isinstance(start_level, bool) or not isinstance(start_level, int | np.integer):
        raise InputRangeError("start_level", start_level, "an integer level -2 to 12")
    if not MIN_LEVEL <= start_level <= MAX_LEVEL:
        raise InputRangeError("start_level", start_level, "an integer level -2 to 12")
    for name, value in (
        ("flights_per_maintenance", flights_per_maintenance),
        ("maintenances_per_level", maintenances_per_level),
    ):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | np.integer)
            or value < 1
        ):
            raise InputRangeError(name, value, "an integer >= 1")
    if erosion_allowance is None:
        allowance = failure_threshold_clearance(valve) - valve.pilot.initial_clearance
        if allowance <= 0.0:
            raise InputRangeError(
                "erosion_allowance",
                allowance,
                "a threshold above the initial clearance",
            )
    else:
        allowance = _positive("erosion_allowance", erosion_allowance, "m")
    rate6 = (
        dynamic_erosion_rate(valve)
        if erosion_rate is None
        else _positive("erosion_rate", erosion_rate, "kg m^-2 s^-1")
    )
    t0 = valve.wear.erosion_time_per_flight
    rho = valve.wear.eroded_density
    per_level = flights_per_maintenance * maintenances_per_level
    remaining = allowance
    total = 0.0
    rows: list[ServiceLifeRow] = []
    level = int(start_level)
    while True:
        rate = rate6 * 2.0 ** (level - 6)
        depth = t0 * rate / rho
        single = allowance / depth
        if level >= MAX_LEVEL or remaining <= per_level * depth:
            cycles = remaining / depth
            rows.append(
                ServiceLifeRow(level, rate, round(single), single, cycles, remaining)
            )
            total += cycles
            break
        rows.append(
            ServiceLifeRow(
                level, rate, round(single), single, float(per_level), per_level * depth
            )
        )
        remaining -= per_level * depth
        total += per_level
        level += 1
    return ServiceLife(
        service_life_flight_cycles=math.floor(total + 1e-9),
        exact=total,
        rows=tuple(rows),
        erosion_allowance=allowance,
        erosion_rate=rate6,
        erosion_time_per_flight=t0,
        eroded_density=rho,
        valve_type=valve.name,
    )
