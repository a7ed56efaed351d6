"""Service life and remaining life of a valve from its oil samples (eqs 19, 25-27).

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
- :func:`clearance_history`: the exact erosion of a valve's own history, the level
  varying linearly in flight cycles between oil samples (model.md sec 7);
- :func:`remaining_life`: flight cycles left to the threshold under a forecast
  scenario (``hold``, ``schedule`` or explicit future levels), optionally with the
  clearance feedback of eq 19;
- :func:`remaining_life_distribution`: Monte Carlo p05/p50/p95 of clearance,
  remaining cycles and health;
- :func:`fleet_remaining_life`: the same for many valves at once, vectorised.

Every function can run without the dynamics: pass ``depth_per_cycle`` and
``threshold`` explicitly (the paper's numbers: :func:`paper_depth_per_cycle`).

References
----------
.. [1] Paper, sec 4.2 and Table 4.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from engine.erosion import TABLE4_DYNAMIC_RATE, dynamic_erosion_rate, dynamic_rate_table
from engine.exceptions import InputRangeError
from engine.parameters import ValveType
from engine.threshold import cached_failure_threshold, health_index
from engine.units import MICROMETRE

__all__ = [
    "DEFAULT_DRAWS",
    "DEFAULT_SEED",
    "MAX_LEVEL",
    "MIN_LEVEL",
    "ClearanceEstimate",
    "FleetRemainingLife",
    "Ledger",
    "LedgerRow",
    "LifeDistribution",
    "OilHistory",
    "RemainingLife",
    "ServiceLife",
    "ServiceLifeRow",
    "Uncertainty",
    "WearMap",
    "clearance_history",
    "failure_threshold_clearance",
    "fleet_remaining_life",
    "paper_depth_per_cycle",
    "remaining_life",
    "remaining_life_distribution",
    "service_life",
    "validate_history",
    "valve_depth_per_cycle",
    "wear_map",
]

FloatArray = npt.NDArray[np.float64]
Scenario = Literal["hold", "schedule", "future"]

MIN_LEVEL = -2.0
"""Cleanest level (class 000). [1]"""
MAX_LEVEL = 12.0
"""Dirtiest level of the tables (class 12); forecasts never go above it. [1]"""
DEFAULT_DRAWS = 4096
"""Default number of Monte Carlo draws."""
DEFAULT_SEED = 20_261_213
"""Fixed seed of the Monte Carlo draws (answers are reproducible)."""
TAIL_SAMPLES = 8
"""Samples before the as-of count whose level noise is drawn exactly (see
:func:`remaining_life_distribution`)."""

_LN2 = math.log(2.0)


# ----------------------------------------------------------------------- helpers
def _phi(y: FloatArray) -> FloatArray:
    """expm1(y)/y, 1 at y = 0 (a new array)."""
    y = np.asarray(y, dtype=np.float64)
    out = np.expm1(y)
    zero = y == 0.0
    np.divide(out, y, out=out, where=~zero)
    out[zero] = 1.0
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
    type), so a request never runs a simulation of its own.
    """
    wear = valve.wear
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
    table = dynamic_rate_table(valve)
    lo, hi = table.clearances[0], table.clearances[-1]
    grid = np.linspace(lo, hi, 4001)
    k = valve.wear.erosion_time_per_flight * table(grid) / valve.wear.eroded_density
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


# ---------------------------------------------------------------- oil histories
@dataclass(frozen=True, slots=True, eq=False)
class OilHistory:
    """A validated oil-sample history, ordered by flight cycles.

    Attributes
    ----------
    cycles : ndarray
        Flight cycles of the samples, strictly increasing. [flight cycles]
    levels : ndarray
        Contamination levels. [1]
    install_cycles : float
        Flight-cycle count when the valve was installed. [flight cycles]
    order : ndarray of intp
        Position in the input of each sample kept (identical repeats are merged).
    input_ids : tuple of str or None
        The identifiers given with the input, in input order.
    """

    cycles: FloatArray
    levels: FloatArray
    install_cycles: float
    order: npt.NDArray[np.intp]
    input_ids: tuple[str, ...] | None = None

    @property
    def sample_ids(self) -> tuple[str, ...]:
        """Identifiers of the samples kept, in order (``"#i"``: input position)."""
        if self.input_ids is None:
            return tuple(f"#{int(i)}" for i in self.order)
        return tuple(self.input_ids[int(i)] for i in self.order)


def _describe(ids: Sequence[str] | None, index: int) -> str:
    return f"sample {ids[index]!r}" if ids is not None else f"sample #{index}"


def validate_history(
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    install_cycles: float = 0.0,
    sample_ids: Sequence[str] | None = None,
) -> OilHistory:
    """Check and order an oil-sample history.

    Parameters
    ----------
    cycles : array_like
        Flight-cycle count of each sample, in any order. [flight cycles]
    levels : array_like
        Contamination level of each sample, -2 to 12
        (:func:`engine.contamination.erosion_level`). [1]
    install_cycles : float, optional
        Flight-cycle count at install (default 0). [flight cycles]
    sample_ids : sequence of str, optional
        Sample identifiers, used in error messages.

    Returns
    -------
    OilHistory
        Samples sorted by cycles; repeats with the same cycles and level merged.

    Raises
    ------
    InputRangeError
        If there are no samples, shapes differ, a value is not finite, a level is
        outside -2 to 12, a sample precedes the install count, or two samples at
        the same count disagree on the level; the message names the sample(s).
    """
    c = _array("cycles", cycles)
    lv = _array("levels", levels)
    install = _finite("install_cycles", install_cycles, "a finite flight-cycle count")
    ids = None if sample_ids is None else [str(s) for s in sample_ids]
    if c.size == 0:
        raise InputRangeError(
            "cycles",
            "[]",
            "at least one oil sample (a sample is needed to know the oil)",
        )
    if lv.shape != c.shape or (ids is not None and len(ids) != c.size):
        raise InputRangeError(
            "levels", lv.shape, f"one level (and id) per sample ({c.size} cycles given)"
        )
    bad = ~np.isfinite(c)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputRangeError(
            "cycles", float(c[i]), "a finite flight-cycle count", _describe(ids, i)
        )
    bad = ~np.isfinite(lv) | (lv < MIN_LEVEL) | (lv > MAX_LEVEL)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputRangeError(
            "levels", float(lv[i]), "a finite level from -2 to 12", _describe(ids, i)
        )
    early = c < install
    if early.any():
        i = int(np.flatnonzero(early)[0])
        raise InputRangeError(
            "cycles",
            float(c[i]),
            f">= install_cycles = {install:g} flight cycles",
            f"{_describe(ids, i)} is dated before the valve was installed",
        )
    order = np.argsort(c, kind="stable")
    c, lv = c[order], lv[order]
    same = np.diff(c) == 0.0
    if same.any():
        conflict = same & (np.diff(lv) != 0.0)
        if conflict.any():
            j = int(np.flatnonzero(conflict)[0])
            a, b = int(order[j]), int(order[j + 1])
            raise InputRangeError(
                "levels",
                [float(lv[j]), float(lv[j + 1])],
                "one level per flight-cycle count",
                f"{_describe(ids, a)} and {_describe(ids, b)} are both at "
                f"{c[j]:g} flight cycles but give levels {lv[j]:g} and {lv[j + 1]:g}",
            )
        keep = np.concatenate(([True], ~same))
        c, lv, order = c[keep], lv[keep], order[keep]
    c.setflags(write=False)
    lv.setflags(write=False)
    return OilHistory(
        cycles=c,
        levels=lv,
        install_cycles=install,
        order=order,
        input_ids=None if ids is None else tuple(ids),
    )


# ---------------------------------------------------------------- level paths
@dataclass(frozen=True, slots=True, eq=False)
class _Segments:
    """Segments of a level path: levels interpolate between two anchor levels.

    The level at a segment's start is ``la + (lb - la) * fs`` and at its end
    ``la + (lb - la) * fe``, where ``la = base_a + noise[ia]`` and ``lb = base_b +
    noise[ib]`` (``ia``/``ib`` -1: no noise). ``length`` may be inf for the last.
    """

    start: FloatArray
    length: FloatArray
    base_a: FloatArray
    base_b: FloatArray
    ia: npt.NDArray[np.intp]
    ib: npt.NDArray[np.intp]
    fs: FloatArray
    fe: FloatArray

    def levels(
        self, noise: FloatArray | None, first: int = 0
    ) -> tuple[FloatArray, FloatArray]:
        """Levels at the segment ends, shape (segments,) or (segments, draws);
        ``noise[j]`` holds sample ``first + j``'s errors, one per draw, and its
        last row is zero (for samples without noise)."""
        if noise is None:
            d = self.base_b - self.base_a
            return self.base_a + d * self.fs, self.base_a + d * self.fe
        last = noise.shape[0] - 1  # the zero row
        ra = np.where(self.ia >= first, self.ia - first, last)
        rb = np.where(self.ib >= first, self.ib - first, last)
        la = noise[ra]
        la += self.base_a[:, None]
        lb = noise[rb]
        lb += self.base_b[:, None]
        # whole segments (or constant ones) start at la and end at lb; only the
        # segments cut by the as-of count need interpolating
        whole = ((self.fs == 0.0) & (self.fe == 1.0)) | (
            (self.ia == self.ib) & (self.base_a == self.base_b)
        )
        if whole.all():
            return la, lb
        cut = ~whole
        d = lb[cut] - la[cut]
        start = la.copy()
        start[cut] = la[cut] + d * self.fs[cut, None]
        lb[cut] = la[cut] + d * self.fe[cut, None]
        return start, lb


def _concat(parts: list[_Segments]) -> _Segments:
    return _Segments(
        *(
            np.concatenate([getattr(p, f) for p in parts])
            for f in ("start", "length", "base_a", "base_b", "ia", "ib", "fs", "fe")
        )
    )


def _make(
    start: Sequence[float] | FloatArray,
    length: Sequence[float] | FloatArray,
    base_a: Sequence[float] | FloatArray,
    base_b: Sequence[float] | FloatArray,
    ia: Sequence[int] | npt.NDArray[np.intp],
    ib: Sequence[int] | npt.NDArray[np.intp],
    fs: Sequence[float] | FloatArray,
    fe: Sequence[float] | FloatArray,
) -> _Segments:
    f = np.asarray
    return _Segments(
        f(start, dtype=np.float64),
        f(length, dtype=np.float64),
        f(base_a, dtype=np.float64),
        f(base_b, dtype=np.float64),
        f(ia, dtype=np.intp),
        f(ib, dtype=np.intp),
        f(fs, dtype=np.float64),
        f(fe, dtype=np.float64),
    )


def _known_segments(h: OilHistory) -> _Segments:
    """Install -> first sample (first level held), then sample to sample (linear)."""
    c, lv = h.cycles, h.levels
    m = c.size
    idx = np.arange(m - 1, dtype=np.intp)
    pre = _make(
        [h.install_cycles],
        [c[0] - h.install_cycles],
        [lv[0]],
        [lv[0]],
        [0],
        [0],
        [0.0],
        [0.0],
    )
    between = _make(
        c[:-1],
        np.diff(c),
        lv[:-1],
        lv[1:],
        idx,
        idx + 1,
        np.zeros(m - 1),
        np.ones(m - 1),
    )
    return _concat([pre, between])


def _clip(seg: _Segments, lo: float, hi: float) -> _Segments:
    """Keep the parts of the segments within [lo, hi] (hi may be inf)."""
    end = seg.start + seg.length
    s = np.maximum(seg.start, lo)
    e = np.minimum(end, hi)
    keep = e > s
    start, length, s, e = seg.start[keep], seg.length[keep], s[keep], e[keep]
    fs0, fe0 = seg.fs[keep], seg.fe[keep]
    bounded = np.isfinite(length)
    span = np.where(bounded, length, 1.0)
    frac_s = np.where(bounded, np.clip((s - start) / span, 0.0, 1.0), 0.0)
    frac_e = np.where(bounded, np.clip((e - start) / span, 0.0, 1.0), 0.0)
    return _Segments(
        s,
        e - s,
        seg.base_a[keep],
        seg.base_b[keep],
        seg.ia[keep],
        seg.ib[keep],
        fs0 + (fe0 - fs0) * frac_s,
        fs0 + (fe0 - fs0) * frac_e,
    )


def _check_scenario(scenario: str) -> str:
    if scenario not in ("hold", "schedule", "future"):
        raise InputRangeError("scenario", scenario, "'hold', 'schedule' or 'future'")
    return scenario


def _scenario_segments(
    h: OilHistory,
    scenario: str,
    period: float,
    future_cycles: FloatArray | None,
    future_levels: FloatArray | None,
) -> _Segments:
    """The forecast path from the last sample on, ending in an open segment."""
    last_c = float(h.cycles[-1])
    last_l = float(h.levels[-1])
    li = h.cycles.size - 1
    inf = math.inf
    if scenario == "hold":
        return _make([last_c], [inf], [last_l], [last_l], [li], [li], [0.0], [0.0])
    if scenario == "schedule":
        steps = max(0, math.ceil(MAX_LEVEL - last_l))
        j = np.arange(steps + 1, dtype=np.float64)
        base = np.minimum(last_l + j, max(MAX_LEVEL, last_l)).astype(np.float64)
        length = np.full(steps + 1, period)
        length[-1] = inf
        return _make(
            last_c + j * period,
            length,
            base,
            base,
            np.full(steps + 1, li),
            np.full(steps + 1, li),
            np.zeros(steps + 1),
            np.zeros(steps + 1),
        )
    assert future_cycles is not None
    assert future_levels is not None
    fc = np.concatenate(([last_c], future_cycles))
    fl = np.concatenate(([last_l], future_levels))
    k = fc.size
    ia = np.full(k, -1, dtype=np.intp)
    ia[0] = li
    length = np.append(np.diff(fc), inf)
    base_b = np.append(fl[1:], fl[-1])
    ib = np.full(k, -1, dtype=np.intp)
    fe = np.ones(k)
    fe[-1] = 0.0
    return _make(fc, length, fl, base_b, ia, ib, np.zeros(k), fe)


def _check_future(
    h: OilHistory,
    scenario: str,
    future_cycles: npt.ArrayLike | None,
    future_levels: npt.ArrayLike | None,
) -> tuple[FloatArray | None, FloatArray | None]:
    if scenario != "future":
        if future_cycles is not None or future_levels is not None:
            raise InputRangeError(
                "scenario",
                scenario,
                "'future' when future_cycles/future_levels are given",
            )
        return None, None
    if future_cycles is None or future_levels is None:
        raise InputRangeError(
            "future_levels",
            future_levels,
            "future_cycles and future_levels, both given",
        )
    fc = _array("future_cycles", future_cycles)
    fl = _array("future_levels", future_levels)
    if fc.size == 0 or fc.shape != fl.shape:
        raise InputRangeError(
            "future_levels", fl.shape, f"one level per future count ({fc.size}), >= 1"
        )
    if not np.all(np.isfinite(fc)) or np.any(np.diff(fc) <= 0) or fc[0] <= h.cycles[-1]:
        raise InputRangeError(
            "future_cycles",
            fc.tolist(),
            f"strictly increasing counts after the last sample ({h.cycles[-1]:g})",
        )
    if not np.all(np.isfinite(fl)) or np.any(fl < MIN_LEVEL) or np.any(fl > MAX_LEVEL):
        raise InputRangeError("future_levels", fl.tolist(), "levels from -2 to 12")
    return fc, fl


def _paths(
    h: OilHistory,
    as_of: float,
    scenario: str,
    period: float,
    future_cycles: FloatArray | None,
    future_levels: FloatArray | None,
) -> tuple[_Segments, _Segments]:
    """History segments (install to as-of) and forecast segments (as-of onward)."""
    known = _known_segments(h)
    last_c = float(h.cycles[-1])
    li = h.cycles.size - 1
    lv = float(h.levels[-1])
    hold = _make([last_c], [math.inf], [lv], [lv], [li], [li], [0.0], [0.0])
    past = _clip(_concat([known, hold]), h.install_cycles, as_of)
    scen = _scenario_segments(h, scenario, period, future_cycles, future_levels)
    future = _clip(_concat([known, scen]), as_of, math.inf)
    return past, future


def _crossing(
    future: _Segments,
    needed: FloatArray,
    noise: FloatArray | None,
    first: int = 0,
) -> FloatArray:
    """Cycles along ``future`` until the exposure reaches ``needed`` (per draw).

    Levels are laid out segments x draws (``noise`` is samples x draws).
    """
    a, b = future.levels(noise, first)
    draws = needed.shape[0]
    if a.ndim == 1:
        a = a[:, None]
        b = b[:, None]
    a = np.broadcast_to(a, (a.shape[0], draws))
    b = np.broadcast_to(b, (b.shape[0], draws))
    length = future.length
    finite = length[:-1]
    if finite.size:
        expo = _exposure(finite[:, None], a[:-1], b[:-1])
        cum = np.cumsum(expo, axis=0)
        j = np.sum(cum < needed[None, :], axis=0)
        before = np.concatenate((np.zeros((1, draws)), cum), axis=0)
        lengths_before = np.concatenate(([0.0], np.cumsum(finite)))
    else:
        j = np.zeros(draws, dtype=np.intp)
        before = np.zeros((1, draws))
        lengths_before = np.zeros(1)
    cols = np.arange(draws)
    residual = needed - before[j, cols]
    aj = a[j, cols]
    seg_len = length[j]
    bounded = np.isfinite(seg_len)
    slope = np.where(
        bounded,
        (b[j, cols] - aj) / np.where(bounded & (seg_len > 0), seg_len, 1.0),
        0.0,
    )
    within = _cycles_for(residual, aj, slope)
    within = np.where(bounded, np.minimum(within, seg_len), within)
    out = lengths_before[j] + within
    return np.where(needed <= 0.0, 0.0, out)


# --------------------------------------------------------- clearance of a history
@dataclass(frozen=True, slots=True)
class LedgerRow:
    """One interval of a valve's erosion ledger.

    Attributes
    ----------
    from_flight_cycles, to_flight_cycles : float
        Interval. [flight cycles]
    level_start, level_end : float
        Contamination level at its ends (linear in cycles between). [1]
    erosion : float
        Depth eroded in the interval. [m]
    """

    from_flight_cycles: float
    to_flight_cycles: float
    level_start: float
    level_end: float
    erosion: float


@dataclass(frozen=True, slots=True, eq=False)
class Ledger:
    """A valve's erosion ledger as arrays (one entry per interval).

    Attributes
    ----------
    from_flight_cycles, to_flight_cycles : ndarray
        Intervals. [flight cycles]
    level_start, level_end : ndarray
        Levels at the interval ends. [1]
    erosion : ndarray
        Depth eroded in each interval. [m]
    """

    from_flight_cycles: FloatArray
    to_flight_cycles: FloatArray
    level_start: FloatArray
    level_end: FloatArray
    erosion: FloatArray

    def rows(self) -> tuple[LedgerRow, ...]:
        """The ledger as rows.

        Returns
        -------
        tuple of LedgerRow
            One row per interval, in order of flight cycles.
        """
        return tuple(
            LedgerRow(float(a), float(b), float(c), float(d), float(e))
            for a, b, c, d, e in zip(
                self.from_flight_cycles,
                self.to_flight_cycles,
                self.level_start,
                self.level_end,
                self.erosion,
                strict=True,
            )
        )

    def __len__(self) -> int:
        return int(self.erosion.size)


@dataclass(frozen=True, slots=True, eq=False)
class ClearanceEstimate:
    """Result of :func:`clearance_history`.

    Attributes
    ----------
    as_of_flight_cycles : float
        Count at which the clearance is estimated. [flight cycles]
    initial_clearance : float
        Clearance at install. [m]
    erosion : float
        Total depth eroded since install. [m]
    clearance : float
        Estimated clearance, ``initial_clearance + erosion``. [m]
    exposure : float
        Level-6-equivalent flight cycles since install. [flight cycles]
    ledger : Ledger
        One entry per interval.
    history : OilHistory
        The validated history.
    """

    as_of_flight_cycles: float
    initial_clearance: float
    erosion: float
    clearance: float
    exposure: float
    ledger: Ledger
    history: OilHistory


def _as_of(h: OilHistory, as_of_cycles: float | None) -> float:
    if as_of_cycles is None:
        return float(h.cycles[-1])
    a = _finite("as_of_cycles", as_of_cycles, "a finite flight-cycle count")
    if a < h.install_cycles:
        raise InputRangeError(
            "as_of_cycles", as_of_cycles, f">= install_cycles = {h.install_cycles:g}"
        )
    return a


def _setup(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    install_cycles: float,
    initial_clearance: float | None,
    as_of_cycles: float | None,
    sample_ids: Sequence[str] | None,
    feedback: bool,
    depth_per_cycle: float | None,
) -> tuple[OilHistory, float, float, WearMap]:
    h = validate_history(cycles, levels, install_cycles, sample_ids)
    a = _as_of(h, as_of_cycles)
    if initial_clearance is None:
        if valve is None:
            raise InputRangeError("initial_clearance", None, "a clearance or a valve")
        x0 = float(valve.pilot.initial_clearance)
    else:
        x0 = _positive("initial_clearance", initial_clearance, "m")
    wm = wear_map(
        valve, initial_clearance=x0, feedback=feedback, depth_per_cycle=depth_per_cycle
    )
    return h, a, x0, wm


def clearance_history(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    *,
    install_cycles: float = 0.0,
    initial_clearance: float | None = None,
    as_of_cycles: float | None = None,
    sample_ids: Sequence[str] | None = None,
    feedback: bool = False,
    depth_per_cycle: float | None = None,
) -> ClearanceEstimate:
    """Clearance of a valve from its own oil-sample history (model.md sec 7).

    Parameters
    ----------
    valve : ValveType or None
        Valve type (may be ``None`` when ``depth_per_cycle`` and
        ``initial_clearance`` are given).
    cycles : array_like
        Flight-cycle count of each oil sample, any order. [flight cycles]
    levels : array_like
        Contamination level of each sample, -2 to 12. [1]
    install_cycles : float, optional
        Count at install (default 0). [flight cycles]
    initial_clearance : float or None, optional
        Clearance at install; default the type's. [m]
    as_of_cycles : float or None, optional
        Count at which to estimate; default the last sample's. [flight cycles]
    sample_ids : sequence of str, optional
        Sample identifiers for error messages.
    feedback : bool, optional
        Clearance feedback (eq 19), default False.
    depth_per_cycle : float or None, optional
        :math:`k`, the depth per cycle at level 6; default the valve's.
        [m per flight cycle]

    Returns
    -------
    ClearanceEstimate
        Erosion, clearance and the ledger.

    Raises
    ------
    InputRangeError
        For a bad history (see :func:`validate_history`) or argument.

    Notes
    -----
    Before the first sample the first level holds (from the install count); between
    two samples the level is linear in cycles (the concentration geometric); after
    the last sample the last level holds to the as-of count. Over ``n`` cycles from
    level ``a`` to ``b`` the erosion is exactly

    .. math:: n\\,k\\,\\frac{2^{b-6} - 2^{a-6}}{(b - a)\\ln 2}
       \\quad (n\\,k\\,2^{a-6} \\text{ when } a = b).
    """
    h, a, x0, wm = _setup(
        valve,
        cycles,
        levels,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        sample_ids,
        feedback,
        depth_per_cycle,
    )
    past, _ = _paths(h, a, "hold", 1.0, None, None)
    la, lb = past.levels(None)
    expo = _exposure(past.length, la, lb)
    cum = np.concatenate(([0.0], np.cumsum(expo)))
    x = wm.clearance_after(x0, cum)
    erosion = np.diff(x)
    total = float(cum[-1])
    clearance = float(x[-1])
    ledger = Ledger(
        from_flight_cycles=past.start,
        to_flight_cycles=past.start + past.length,
        level_start=la,
        level_end=lb,
        erosion=erosion,
    )
    return ClearanceEstimate(
        as_of_flight_cycles=a,
        initial_clearance=x0,
        erosion=clearance - x0,
        clearance=clearance,
        exposure=total,
        ledger=ledger,
        history=h,
    )


# ----------------------------------------------------------------- remaining life
@dataclass(frozen=True, slots=True)
class RemainingLife:
    """Result of :func:`remaining_life` (deterministic: erosion factor 1).

    Attributes
    ----------
    remaining_flight_cycles : int
        Whole flight cycles left before the threshold, never negative (floor of
        ``remaining_flight_cycles_exact``). [flight cycles]
    remaining_flight_cycles_exact : float
        The same as a real number. [flight cycles]
    predicted_failure_flight_cycles : float
        Count at which the threshold is reached, ``as_of + exact``.
        [flight cycles]
    as_of_flight_cycles : float
        Count the forecast starts from. [flight cycles]
    clearance : float
        Clearance at the as-of count. [m]
    erosion : float
        Erosion since install. [m]
    initial_clearance : float
        Clearance at install. [m]
    threshold : float
        Failure clearance. [m]
    health : float
        1 new, 0 at the threshold. [1]
    failed : bool
        True when the clearance has reached the threshold.
    scenario : str
        ``"hold"``, ``"schedule"`` or ``"future"``.
    feedback : bool
        Whether clearance feedback (eq 19) was on.
    samples : int
        Number of distinct samples used.
    last_sample_flight_cycles : float
        Count of the last sample. [flight cycles]
    last_level : float
        Level of the last sample. [1]
    """

    remaining_flight_cycles: int
    remaining_flight_cycles_exact: float
    predicted_failure_flight_cycles: float
    as_of_flight_cycles: float
    clearance: float
    erosion: float
    initial_clearance: float
    threshold: float
    health: float
    failed: bool
    scenario: str
    feedback: bool
    samples: int
    last_sample_flight_cycles: float
    last_level: float


def _threshold(valve: ValveType | None, threshold: float | None) -> float:
    if threshold is not None:
        return _positive("threshold", threshold, "m")
    if valve is None:
        raise InputRangeError("threshold", None, "a threshold clearance or a valve")
    return failure_threshold_clearance(valve)


def _period(flights_per_maintenance: float, maintenances_per_level: float) -> float:
    m = _positive("flights_per_maintenance", flights_per_maintenance, "flight cycles")
    n = _positive("maintenances_per_level", maintenances_per_level, "1")
    return m * n


def remaining_life(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    *,
    install_cycles: float = 0.0,
    initial_clearance: float | None = None,
    as_of_cycles: float | None = None,
    scenario: Scenario = "hold",
    future_cycles: npt.ArrayLike | None = None,
    future_levels: npt.ArrayLike | None = None,
    flights_per_maintenance: float = 500,
    maintenances_per_level: float = 10,
    feedback: bool = False,
    threshold: float | None = None,
    depth_per_cycle: float | None = None,
    sample_ids: Sequence[str] | None = None,
) -> RemainingLife:
    """Flight cycles left until the clearance reaches the failure threshold.

    Parameters
    ----------
    valve : ValveType or None
        Valve type (may be ``None`` with ``depth_per_cycle``, ``threshold`` and
        ``initial_clearance`` given).
    cycles, levels : array_like
        Oil samples: flight-cycle counts and levels (see :func:`clearance_history`).
    install_cycles : float, optional
        Count at install (default 0). [flight cycles]
    initial_clearance : float or None, optional
        Clearance at install; default the type's. [m]
    as_of_cycles : float or None, optional
        Count to forecast from; default the last sample's. [flight cycles]
    scenario : {"hold", "schedule", "future"}, optional
        Levels after the last sample: ``"hold"`` (default) keeps the last level;
        ``"schedule"`` is the paper's, one level worse every
        ``flights_per_maintenance * maintenances_per_level`` cycles counted from
        the last sample (at most level 12); ``"future"`` follows
        ``future_cycles``/``future_levels`` (linear between, the last held).
    future_cycles, future_levels : array_like, optional
        Forecast levels at counts after the last sample (scenario ``"future"``).
    flights_per_maintenance, maintenances_per_level : float, optional
        :math:`M` and :math:`n_i` of the schedule (default 500 and 10).
    feedback : bool, optional
        Clearance feedback (eq 19): the dynamic rate follows the clearance
        (default False, the paper's mode).
    threshold : float or None, optional
        Failure clearance; default the type's (eq 24, cached). [m]
    depth_per_cycle : float or None, optional
        :math:`k` at level 6; default the valve's. [m per flight cycle]
    sample_ids : sequence of str, optional
        Sample identifiers for error messages.

    Returns
    -------
    RemainingLife
        Remaining cycles, clearance, health and the basis of the answer.

    Raises
    ------
    InputRangeError
        For a bad history or argument (the message names it).

    Notes
    -----
    The past (install to as-of) is integrated as in :func:`clearance_history`;
    the forecast follows the known samples after the as-of count, if any, then the
    scenario. Both are exact closed forms; the crossing is found by inverting the
    closed form within the segment where the exposure reaches
    :math:`G(x_{fail}) - G(x)` (paper mode: :math:`(x_{fail} - x)/k`).
    """
    prep = _prepare(
        valve,
        cycles,
        levels,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        scenario,
        future_cycles,
        future_levels,
        flights_per_maintenance,
        maintenances_per_level,
        feedback,
        threshold,
        depth_per_cycle,
        sample_ids,
    )
    return _deterministic(prep)


@dataclass(frozen=True, slots=True, eq=False)
class _Prepared:
    history: OilHistory
    as_of: float
    initial_clearance: float
    wear: WearMap
    threshold: float
    scenario: str
    feedback: bool
    past: _Segments
    future: _Segments


def _prepare(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    install_cycles: float,
    initial_clearance: float | None,
    as_of_cycles: float | None,
    scenario: str,
    future_cycles: npt.ArrayLike | None,
    future_levels: npt.ArrayLike | None,
    flights_per_maintenance: float,
    maintenances_per_level: float,
    feedback: bool,
    threshold: float | None,
    depth_per_cycle: float | None,
    sample_ids: Sequence[str] | None,
) -> _Prepared:
    scenario = _check_scenario(scenario)
    h, a, x0, wm = _setup(
        valve,
        cycles,
        levels,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        sample_ids,
        feedback,
        depth_per_cycle,
    )
    th = _threshold(valve, threshold)
    period = _period(flights_per_maintenance, maintenances_per_level)
    fc, fl = _check_future(h, scenario, future_cycles, future_levels)
    past, future = _paths(h, a, scenario, period, fc, fl)
    return _Prepared(h, a, x0, wm, th, scenario, feedback, past, future)


def _deterministic(p: _Prepared) -> RemainingLife:
    la, lb = p.past.levels(None)
    expo = float(np.sum(_exposure(p.past.length, la, lb)))
    x0, th = p.initial_clearance, p.threshold
    x = float(p.wear.clearance_after(x0, expo))
    needed = np.atleast_1d(p.wear.exposure_between(x, th))
    left = float(_crossing(p.future, needed, None)[0])
    h = p.history
    return RemainingLife(
        remaining_flight_cycles=math.floor(max(left, 0.0)),
        remaining_flight_cycles_exact=left,
        predicted_failure_flight_cycles=p.as_of + left,
        as_of_flight_cycles=p.as_of,
        clearance=x,
        erosion=x - x0,
        initial_clearance=x0,
        threshold=th,
        health=float(health_index(x, x0, th)),
        failed=x >= th,
        scenario=p.scenario,
        feedback=p.feedback,
        samples=int(h.cycles.size),
        last_sample_flight_cycles=float(h.cycles[-1]),
        last_level=float(h.levels[-1]),
    )


# ------------------------------------------------------------------ Monte Carlo
@dataclass(frozen=True, slots=True)
class Uncertainty:
    """Settings of the Monte Carlo uncertainty (model.md sec 7).

    Attributes
    ----------
    draws : int
        Number of draws (default 4096).
    seed : int
        Seed of the generator (fixed: answers are reproducible).
    erosion_sigma_ln : float
        Log-standard deviation of the erosion-rate factor, lognormal with median 1
        (default 0.35). [1]
    threshold_sigma : float
        Standard deviation of the threshold, normal (default 1 µm). [m]
    level_halfwidth : float
        Half-width of each sample's level error, uniform (default 0.5, the lab's
        class resolution). [1]
    """

    draws: int = DEFAULT_DRAWS
    seed: int = DEFAULT_SEED
    erosion_sigma_ln: float = 0.35
    threshold_sigma: float = 1.0 * MICROMETRE
    level_halfwidth: float = 0.5

    def __post_init__(self) -> None:
        if (
            isinstance(self.draws, bool)
            or not isinstance(self.draws, int)
            or not (16 <= self.draws <= 1_000_000)
        ):
            raise InputRangeError("draws", self.draws, "an integer 16 to 1e6")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or self.seed < 0
        ):
            raise InputRangeError("seed", self.seed, "an integer >= 0")
        for name in ("erosion_sigma_ln", "threshold_sigma", "level_halfwidth"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InputRangeError(name, value, "a finite number >= 0")
        if self.level_halfwidth > 2.0:
            raise InputRangeError(
                "level_halfwidth", self.level_halfwidth, "<= 2 levels"
            )


@dataclass(frozen=True, slots=True)
class LifeDistribution:
    """Result of :func:`remaining_life_distribution`.

    Attributes
    ----------
    deterministic : RemainingLife
        The answer with erosion factor 1, the threshold as computed and the levels
        as reported.
    clearance_p05, clearance_p50, clearance_p95 : float
        Quantiles of the present clearance. [m]
    remaining_p05, remaining_p50, remaining_p95 : float
        Quantiles of the remaining flight cycles. [flight cycles]
    health_p05, health_p50, health_p95 : float
        Quantiles of the health index. [1]
    probability_failed : float
        Share of draws already past their threshold. [1]
    uncertainty : Uncertainty
        The settings used.
    """

    deterministic: RemainingLife
    clearance_p05: float
    clearance_p50: float
    clearance_p95: float
    remaining_p05: float
    remaining_p50: float
    remaining_p95: float
    health_p05: float
    health_p50: float
    health_p95: float
    probability_failed: float
    uncertainty: Uncertainty


_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(4)


def _standard_draws(
    seed: int, n_draws: int, width: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The standard draws, cached when small (at most 35 MB held)."""
    if width <= 32 and n_draws <= 8192:
        return _cached_draws(seed, n_draws, width)
    return _make_draws(seed, n_draws, width)


@functools.lru_cache(maxsize=16)
def _cached_draws(
    seed: int, n_draws: int, width: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    return _make_draws(seed, n_draws, width)


def _make_draws(
    seed: int, n_draws: int, width: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The Monte Carlo's standard draws for a seed (the same on every call, so
    they are cached): normals for the erosion factor and the threshold, uniform
    level errors on [-1, 1) for ``width`` samples (rows, the last sample first in
    the stream, then reversed into sample order; a final zero row), and normals for
    the early block."""
    rng = np.random.default_rng(seed)
    z_factor = rng.standard_normal(n_draws)
    z_threshold = rng.standard_normal(n_draws)
    block = rng.uniform(-1.0, 1.0, size=(width, n_draws))
    unit_noise = np.zeros((width + 1, n_draws))
    unit_noise[:-1] = block[::-1]
    z_early = rng.standard_normal(n_draws)
    for arr in (z_factor, z_threshold, unit_noise, z_early):
        arr.setflags(write=False)
    return z_factor, z_threshold, unit_noise, z_early


def _quantiles(rows: FloatArray, qs: tuple[float, ...]) -> FloatArray:
    """Quantiles of each row by numpy's default ("linear") definition, shaped
    (rows, quantiles); one sort is faster than numpy.quantile's selection here."""
    ordered = np.sort(rows, axis=1)
    n = ordered.shape[1]
    pos = np.asarray(qs) * (n - 1)
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, n - 1)
    w = pos - lo
    out: FloatArray = ordered[:, lo] * (1.0 - w) + ordered[:, hi] * w
    return out


def _early_moments(
    h: OilHistory, end_sample: int, halfwidth: float
) -> tuple[float, float]:
    """Mean and variance of the exposure up to sample ``end_sample`` under
    independent uniform level errors, by Gauss-Legendre quadrature."""
    c, lv = h.cycles, h.levels
    z = _GL_NODES * halfwidth
    w = _GL_WEIGHTS / 2.0
    pre_n = c[0] - h.install_cycles
    n = np.concatenate(([pre_n], np.diff(c[: end_sample + 1])))
    ls = np.concatenate(([lv[0]], lv[:end_sample]))
    le = lv[: end_sample + 1]
    a = ls[:, None, None] + z[None, :, None]
    b = le[:, None, None] + z[None, None, :]
    f = _exposure(n[:, None, None], a, b)
    # the pre-install segment depends on the first sample's error only (its end)
    f[0] = n[0] * np.exp2(le[0] + z[None, :] - 6.0)
    w2 = w[:, None] * w[None, :]
    mean = (f * w2).sum(axis=(1, 2))
    second = (f * f * w2).sum(axis=(1, 2))
    by_end = (f * w[None, :, None]).sum(axis=1)  # a function of the end's error
    by_start = (f * w[None, None, :]).sum(axis=2)  # a function of the start's error
    cov = (by_end[:-1] * by_start[1:] * w).sum(axis=1) - mean[:-1] * mean[1:]
    variance = float(np.sum(second - mean * mean) + 2.0 * np.sum(cov))
    return float(np.sum(mean)), max(variance, 0.0)


def remaining_life_distribution(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    *,
    install_cycles: float = 0.0,
    initial_clearance: float | None = None,
    as_of_cycles: float | None = None,
    scenario: Scenario = "hold",
    future_cycles: npt.ArrayLike | None = None,
    future_levels: npt.ArrayLike | None = None,
    flights_per_maintenance: float = 500,
    maintenances_per_level: float = 10,
    feedback: bool = False,
    threshold: float | None = None,
    depth_per_cycle: float | None = None,
    sample_ids: Sequence[str] | None = None,
    uncertainty: Uncertainty | None = None,
) -> LifeDistribution:
    """Remaining life with Monte Carlo uncertainty (model.md sec 7).

    The arguments before ``uncertainty`` are those of :func:`remaining_life`, which
    gives the deterministic answer.

    Parameters
    ----------
    valve : ValveType or None
        Valve type (may be ``None`` with ``depth_per_cycle``, ``threshold`` and
        ``initial_clearance`` given).
    cycles, levels : array_like
        Oil samples: flight-cycle counts and levels (see :func:`clearance_history`).
    install_cycles : float, optional
        Count at install (default 0). [flight cycles]
    initial_clearance : float or None, optional
        Clearance at install; default the type's. [m]
    as_of_cycles : float or None, optional
        Count to forecast from; default the last sample's. [flight cycles]
    scenario : {"hold", "schedule", "future"}, optional
        Levels after the last sample: ``"hold"`` (default) keeps the last level;
        ``"schedule"`` is the paper's, one level worse every
        ``flights_per_maintenance * maintenances_per_level`` cycles counted from
        the last sample (at most level 12); ``"future"`` follows
        ``future_cycles``/``future_levels`` (linear between, the last held).
    future_cycles, future_levels : array_like, optional
        Forecast levels at counts after the last sample (scenario ``"future"``).
    flights_per_maintenance, maintenances_per_level : float, optional
        :math:`M` and :math:`n_i` of the schedule (default 500 and 10).
    feedback : bool, optional
        Clearance feedback (eq 19): the dynamic rate follows the clearance
        (default False, the paper's mode).
    threshold : float or None, optional
        Failure clearance; default the type's (eq 24, cached). [m]
    depth_per_cycle : float or None, optional
        :math:`k` at level 6; default the valve's. [m per flight cycle]
    sample_ids : sequence of str, optional
        Sample identifiers for error messages.
    uncertainty : Uncertainty, optional
        Draws, seed and spreads (default :class:`Uncertainty()`: 4096 draws,
        erosion factor lognormal sigma_ln 0.35, threshold sigma 1 µm, levels
        +-0.5 uniform).

    Returns
    -------
    LifeDistribution
        The deterministic answer and p05/p50/p95 of clearance, remaining cycles and
        health.

    Raises
    ------
    InputRangeError
        For a bad history or argument.

    Notes
    -----
    Each draw takes an erosion-rate factor :math:`f` (multiplying the rate in the
    past and the future), a threshold, and an error for each sample's level. The
    level errors of the ``TAIL_SAMPLES`` (8) samples before the as-of count and of
    every later one are drawn exactly; the exposure of the earlier intervals,
    a sum of many independent bounded terms, is drawn from a normal distribution
    with its exact mean and variance under the uniform errors (Gauss-Legendre
    quadrature, neighbour covariances included). With 9 samples or fewer every
    error is drawn exactly. This keeps a 1000-sample history at a few
    milliseconds; the one neglected covariance (between the last early interval and
    the first drawn one) is below the Monte Carlo noise.
    """
    u = Uncertainty() if uncertainty is None else uncertainty
    p = _prepare(
        valve,
        cycles,
        levels,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        scenario,
        future_cycles,
        future_levels,
        flights_per_maintenance,
        maintenances_per_level,
        feedback,
        threshold,
        depth_per_cycle,
        sample_ids,
    )
    det = _deterministic(p)
    h, past, x0, wm = p.history, p.past, p.initial_clearance, p.wear
    m = h.cycles.size
    n_draws = u.draws
    i_as_of = int(np.searchsorted(h.cycles, p.as_of, side="right")) - 1
    first = max(0, i_as_of - TAIL_SAMPLES)
    z_factor, z_threshold, unit_noise, z_early = _standard_draws(
        u.seed, n_draws, m - first
    )
    factor = np.exp(u.erosion_sigma_ln * z_factor)
    th = p.threshold + u.threshold_sigma * z_threshold
    early = np.zeros(n_draws)
    noise = unit_noise * u.level_halfwidth
    sub = past
    if first >= 1:
        # intervals up to sample ``first``: a normal with their exact moments
        mean, var = _early_moments(h, first, u.level_halfwidth)
        early = np.maximum(mean + math.sqrt(var) * z_early, 0.0)
        exact = past.start + past.length > h.cycles[first]
        sub = _Segments(
            *(
                getattr(past, f)[exact]
                for f in ("start", "length", "base_a", "base_b", "ia", "ib", "fs", "fe")
            )
        )
    la, lb = sub.levels(noise, first)
    expo = early + np.sum(_exposure(sub.length[:, None], la, lb), axis=0)
    x = wm.clearance_after(x0, factor * expo)
    needed = wm.exposure_between(x, th) / factor
    left = _crossing(p.future, needed, noise, first)
    health = health_index(x, x0, th)
    cq, rq, hq = _quantiles(np.stack((x, left, health)), (0.05, 0.5, 0.95))
    return LifeDistribution(
        deterministic=det,
        clearance_p05=float(cq[0]),
        clearance_p50=float(cq[1]),
        clearance_p95=float(cq[2]),
        remaining_p05=float(rq[0]),
        remaining_p50=float(rq[1]),
        remaining_p95=float(rq[2]),
        health_p05=float(hq[0]),
        health_p50=float(hq[1]),
        health_p95=float(hq[2]),
        probability_failed=float(np.mean(x >= th)),
        uncertainty=u,
    )


# ------------------------------------------------------------------------ fleet
@dataclass(frozen=True, slots=True, eq=False)
class FleetRemainingLife:
    """Result of :func:`fleet_remaining_life` (one entry per valve).

    Attributes
    ----------
    remaining_flight_cycles : ndarray of int64
        Whole flight cycles left, never negative; -1 for a valve with no sample.
        [flight cycles]
    remaining_flight_cycles_exact : ndarray
        The same as real numbers; NaN for a valve with no sample. [flight cycles]
    clearance : ndarray
        Present clearance; NaN without samples. [m]
    erosion : ndarray
        Erosion since install; NaN without samples. [m]
    health : ndarray
        Health index; NaN without samples. [1]
    failed : ndarray of bool
        Clearance at or past the threshold.
    ranking : ndarray of intp
        Valve indices ordered by remaining cycles, fewest first (valves without
        samples last).
    threshold : float
        Failure clearance used. [m]
    """

    remaining_flight_cycles: npt.NDArray[np.int64]
    remaining_flight_cycles_exact: FloatArray
    clearance: FloatArray
    erosion: FloatArray
    health: FloatArray
    failed: npt.NDArray[np.bool_]
    ranking: npt.NDArray[np.intp]
    threshold: float


def _per_valve(name: str, value: npt.ArrayLike, n: int) -> FloatArray:
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
    if not np.all(np.isfinite(arr)):
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise InputRangeError(name, float(arr[i]), "finite values", f"valve #{i}")
    return arr


def fleet_remaining_life(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    offsets: npt.ArrayLike,
    *,
    install_cycles: npt.ArrayLike = 0.0,
    initial_clearance: npt.ArrayLike | None = None,
    as_of_cycles: npt.ArrayLike | None = None,
    scenario: Literal["hold", "schedule"] = "hold",
    flights_per_maintenance: float = 500,
    maintenances_per_level: float = 10,
    feedback: bool = False,
    threshold: float | None = None,
    depth_per_cycle: npt.ArrayLike | None = None,
    valve_ids: Sequence[str] | None = None,
) -> FleetRemainingLife:
    """Remaining life of many valves of one type at once (vectorised, no loop).

    Parameters
    ----------
    valve : ValveType or None
        Valve type shared by the fleet (``None`` with ``depth_per_cycle`` and
        ``threshold`` and ``initial_clearance`` given).
    cycles, levels : array_like
        All valves' samples, flat (CSR layout): valve ``v`` owns
        ``cycles[offsets[v]:offsets[v+1]]``, in any order within the valve.
        [flight cycles], [1]
    offsets : array_like of int
        ``V + 1`` non-decreasing offsets, from 0 to ``len(cycles)``.
    install_cycles : array_like, optional
        Count at install, per valve or one for all (default 0). [flight cycles]
    initial_clearance : array_like or None, optional
        Clearance at install, per valve or one; default the type's. [m]
    as_of_cycles : array_like or None, optional
        Count to forecast from, per valve, at or after the valve's last sample;
        default each valve's last sample. [flight cycles]
    scenario : {"hold", "schedule"}, optional
        As :func:`remaining_life` (default ``"hold"``).
    flights_per_maintenance, maintenances_per_level : float, optional
        :math:`M`, :math:`n_i` of the schedule.
    feedback : bool, optional
        Clearance feedback (eq 19), default False.
    threshold : float or None, optional
        Failure clearance; default the type's. [m]
    depth_per_cycle : array_like or None, optional
        :math:`k` per valve or one; default the type's rate at each valve's
        initial clearance (:func:`valve_depth_per_cycle`, the table elsewhere).
        [m per flight cycle]
    valve_ids : sequence of str, optional
        Valve identifiers for error messages.

    Returns
    -------
    FleetRemainingLife
        Per-valve answers and the ranking.

    Raises
    ------
    InputRangeError
        For malformed offsets, non-finite values, levels out of range, a sample
        before its valve's install count, two samples of a valve at one count with
        different levels, or an as-of count before a valve's last sample; the
        message names the valve and sample.

    Notes
    -----
    Same closed forms as :func:`remaining_life`, evaluated for all samples with
    array operations (a sort, segment sums by ``np.add.reduceat`` and a
    valves-by-steps matrix for the schedule).
    """
    scenario_s = _check_scenario(scenario)
    if scenario_s == "future":
        raise InputRangeError("scenario", scenario, "'hold' or 'schedule' for a fleet")
    c = _array("cycles", cycles)
    lv = _array("levels", levels)
    off = np.asarray(offsets).reshape(-1)
    if off.size < 1 or not np.issubdtype(off.dtype, np.integer):
        raise InputRangeError("offsets", off.dtype, "an integer array of V + 1 offsets")
    off = off.astype(np.intp)
    n_valves = off.size - 1
    if (
        off[0] != 0
        or off[-1] != c.size
        or np.any(np.diff(off) < 0)
        or lv.shape != c.shape
    ):
        raise InputRangeError(
            "offsets",
            [int(off[0]), int(off[-1])],
            f"non-decreasing from 0 to len(cycles) = {c.size}, levels as long",
        )

    def name(v: int) -> str:
        return f"valve {valve_ids[v]!r}" if valve_ids is not None else f"valve #{v}"

    counts = np.diff(off)
    owner = np.repeat(np.arange(n_valves), counts)
    bad = ~np.isfinite(c) | ~np.isfinite(lv) | (lv < MIN_LEVEL) | (lv > MAX_LEVEL)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputRangeError(
            "levels" if np.isfinite(c[i]) else "cycles",
            float(lv[i]) if np.isfinite(c[i]) else float(c[i]),
            "finite cycles and levels from -2 to 12",
            f"{name(int(owner[i]))}, sample #{i - int(off[owner[i]])}",
        )
    install = _per_valve("install_cycles", install_cycles, n_valves)
    early = c < install[owner]
    if early.any():
        i = int(np.flatnonzero(early)[0])
        raise InputRangeError(
            "cycles",
            float(c[i]),
            f">= install_cycles = {install[owner[i]]:g}",
            f"{name(int(owner[i]))}, sample #{i - int(off[owner[i]])} precedes install",
        )
    order = np.lexsort((c, owner))
    c, lv = c[order], lv[order]
    same_valve = owner[1:] == owner[:-1]
    dc = np.diff(c)
    clash = same_valve & (dc == 0.0) & (np.diff(lv) != 0.0)
    if clash.any():
        j = int(np.flatnonzero(clash)[0])
        v = int(owner[j])
        raise InputRangeError(
            "levels",
            [float(lv[j]), float(lv[j + 1])],
            "one level per flight-cycle count",
            f"{name(v)}: samples #{int(order[j]) - int(off[v])} and "
            f"#{int(order[j + 1]) - int(off[v])} are both at {c[j]:g} flight cycles",
        )
    has = counts > 0
    safe_first = np.minimum(off[:-1], max(c.size - 1, 0))
    safe_last = np.clip(off[1:] - 1, 0, max(c.size - 1, 0))
    if c.size:
        c_first = np.where(has, c[safe_first], np.nan)
        l_first = np.where(has, lv[safe_first], np.nan)
        c_last = np.where(has, c[safe_last], np.nan)
        l_last = np.where(has, lv[safe_last], np.nan)
    else:
        c_first = l_first = c_last = l_last = np.full(n_valves, np.nan)
    if as_of_cycles is None:
        as_of = np.where(has, c_last, install)
    else:
        as_of = _per_valve("as_of_cycles", as_of_cycles, n_valves)
        behind = has & (as_of < c_last)
        if behind.any():
            v = int(np.flatnonzero(behind)[0])
            raise InputRangeError(
                "as_of_cycles",
                float(as_of[v]),
                f">= the last sample's count ({c_last[v]:g})",
                name(v),
            )
    if valve is None and initial_clearance is None:
        raise InputRangeError("initial_clearance", None, "a clearance or a valve")
    if initial_clearance is None:
        assert valve is not None
        x0 = _per_valve("initial_clearance", valve.pilot.initial_clearance, n_valves)
    else:
        x0 = _per_valve("initial_clearance", initial_clearance, n_valves)
    th = _threshold(valve, threshold)
    period = _period(flights_per_maintenance, maintenances_per_level)

    # exposure: between consecutive samples of a valve, before the first, after last
    pair = np.zeros(c.size)
    if c.size > 1:
        pair[:-1] = np.where(same_valve, _exposure(dc, lv[:-1], lv[1:]), 0.0)
    between = np.bincount(owner, weights=pair, minlength=n_valves)
    rate_first = np.exp2(np.nan_to_num(l_first) - 6.0)
    onesl = np.exp2(np.nan_to_num(l_last) - 6.0)
    expo = between + (np.nan_to_num(c_first) - install) * rate_first
    expo = np.where(has, expo + (as_of - np.nan_to_num(c_last)) * onesl, 0.0)

    if feedback:
        if depth_per_cycle is not None:
            raise InputRangeError(
                "depth_per_cycle",
                "given",
                "None when feedback=True (the table is used)",
            )
        wm = wear_map(valve, feedback=True)
        x = wm.clearance_after(x0, expo)
        needed = wm.exposure_between(x, th)
    else:
        if depth_per_cycle is None:
            assert valve is not None
            nominal = valve.pilot.initial_clearance
            w = valve.wear
            if np.all(x0 == nominal):
                k = np.full(n_valves, valve_depth_per_cycle(valve))
            else:
                table = dynamic_rate_table(valve)
                k = w.erosion_time_per_flight * table(x0) / w.eroded_density
        else:
            k = _per_valve("depth_per_cycle", depth_per_cycle, n_valves)
            if np.any(k <= 0.0):
                raise InputRangeError("depth_per_cycle", "<= 0", "values > 0 [m]")
        x = x0 + k * expo
        needed = (th - x) / k

    if scenario_s == "hold":
        left = needed / onesl
    else:
        steps = int(max(1, math.ceil(MAX_LEVEL - MIN_LEVEL))) + 1
        since = np.maximum(as_of - np.nan_to_num(c_last), 0.0)
        j0 = np.floor(since / period)
        into = since - j0 * period
        step = np.arange(steps)[None, :]
        cap = np.maximum(MAX_LEVEL, np.nan_to_num(l_last))[:, None]
        lvl = np.minimum(np.nan_to_num(l_last)[:, None] + j0[:, None] + step, cap)
        length = np.full((n_valves, steps), period)
        length[:, 0] = period - into
        length[:, -1] = np.inf
        rate = np.exp2(lvl - 6.0)
        expo_steps = length[:, :-1] * rate[:, :-1]
        cum = np.cumsum(expo_steps, axis=1)
        idx = np.sum(cum < needed[:, None], axis=1)
        before = np.concatenate((np.zeros((n_valves, 1)), cum), axis=1)
        len_before = np.concatenate(
            (np.zeros((n_valves, 1)), np.cumsum(length[:, :-1], axis=1)), axis=1
        )
        rows = np.arange(n_valves)
        left = len_before[rows, idx] + (needed - before[rows, idx]) / rate[rows, idx]
    left = np.where(needed <= 0.0, 0.0, left)
    left = np.where(has, left, np.nan)
    x = np.where(has, x, np.nan)
    whole = np.where(has, np.floor(np.nan_to_num(left)), -1).astype(np.int64)
    health = np.where(has, health_index(np.nan_to_num(x), x0, th), np.nan)
    return FleetRemainingLife(
        remaining_flight_cycles=whole,
        remaining_flight_cycles_exact=left,
        clearance=x,
        erosion=x - x0,
        health=health,
        failed=has & (x >= th),
        ranking=np.argsort(left, kind="stable").astype(np.intp),
        threshold=th,
    )
