"""Measurement models of a valve type: what a bench, BITE or teardown would read.

A measurement of a valve in service (a teardown clearance, a bench
pressure-current test, a step response, the pilot's quiescent flow, a BITE brake
pressure) is predicted from the valve's clearance with the engine's own solvers:

- ``clearance_um``: the clearance itself (teardown inspection, as found);
- ``dead_zone_ma``: dead zone of the quasi-static pressure-current characteristic
  (:func:`engine.dynamics.static_characteristic`,
  :func:`engine.metrics.static_metrics`);
- ``brake_pressure_mpa``: settled brake pressure at a stated current, rising branch
  (steady state, the same solver);
- ``quiescent_flow_lpm``: pilot-stage flow at null current, the two fixed orifices
  at the blocked-load nozzle pressures of the centred flapper
  (:func:`engine.orifice.orifice_flow`), at a stated supply pressure;
- ``rise_time_ms``, ``fall_time_ms``: 10-90 % times of the rated-current pulse
  (:func:`engine.metrics.pulse_metrics`).

:func:`measurement_table` evaluates every observable once per type on a clearance
grid, for the nominal type and for ``n_unit`` perturbed units (the unit-to-unit
parameter tolerance, :func:`unit_parameter_draws`); on the same units it evaluates
eq 24 (the unit's own threshold), so that a measurement that moves the posterior
over units also moves the threshold. The result, a frozen
:class:`MeasurementTable`, is stored with the type (:meth:`MeasurementTable.to_dict`).
Values are in the unit the kind's name states (``brake_pressure_mpa`` in MPa);
clearances and thresholds are SI (m). See ``docs/model.md``, "Measurements and
assimilation".
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.stats import norm, qmc

from engine import static_characteristic
from engine.acceptance import acceptance_limits, screen
from engine.commands import CurrentCommand
from engine.duty import wear_path
from engine.dynamics import simulate, simulate_batch
from engine.exceptions import InputRangeError
from engine.metrics import StepMetrics, static_metrics, step_metrics
from engine.model import Gaps
from engine.orifice import orifice_flow
from engine.parameters import (
    PARAMETER_RANGES,
    UnitTolerances,
    ValveType,
    with_overrides,
)
from engine.quasi_static import StaticCharacteristic
from engine.threshold import cached_failure_threshold
from engine.threshold_distribution import DEFAULT_N_UNIT, DEFAULT_SEED, fast_threshold
from engine.units import MEGAPASCAL, MICROMETRE, MILLIAMPERE, MILLISECOND

__all__ = [
    "DEFAULT_SIGMA",
    "KINDS",
    "TABLE_FORMAT",
    "TOLERANCED_PARAMETERS",
    "MeasurementTable",
    "ObservableTable",
    "measure_unit",
    "measurement_table",
    "unit_parameter_draws",
]

FloatArray = npt.NDArray[np.float64]

KINDS = (
    "clearance_um",
    "dead_zone_ma",
    "brake_pressure_mpa",
    "quiescent_flow_lpm",
    "rise_time_ms",
    "fall_time_ms",
)
"""The measurement kinds; the unit of the value is in the name."""

DEFAULT_SIGMA: Mapping[str, float] = {
    "clearance_um": 0.5,
    "dead_zone_ma": 0.05,
    "brake_pressure_mpa": 0.1,
    "quiescent_flow_lpm": 0.005,
    "rise_time_ms": 1.0,
    "fall_time_ms": 1.0,
}
"""Default measurement standard deviation of each kind, in the kind's unit."""

TOLERANCED_PARAMETERS = (  # the first version's units; now the type's tolerances
    "torque_motor.torque_constant",
    "torque_motor.spring_tube_stiffness",
    "pilot.nozzle_discharge_coefficient",
    "pilot.fixed_orifice_conductance",
    "pilot.nozzle_area",
    "spool.spring_preload",
    "spool.control_area",
    "spool.feedback_area",
    "spool.spring_stiffness",
    "spool.overlap",
)
"""Parameters of the first version's units (format 1 tables).

New tables draw the type's own :class:`engine.parameters.UnitTolerances`."""

_FLOORS = {
    "dead_zone_ma": 0.01,
    "brake_pressure_mpa": 0.01,
    "quiescent_flow_lpm": 0.0005,
    "rise_time_ms": 0.2,
    "fall_time_ms": 0.2,
}
_LPM = 1e-3 / 60.0  # one litre per minute in m³/s
_DEFAULT_CURRENTS_MA = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0)


TABLE_FORMAT = 2
"""Version of :meth:`MeasurementTable.to_dict`'s form (1: the first version)."""
_TRUNCATED_NORMAL_SD = 0.986580  # sd of a standard normal truncated at +-3


def _tolerances(valve: ValveType, tolerance: float | None) -> UnitTolerances:
    tol = valve.tolerances
    if tolerance is None:
        return tol
    if not (math.isfinite(tolerance) and 0.0 <= tolerance <= 0.2):
        raise InputRangeError("tolerance", tolerance, "0 <= tolerance <= 0.2")
    return UnitTolerances(tol.parameters, float(tolerance), tol.shape)


def _unit_deviations(n_unit: int, tol: UnitTolerances, seed: int) -> FloatArray:
    """Relative parameter deviations of the units, units x parameters: the unit
    draws of the type's threshold distribution (the first ``n_unit`` of its
    unit-to-unit Sobol stream, the columns of its first calibration row)."""
    d = len(tol.parameters)
    _cal, ss_unit = np.random.SeedSequence(int(seed)).spawn(2)
    with warnings.catch_warnings():
        # a count that is not a power of 2 loses Sobol's balance, not its validity
        warnings.simplefilter("ignore", UserWarning)
        gen = qmc.Sobol(d, scramble=True, seed=np.random.default_rng(ss_unit))
        u = np.asarray(gen.random(n_unit), dtype=np.float64)
    if tol.shape == "uniform":
        out: FloatArray = tol.relative * (2.0 * u - 1.0)
    else:
        z = np.clip(norm.ppf(np.clip(u, 1e-12, 1 - 1e-12)), -3.0, 3.0)
        out = 0.5 * tol.relative * z
    return out


def _apply(valve: ValveType, names: Sequence[str], rel: FloatArray) -> ValveType:
    """The type with each named parameter times ``1 + rel`` (kept within
    :data:`engine.parameters.PARAMETER_RANGES`, as the threshold distribution)."""
    overrides: dict[str, float | None] = {}
    for name, r in zip(names, rel, strict=True):
        comp, attr = name.split(".")
        v = float(getattr(getattr(valve, comp), attr)) * (1.0 + float(r))
        rng = PARAMETER_RANGES.get(name)
        if rng is not None and not rng.contains(v):
            v = min(max(v, rng.low * (1 + 1e-9) if rng.low_open else rng.low), rng.high)
        overrides[name] = v
    return with_overrides(valve, overrides)


def unit_parameter_draws(
    valve: ValveType,
    n_unit: int = DEFAULT_N_UNIT,
    *,
    tolerance: float | None = None,
    seed: int = DEFAULT_SEED,
) -> tuple[ValveType, ...]:
    """Draw perturbed units of a type: its threshold distribution's unit draws.

    Parameters
    ----------
    valve : ValveType
        The nominal type; its ``tolerances`` (:class:`engine.parameters.
        UnitTolerances`) say which parameters vary, by how much and in what shape.
    n_unit : int, optional
        Number of units, 2 to 1000 (default 16, the threshold distribution's
        units per calibration draw).
    tolerance : float or None, optional
        Relative half-width replacing the type's (0 to 0.2); default the type's
        (``tolerances.relative``, ±5 % on the presets). [1]
    seed : int, optional
        Seed of the scrambled Sobol points (default that of
        :func:`engine.threshold_distribution.threshold_distribution`).

    Returns
    -------
    tuple of ValveType
        The units: the type with each toleranced parameter times ``1 + u``, the
        first ``n_unit`` draws of the unit-to-unit stream of
        :func:`engine.threshold_distribution.draw_valves` with the same seed
        (uniform ``r(2v - 1)`` or normal ``(r/2)Φ⁻¹(v)`` clipped at ±3 sigma)
        that pass the type's acceptance test (:mod:`engine.acceptance`), on
        the type's calibrated values rather than a calibration draw.

    Raises
    ------
    InputRangeError
        On a bad count or tolerance.
    """
    if (
        isinstance(n_unit, bool)
        or not isinstance(n_unit, int)
        or not 2 <= n_unit <= 1000
    ):
        raise InputRangeError("n_unit", n_unit, "an integer 2 to 1000")
    return _accepted(valve, n_unit, _tolerances(valve, tolerance), seed)[0]


_ROUNDS = 6  # candidates screened for a table's units: at most 6 per unit


def _accepted(
    valve: ValveType, n_unit: int, tol: UnitTolerances, seed: int
) -> tuple[tuple[ValveType, ...], FloatArray]:
    """The first ``n_unit`` units of the unit-to-unit stream that pass the
    type's acceptance test on its calibrated values, and their deviations
    (rejection sampling in stream order; the whole stream's first ``n_unit``
    when the type tests nothing)."""
    if not valve.acceptance.tested:
        rel = _unit_deviations(n_unit, tol, seed)
        return tuple(_apply(valve, tol.parameters, row) for row in rel), rel
    limits = acceptance_limits(valve)
    rel = _unit_deviations(_ROUNDS * n_unit, tol, seed)
    units: list[ValveType] = []
    keep: list[int] = []
    for k, row in enumerate(rel):
        unit = _apply(valve, tol.parameters, row)
        if screen((unit, limits)):
            units.append(unit)
            keep.append(k)
            if len(units) == n_unit:
                return tuple(units), rel[keep]
    raise InputRangeError(
        "acceptance",
        f"{len(units)} of {rel.shape[0]} units pass",
        f"an acceptance test that {n_unit} of the first {rel.shape[0]} units pass",
    )


@dataclass(frozen=True, slots=True)
class _Reading:
    dead_zone_ma: float
    pressures_mpa: tuple[float, ...]
    quiescent_lpm: tuple[float, ...]
    rise_ms: float
    fall_ms: float
    pulse: StepMetrics


def _read(
    valve: ValveType,
    clearance: float | Gaps,
    currents_ma: Sequence[float],
    supplies_mpa: Sequence[float],
    pulse: StepMetrics | None = None,
) -> _Reading:
    """Every observable of one unit at one clearance, or at both nozzle gaps
    (model.md, measurements); ``pulse``: its :func:`_pulse`, if computed
    already (:func:`_pulses`)."""
    rated = valve.supply.rated_current
    cur = np.linspace(0.0, rated, 601)
    # the rising branch gives the dead zone and the pressures (no falling sweep)
    sc = static_characteristic(valve, cur, clearance=clearance, falling=False)
    dead = _dead_zone(valve, sc)
    pressures = tuple(
        float(np.interp(c * MILLIAMPERE, cur, sc.rising)) / MEGAPASCAL
        for c in currents_ma
    )
    flows = [_quiescent(valve, clearance, ps) for ps in supplies_mpa]
    pm = _pulse(valve, clearance) if pulse is None else pulse
    fall = math.nan if pm.fall_time is None else pm.fall_time / MILLISECOND
    return _Reading(
        dead_zone_ma=dead / MILLIAMPERE,
        pressures_mpa=pressures,
        quiescent_lpm=tuple(flows),
        rise_ms=pm.rise_time / MILLISECOND,
        fall_ms=fall,
        pulse=pm,
    )


_PULSE_SPACING = 2e-4  # s between the pulse's output points


def _pulse(valve: ValveType, clearance: float | Gaps) -> StepMetrics:
    """The rated-current pulse of :func:`engine.metrics.pulse_metrics` (0.2 s on,
    0.2 s off, the same tolerances), its rise and fall times from output points
    0.2 ms apart instead of 20 µs: the integrator's steps do not depend on the
    output times, and the 10-90 % crossings move by at most 0.0017 ms (the
    presets' tables, 20 units x 17 clearances), a hundredth of their
    0.2 ms solver floor; the simulation costs a quarter less."""
    width = 0.2
    command = CurrentCommand.square_wave(valve.supply.rated_current, width)
    res = simulate(
        valve,
        command,
        2.0 * width,
        clearance=clearance,
        rtol=1e-4,
        atol=1e-4,
        points=round(2.0 * width / _PULSE_SPACING) + 1,
    )
    return step_metrics(
        res, desired_pressure=valve.supply.rated_pressure, on=0.0, off=width
    )


def _pulses(problems: Sequence[tuple[ValveType, float | Gaps]]) -> list[StepMetrics]:
    """:func:`_pulse` of many units and clearances, in one compiled call per rated
    current (:func:`engine.dynamics.simulate_batch`, on every core); each the
    same as :func:`_pulse`'s."""
    width = 0.2
    out: list[StepMetrics | None] = [None] * len(problems)
    groups: dict[float, list[int]] = {}
    for k, (v, _) in enumerate(problems):
        groups.setdefault(v.supply.rated_current, []).append(k)
    for current, index in groups.items():
        runs = simulate_batch(
            [problems[k] for k in index],
            CurrentCommand.square_wave(current, width),
            2.0 * width,
            rtol=1e-4,
            atol=1e-4,
            points=round(2.0 * width / _PULSE_SPACING) + 1,
        )
        for k, res in zip(index, runs, strict=True):
            out[k] = step_metrics(
                res,
                desired_pressure=problems[k][0].supply.rated_pressure,
                on=0.0,
                off=width,
            )
    return [pm for pm in out if pm is not None]


def _dead_zone(valve: ValveType, sc: StaticCharacteristic) -> float:
    """Dead zone of a characteristic's rising branch (``static_metrics``'s). [A]"""
    return static_metrics(
        sc,
        desired_pressure=valve.supply.rated_pressure,
        return_pressure=valve.supply.return_pressure,
    ).dead_zone


def measure_unit(
    valve: ValveType,
    clearance: float | Gaps,
    kind: str,
    *,
    current_ma: float | None = None,
    supply_pressure_mpa: float | None = None,
) -> float:
    """Simulate one measurement of a unit directly (no table).

    Parameters
    ----------
    valve : ValveType
        The unit (a type, or a perturbed unit of it).
    clearance : float or tuple of float
        Its present zero-position clearance, or both nozzle gaps (a per-nozzle
        type's; ``clearance_um`` is then their mean). [m]
    kind : str
        One of :data:`KINDS`.
    current_ma : float or None, optional
        ``brake_pressure_mpa`` only: the held current. [mA]
    supply_pressure_mpa : float or None, optional
        ``quiescent_flow_lpm`` only: the supply pressure (default the type's). [MPa]

    Returns
    -------
    float
        The value, in the unit of the kind's name.

    Raises
    ------
    InputRangeError
        On an unknown kind or a missing condition.
    """
    if kind == "clearance_um":
        return float(np.mean(clearance)) / MICROMETRE
    if kind == "brake_pressure_mpa" and current_ma is None:
        raise InputRangeError("current_ma", None, "a current for brake_pressure_mpa")
    if kind not in KINDS:
        raise InputRangeError("kind", kind, f"one of {', '.join(KINDS)}")
    if kind in ("dead_zone_ma", "brake_pressure_mpa"):
        rated = valve.supply.rated_current
        cur = np.linspace(0.0, rated, 601)
        sc = static_characteristic(valve, cur, clearance=clearance)
        if kind == "brake_pressure_mpa":
            assert current_ma is not None
            top = max(rated, current_ma * MILLIAMPERE)
            if top > rated:
                cur = np.linspace(0.0, top, 601)
                sc = static_characteristic(valve, cur, clearance=clearance)
            return (
                float(np.interp(current_ma * MILLIAMPERE, cur, sc.rising)) / MEGAPASCAL
            )
        sm = static_metrics(
            sc,
            desired_pressure=valve.supply.rated_pressure,
            return_pressure=valve.supply.return_pressure,
        )
        return sm.dead_zone / MILLIAMPERE
    if kind == "quiescent_flow_lpm":
        ps = (
            valve.supply.supply_pressure / MEGAPASCAL
            if supply_pressure_mpa is None
            else supply_pressure_mpa
        )
        return _quiescent(valve, clearance, ps)
    pm = _pulse(valve, clearance)
    if kind == "rise_time_ms":
        return pm.rise_time / MILLISECOND
    return math.nan if pm.fall_time is None else pm.fall_time / MILLISECOND


def _quiescent(valve: ValveType, clearance: float | Gaps, supply_mpa: float) -> float:
    """Pilot-stage flow at null current, in L/min.

    Both fixed orifices at the blocked-load nozzle pressures of the centred
    flapper, :math:`P_{j} = P_r + (P_h - P_r) C_j^2A_j^2/(C_j^2A_j^2 +
    (C_p \\pi d_N x_{d0j})^2)` (model.md sec 2.1; what
    ``engine.dynamics.settled_state`` gives at 0 mA with equal gaps), each
    nozzle at its own gap.
    """
    pilot = valve.pilot
    ph = supply_mpa * MEGAPASCAL
    pr = valve.supply.return_pressure
    cj2 = pilot.fixed_orifice_conductance**2
    curtain = pilot.nozzle_discharge_coefficient * math.pi * pilot.nozzle_diameter
    gaps: Gaps = (
        (clearance, clearance) if isinstance(clearance, int | float) else clearance
    )
    q = 0.0
    for gap in gaps:
        pj = pr + (ph - pr) * cj2 / (cj2 + (curtain * gap) ** 2)
        q += float(
            orifice_flow(pilot.fixed_orifice_conductance, ph - pj, valve.oil.density)
        )
    return q / _LPM


@dataclass(frozen=True, slots=True, eq=False)
class ObservableTable:
    """One measurement kind at one condition, tabulated over clearance.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    current_ma : float or None
        ``brake_pressure_mpa``: the held current; rise and fall times: the rated
        current (the pulse's amplitude). [mA]
    supply_pressure_mpa : float or None
        ``quiescent_flow_lpm``: the supply pressure. [MPa]
    nominal : ndarray, shape (n_clearance,)
        Predicted value of the nominal type at each grid clearance, in the kind's
        unit.
    units : ndarray, shape (n_unit, n_clearance)
        Predicted value of each perturbed unit, in the kind's unit.
    model_error : ndarray, shape (n_clearance,)
        Standard deviation of the prediction over the units, combined with the
        solver floor, in the kind's unit.
    residual : ndarray, shape (n_clearance,)
        Model error left once the unit is known (the unit ensemble's Gaussian
        covers the rest): a tenth of the unit spread combined with the solver
        floor, in the kind's unit.
    """

    kind: str
    current_ma: float | None
    supply_pressure_mpa: float | None
    nominal: FloatArray
    units: FloatArray
    model_error: FloatArray
    residual: FloatArray

    @property
    def low(self) -> float:
        """Smallest value the model gives over the grid and the units (kind's unit)."""
        return float(np.nanmin(np.minimum(self.units.min(axis=0), self.nominal)))

    @property
    def high(self) -> float:
        """Largest value the model gives over the grid and the units (kind's unit)."""
        return float(np.nanmax(np.maximum(self.units.max(axis=0), self.nominal)))

    def to_dict(self) -> dict[str, Any]:
        """Serialise to plain JSON types.

        Returns
        -------
        dict
            The fields, arrays as lists.
        """
        return {
            "kind": self.kind,
            "current_ma": self.current_ma,
            "supply_pressure_mpa": self.supply_pressure_mpa,
            "nominal": self.nominal.tolist(),
            "units": self.units.tolist(),
            "model_error": self.model_error.tolist(),
            "residual": self.residual.tolist(),
        }


def _observable_from_dict(d: Mapping[str, Any]) -> ObservableTable:
    return ObservableTable(
        kind=str(d["kind"]),
        current_ma=None if d["current_ma"] is None else float(d["current_ma"]),
        supply_pressure_mpa=(
            None
            if d["supply_pressure_mpa"] is None
            else float(d["supply_pressure_mpa"])
        ),
        nominal=_frozen(d["nominal"]),
        units=_frozen(d["units"]),
        model_error=_frozen(d["model_error"]),
        residual=_frozen(d["residual"]),
    )


def _frozen(values: object) -> FloatArray:
    arr = np.array(values, dtype=np.float64)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, eq=False)
class MeasurementTable:
    """Measurement models of a valve type over its clearance (stored with the type).

    Attributes
    ----------
    valve_type : str
        Name of the type.
    clearances : ndarray
        Clearance grid, increasing, uniform. [m]
    observables : tuple of ObservableTable
        One table per kind and condition (``clearance_um`` needs none).
    unit_thresholds : ndarray, shape (n_unit,)
        Eq 24 threshold of each perturbed unit, evaluated on the grid. [m]
    nominal_threshold : float
        Eq 24 threshold of the nominal type on the grid. [m]
    rated_current_ma : float
        The type's rated current (rise and fall times are at it). [mA]
    tolerance : float
        Relative half-width of the unit parameter tolerance. [1]
    seed : int
        Seed of the unit draws.
    unit_deviations : ndarray, shape (n_unit, n_parameter)
        Relative deviation of each unit's toleranced parameters: the unit draws
        of the type's threshold distribution (:func:`unit_parameter_draws`). [1]
    parameters : tuple of str
        The toleranced parameters (the type's ``tolerances.parameters``;
        :data:`TOLERANCED_PARAMETERS` in a format 1 table).
    unit_shape : str
        Shape of the tolerance, ``"uniform"`` or ``"normal"`` (the type's
        ``tolerances.shape``).
    format : int
        Version of the stored form: 1, units of the first version (their own
        Latin hypercube on :data:`TOLERANCED_PARAMETERS`, grid thresholds); 2,
        the threshold distribution's unit draws and thresholds
        (:func:`engine.threshold_distribution.fast_threshold`).
    """

    valve_type: str
    clearances: FloatArray
    observables: tuple[ObservableTable, ...]
    unit_thresholds: FloatArray
    nominal_threshold: float
    rated_current_ma: float
    tolerance: float
    seed: int
    unit_deviations: FloatArray
    parameters: tuple[str, ...] = field(default=TOLERANCED_PARAMETERS)
    unit_shape: str = "uniform"
    format: int = TABLE_FORMAT

    @property
    def n_unit(self) -> int:
        """Number of perturbed units. [1]"""
        return int(self.unit_thresholds.size)

    @property
    def unit_sd(self) -> FloatArray:
        """Standard deviation of each parameter's relative deviation over units.

        Returns
        -------
        ndarray, shape (n_parameter,)
            ``t/√3`` for a uniform ``±t``, ``0.9866 t/2`` for the normal shape
            (sd ``t/2`` truncated at ±3 sigma). [1]
        """
        t = self.tolerance
        sd = (
            t / math.sqrt(3.0)
            if self.unit_shape == "uniform"
            else (0.5 * t * _TRUNCATED_NORMAL_SD)
        )
        return np.full(len(self.parameters), sd)

    def observable(
        self,
        kind: str,
        *,
        current_ma: float | None = None,
        supply_pressure_mpa: float | None = None,
    ) -> ObservableTable | None:
        """Find the table of a kind at a condition.

        Parameters
        ----------
        kind : str
            One of :data:`KINDS`.
        current_ma : float or None, optional
            Held current (``brake_pressure_mpa``: required; rise and fall times:
            the rated current or None). [mA]
        supply_pressure_mpa : float or None, optional
            Supply pressure (``quiescent_flow_lpm``; default the type's). [MPa]

        Returns
        -------
        ObservableTable or None
            The table; ``None`` for ``clearance_um`` (direct, no table).

        Raises
        ------
        InputRangeError
            If the kind is unknown or no table has that condition (the message
            lists those there are).
        """
        if kind not in KINDS:
            raise InputRangeError("kind", kind, f"one of {', '.join(KINDS)}")
        if kind == "clearance_um":
            return None
        have = [o for o in self.observables if o.kind == kind]
        if kind == "brake_pressure_mpa":
            if current_ma is None:
                raise InputRangeError(
                    "conditions.current_ma", None, "a current for brake_pressure_mpa"
                )
            for o in have:
                if o.current_ma is not None and abs(o.current_ma - current_ma) < 1e-6:
                    return o
            listed = ", ".join(f"{o.current_ma:g}" for o in have)
            raise InputRangeError(
                "conditions.current_ma",
                current_ma,
                f"a tabulated current of this type ({listed} mA)",
            )
        if kind == "quiescent_flow_lpm":
            if supply_pressure_mpa is None:
                return have[0]
            for o in have:
                p = o.supply_pressure_mpa
                if p is not None and abs(p - supply_pressure_mpa) < 1e-6:
                    return o
            listed = ", ".join(f"{o.supply_pressure_mpa:g}" for o in have)
            raise InputRangeError(
                "conditions.supply_pressure_mpa",
                supply_pressure_mpa,
                f"a tabulated supply pressure of this type ({listed} MPa)",
            )
        if current_ma is not None and abs(current_ma - self.rated_current_ma) > 1e-6:
            raise InputRangeError(
                "conditions.current_ma",
                current_ma,
                f"the rated current {self.rated_current_ma:g} mA (step response)",
            )
        return have[0]

    def in_range(
        self,
        kind: str,
        value: float,
        *,
        current_ma: float | None = None,
        supply_pressure_mpa: float | None = None,
    ) -> bool:
        """Tell whether a measured value is within what the model can give.

        Parameters
        ----------
        kind : str
            One of :data:`KINDS`.
        value : float
            The measured value, in the kind's unit.
        current_ma : float or None, optional
            Condition, as :meth:`observable`. [mA]
        supply_pressure_mpa : float or None, optional
            Condition, as :meth:`observable`. [MPa]

        Returns
        -------
        bool
            False when the value lies outside the model's range over the grid and
            the units, widened by three model errors (the value is then stored and
            flagged, never refused).

        Raises
        ------
        InputRangeError
            If the kind or condition has no table.
        """
        obs = self.observable(
            kind, current_ma=current_ma, supply_pressure_mpa=supply_pressure_mpa
        )
        if not math.isfinite(value):
            return False
        if obs is None:
            lo = float(self.clearances[0]) / MICROMETRE
            hi = float(self.clearances[-1]) / MICROMETRE
            return lo - 1.5 <= value <= hi + 1.5
        pad = 3.0 * float(np.nanmax(obs.model_error))
        return obs.low - pad <= value <= obs.high + pad

    def predict(
        self,
        kind: str,
        clearance: float | npt.ArrayLike,
        *,
        current_ma: float | None = None,
        supply_pressure_mpa: float | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Predict a kind's value of the nominal type and its model error.

        Parameters
        ----------
        kind : str
            One of :data:`KINDS`.
        clearance : float or array_like
            Clearance(s), clipped to the grid. [m]
        current_ma : float or None, optional
            Condition, as :meth:`observable`. [mA]
        supply_pressure_mpa : float or None, optional
            Condition, as :meth:`observable`. [MPa]

        Returns
        -------
        value : ndarray
            The prediction (kind's unit).
        model_error : ndarray
            Its standard deviation over the units (kind's unit).

        Raises
        ------
        InputRangeError
            If the kind or condition has no table.
        """
        obs = self.observable(
            kind, current_ma=current_ma, supply_pressure_mpa=supply_pressure_mpa
        )
        x = np.asarray(clearance, dtype=np.float64)
        if obs is None:
            return x / MICROMETRE, np.zeros_like(x)
        g = self.clearances
        return np.interp(x, g, obs.nominal), np.interp(x, g, obs.model_error)

    def to_dict(self) -> dict[str, Any]:
        """Serialise to plain JSON types (stored on the type's row).

        Returns
        -------
        dict
            Every field; arrays as lists; clearances and thresholds in m;
            ``format`` the version (:data:`TABLE_FORMAT`; :meth:`from_dict` reads
            format 1 too).
        """
        return {
            "valve_type": self.valve_type,
            "clearances": self.clearances.tolist(),
            "observables": [o.to_dict() for o in self.observables],
            "unit_thresholds": self.unit_thresholds.tolist(),
            "nominal_threshold": self.nominal_threshold,
            "rated_current_ma": self.rated_current_ma,
            "tolerance": self.tolerance,
            "seed": self.seed,
            "unit_deviations": self.unit_deviations.tolist(),
            "parameters": list(self.parameters),
            "unit_shape": self.unit_shape,
            "format": self.format,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MeasurementTable:
        """Rebuild a table from :meth:`to_dict` output.

        Parameters
        ----------
        data : mapping
            As :meth:`to_dict` gives.

        Returns
        -------
        MeasurementTable
            The table.

        Raises
        ------
        InputRangeError
            If the data is malformed.
        """
        try:
            return cls(
                valve_type=str(data["valve_type"]),
                clearances=_frozen(data["clearances"]),
                observables=tuple(
                    _observable_from_dict(o) for o in data["observables"]
                ),
                unit_thresholds=_frozen(data["unit_thresholds"]),
                nominal_threshold=float(data["nominal_threshold"]),
                rated_current_ma=float(data["rated_current_ma"]),
                tolerance=float(data["tolerance"]),
                seed=int(data["seed"]),
                unit_deviations=_frozen(data["unit_deviations"]),
                parameters=tuple(str(p) for p in data["parameters"]),
                # absent in format 1 (uniform units)
                unit_shape=str(data.get("unit_shape", "uniform")),
                format=int(data.get("format", 1)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputRangeError(
                "measurement_table", "malformed", "the output of to_dict()", str(exc)
            ) from None


def measurement_table(
    valve: ValveType,
    *,
    clearances: npt.ArrayLike | None = None,
    n_unit: int = DEFAULT_N_UNIT,
    tolerance: float | None = None,
    seed: int = DEFAULT_SEED,
    currents_ma: Sequence[float] = _DEFAULT_CURRENTS_MA,
    supply_pressures_mpa: Sequence[float] | None = None,
) -> MeasurementTable:
    """Compute the measurement models of a type (once per type; model.md).

    Parameters
    ----------
    valve : ValveType
        The type.
    clearances : array_like or None, optional
        Uniform clearance grid; default every 2 µm from 6 µm below to 26 µm above
        the initial clearance (44-76 µm for nfpsv-paper). It must contain the
        initial clearance (eq 24's reference). [m]
    n_unit : int, optional
        Perturbed units (default 16: the threshold distribution's first row).
    tolerance : float or None, optional
        Relative parameter tolerance of the units (default the type's). [1]
    seed : int, optional
        Seed of the unit draws (default the threshold distribution's).
    currents_ma : sequence of float, optional
        Currents at which ``brake_pressure_mpa`` is tabulated (default 10 to
        60 mA every 10 mA). [mA]
    supply_pressures_mpa : sequence of float or None, optional
        Supply pressures of ``quiescent_flow_lpm`` (default the type's). [MPa]

    Returns
    -------
    MeasurementTable
        The table.

    Raises
    ------
    InputRangeError
        On a bad grid, count or condition.
    IntegrationError
        If a simulation fails.

    Notes
    -----
    Every observable is computed for the nominal type and each unit of
    :func:`unit_parameter_draws` (the type's threshold-distribution unit draws)
    at every grid clearance: one quasi-static sweep (601 currents), one
    null-current settled state per supply pressure and one rated-current pulse
    (0.2 s on, 0.2 s off) each. Each unit's threshold is the threshold
    distribution's own eq 24 search
    (:func:`engine.threshold_distribution.fast_threshold`); the nominal one is
    :func:`engine.threshold.cached_failure_threshold`.
    """
    x0 = valve.pilot.initial_clearance
    if clearances is None:
        grid = x0 + MICROMETRE * np.arange(-6.0, 26.0 + 1e-9, 2.0)
    else:
        grid = np.asarray(clearances, dtype=np.float64)
        d = np.diff(grid)
        if grid.ndim != 1 or grid.size < 3 or np.any(d <= 0) or np.ptp(d) > 1e-12:
            raise InputRangeError("clearances", grid, "a uniform increasing grid")
    i0 = int(np.argmin(np.abs(grid - x0)))
    if abs(grid[i0] - x0) > 1e-12:
        raise InputRangeError("clearances", grid, "a grid containing the initial one")
    supplies = (
        (valve.supply.supply_pressure / MEGAPASCAL,)
        if supply_pressures_mpa is None
        else tuple(float(p) for p in supply_pressures_mpa)
    )
    currents = tuple(float(c) for c in currents_ma)
    tol = _tolerances(valve, tolerance)
    units, deviations = _accepted(valve, n_unit, tol, seed)
    # a per-nozzle type's grid is its mean gap, both gaps on the type's wear
    # path from the initial clearance (as its threshold and every answer)
    path = wear_path(valve)
    at: list[float | Gaps] = [
        float(x) if path is None else path[0](float(x)) for x in grid
    ]
    valves = (valve, *units)
    pulses = iter(_pulses([(v, x) for v in valves for x in at]))
    rows = []  # per valve (nominal first): readings per grid point
    for v in valves:
        rows.append([_read(v, x, currents, supplies, next(pulses)) for x in at])
    nominal_threshold = cached_failure_threshold(valve).clearance
    unit_thresholds = [fast_threshold(u)[0] for u in units]

    def build(
        kind: str, get: Any, cur: float | None, ps: float | None
    ) -> ObservableTable:
        values = np.array([[get(r) for r in readings] for readings in rows])
        nominal, per_unit = values[0], values[1:]
        spread = per_unit.std(axis=0, ddof=1)
        floor = _FLOORS[kind]
        return ObservableTable(
            kind=kind,
            current_ma=cur,
            supply_pressure_mpa=ps,
            nominal=_frozen(nominal),
            units=_frozen(per_unit),
            model_error=_frozen(np.hypot(spread, floor)),
            residual=_frozen(np.hypot(0.1 * spread, floor)),
        )

    rated_ma = valve.supply.rated_current / MILLIAMPERE
    obs = [build("dead_zone_ma", lambda r: r.dead_zone_ma, None, None)]
    for j, c in enumerate(currents):
        obs.append(
            build("brake_pressure_mpa", lambda r, j=j: r.pressures_mpa[j], c, None)
        )
    for j, p in enumerate(supplies):
        obs.append(
            build("quiescent_flow_lpm", lambda r, j=j: r.quiescent_lpm[j], None, p)
        )
    obs.append(build("rise_time_ms", lambda r: r.rise_ms, rated_ma, None))
    obs.append(build("fall_time_ms", lambda r: r.fall_ms, rated_ma, None))
    return MeasurementTable(
        valve_type=valve.name,
        clearances=_frozen(grid),
        observables=tuple(obs),
        unit_thresholds=_frozen(unit_thresholds),
        nominal_threshold=float(nominal_threshold),
        rated_current_ma=rated_ma,
        tolerance=float(tol.relative),
        seed=int(seed),
        unit_deviations=_frozen(deviations),
        parameters=tuple(tol.parameters),
        unit_shape=tol.shape,
    )
