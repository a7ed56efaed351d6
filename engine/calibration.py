"""Calibration of the parameters the paper does not give or gets wrong (model.md s. 2).

:func:`calibrate` fits the calibrated parameters of a valve type (by default
:math:`K_t, K_m, B_a, F_0, x_0, x_v^+, x_v^-`) with
:func:`scipy.optimize.least_squares` to weighted targets, in model.md's priority
order:

1. the eq 24 failure threshold (61 µm), through its governing criterion: the
   steady-state error of the pulse test at the target clearance must equal the
   criterion's limit (20 %); the report then runs the full threshold search;
2. rise time, fall time, overshoot and steady-state error of the 60 mA, 0.2 s
   pulse at the initial clearance (Table 2);
3. dead zone, hysteresis and linearity of the static characteristic (Table 2);
4. the flapper's settled and peak offset (Fig 12).

Each residual is ``weight * (achieved - value) / tolerance``. The targets are
*data*: a frozen :class:`CalibrationTargets`, loadable from a TOML or JSON file
(:meth:`CalibrationTargets.from_file`; example ``docs/calibration-targets.toml``)
whose keys carry their units, so users can fit their own bench data.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle
   Flapper Pressure Servo Valve Used in Aircraft Brake System", Table 2, Fig 12,
   sec 4.2.1.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from engine.commands import CurrentCommand
from engine.duty import symmetric_erosion
from engine.dynamics import held_state, simulate
from engine.exceptions import InputRangeError
from engine.metrics import pulse_metrics, step_metrics, valve_static_metrics
from engine.parameters import ValveType, override_names, with_overrides
from engine.threshold import FailureCriteria, failure_threshold
from engine.units import MICROMETRE, MILLIAMPERE, MILLISECOND, PERCENT

__all__ = [
    "DEFAULT_BOUNDS",
    "DEFAULT_PARAMETERS",
    "EXPERIMENT_TARGETS",
    "MID_STEP",
    "STEEL_PARAMETERS",
    "CalibrationReport",
    "CalibrationTargets",
    "ParameterCovariance",
    "Target",
    "TargetResult",
    "calibrate",
    "evaluate_targets",
    "first_missed",
    "mid_step_metrics",
    "parameter_covariance",
]

FloatArray = npt.NDArray[np.float64]

DEFAULT_PARAMETERS = (
    "torque_motor.torque_constant",
    "torque_motor.magnetic_stiffness",
    "torque_motor.armature_damping",
    "spool.spring_preload",
    "spool.overlap",
    "spool.stroke_positive",
    "spool.stroke_negative",
)
"""Parameters fitted by default (dotted names of :func:`with_overrides`)."""

STEEL_PARAMETERS = (
    "torque_motor.torque_constant",
    "spool.spring_preload",
    "spool.overlap",
    "spool.stroke_positive",
    "spool.stroke_negative",
)
"""Parameters fitted for the ``nfpsv-steel`` preset (model.md section 5).

Each lands inside its search bound (:data:`DEFAULT_BOUNDS`), none on it:
:math:`K_t` 0.418 in 0.1-1.5 N m/A, :math:`F_0` 2.76 in 0.1-10 N, :math:`x_0`
5.30 in 5-80 µm (a servo valve's lap: the spool feedback spring carries most of
the hysteresis), :math:`x_v^+` 85.6 and :math:`x_v^-` 83.8 in 50-300 µm.
"""

DEFAULT_BOUNDS: Mapping[str, tuple[float, float]] = MappingProxyType(
    {
        "torque_motor.torque_constant": (0.1, 1.5),
        "torque_motor.magnetic_stiffness": (0.1, 16.0),
        "torque_motor.armature_damping": (1e-4, 2.6e-3),
        "spool.spring_preload": (0.1, 10.0),
        "spool.overlap": (5e-6, 80e-6),
        "spool.stroke_positive": (50e-6, 300e-6),
        "spool.stroke_negative": (50e-6, 300e-6),
    }
)
"""Search bounds of the default parameters, by dotted name (SI).

The armature damping is capped at a damping ratio of about 0.7 of the armature with
its pressure-feedback stiffness,
B_a <= 0.7 * 2 * sqrt(29 N m/rad * 1.2e-7 kg m^2) = 2.6e-3 N m s/rad: Fig 12's
flapper "fluctuates up and down" before it settles, so it is underdamped.
"""

_RTOL = 1e-6
"""Integrator tolerance (rtol = atol) of the calibration's simulations."""

_DIFF_STEP = 5e-3
"""Relative finite-difference step of the least-squares Jacobian (log space)."""

# file key -> (field name, factor from the file's unit to SI)
_KEYS: Mapping[str, tuple[str, float]] = MappingProxyType(
    {
        "threshold_clearance_um": ("threshold_clearance", MICROMETRE),
        "rise_time_ms": ("rise_time", MILLISECOND),
        "fall_time_ms": ("fall_time", MILLISECOND),
        "overshoot_pct": ("overshoot", PERCENT),
        "steady_state_error_pct": ("steady_state_error", PERCENT),
        "dead_zone_ma": ("dead_zone", MILLIAMPERE),
        "hysteresis_pct": ("hysteresis", PERCENT),
        "linearity_pct": ("linearity", PERCENT),
        "flapper_steady_um": ("flapper_steady", MICROMETRE),
        "flapper_peak_um": ("flapper_peak", MICROMETRE),
        "mid_step_rise_time_ms": ("mid_step_rise_time", MILLISECOND),
        "mid_step_overshoot_pct": ("mid_step_overshoot", PERCENT),
    }
)


@dataclass(frozen=True, slots=True)
class Target:
    """One calibration target.

    Attributes
    ----------
    value : float
        Target value (SI). [unit of the metric]
    tolerance : float
        Scale of an acceptable miss, > 0 (SI). [unit of the metric]
    weight : float
        Priority weight, >= 0 (0 reports the target without fitting it). [1]
    """

    value: float
    tolerance: float
    weight: float

    def __post_init__(self) -> None:
        for name in ("value", "tolerance", "weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise InputRangeError(name, v, "a finite number")
            if not math.isfinite(v):
                raise InputRangeError(name, v, "a finite number")
        if self.tolerance <= 0.0:
            raise InputRangeError("tolerance", self.tolerance, "tolerance > 0")
        if self.weight < 0.0:
            raise InputRangeError("weight", self.weight, "weight >= 0")


@dataclass(frozen=True, slots=True)
class CalibrationTargets:
    """Calibration targets (defaults: the paper, model.md section 2, in SI).

    Attributes
    ----------
    threshold_clearance : Target
        Eq 24 failure threshold, 61 µm. [m]
    rise_time, fall_time : Target
        10-90 % rise and fall time of the pulse test, 44 and 45 ms. [s]
    overshoot, steady_state_error : Target
        Of the pulse test, both 0. [1]
    dead_zone : Target
        3.2 mA. [A]
    hysteresis, linearity : Target
        2 % and 2.8 %. [1]
    flapper_steady, flapper_peak : Target
        Fig 12: 14 and 24 µm. [m]
    mid_step_rise_time : Target
        10-90 % rise time of the 25 -> 35 mA step from the valve settled at
        25 mA (:func:`mid_step_metrics`). Not in the paper: weight 0 (reported)
        until a bench measures it. [s]
    mid_step_overshoot : Target
        The larger overshoot of the 25 -> 35 and 35 -> 25 mA steps, as a fraction
        of the pressure change; the brake-valve requirement is at most 10 %.
        Weight 0 (reported) until measured. [1]
    parameters : tuple of str
        Parameters to fit (dotted names, :func:`engine.parameters.override_names`).
    """

    threshold_clearance: Target = Target(61.0 * MICROMETRE, 0.1 * MICROMETRE, 10.0)
    rise_time: Target = Target(44.0 * MILLISECOND, 0.5 * MILLISECOND, 3.0)
    fall_time: Target = Target(45.0 * MILLISECOND, 0.5 * MILLISECOND, 3.0)
    overshoot: Target = Target(0.0, 0.5 * PERCENT, 3.0)
    steady_state_error: Target = Target(0.0, 0.5 * PERCENT, 3.0)
    dead_zone: Target = Target(3.2 * MILLIAMPERE, 0.05 * MILLIAMPERE, 2.0)
    hysteresis: Target = Target(2.0 * PERCENT, 0.05 * PERCENT, 2.0)
    linearity: Target = Target(2.8 * PERCENT, 0.1 * PERCENT, 0.05)
    flapper_steady: Target = Target(14.0 * MICROMETRE, 0.5 * MICROMETRE, 1.0)
    flapper_peak: Target = Target(24.0 * MICROMETRE, 1.0 * MICROMETRE, 1.0)
    mid_step_rise_time: Target = Target(15.0 * MILLISECOND, 2.0 * MILLISECOND, 0.0)
    mid_step_overshoot: Target = Target(0.0, 10.0 * PERCENT, 0.0)
    parameters: tuple[str, ...] = DEFAULT_PARAMETERS

    def __post_init__(self) -> None:
        allowed = set(override_names())
        if not self.parameters:
            raise InputRangeError("parameters", self.parameters, "at least one name")
        for p in self.parameters:
            if p not in allowed:
                raise InputRangeError(
                    "parameters", p, "names from engine.parameters.override_names()"
                )

    @staticmethod
    def names() -> tuple[str, ...]:
        """Target names, in priority order.

        Returns
        -------
        tuple of str
            Field names of the targets.
        """
        return tuple(name for name, _ in _KEYS.values())

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> CalibrationTargets:
        """Build targets from a mapping with unit-suffixed keys (a parsed file).

        Parameters
        ----------
        data : mapping
            Keys such as ``"rise_time_ms"``, each a table ``{value, tolerance,
            weight}`` in the key's unit (weight optional, default the paper's);
            optional ``"parameters"``, a list of dotted parameter names. Missing
            targets keep the defaults.

        Returns
        -------
        CalibrationTargets
            The targets, in SI.

        Raises
        ------
        InputRangeError
            On an unknown key or a malformed entry.
        """
        default = cls()
        changes: dict[str, Any] = {}
        for key, entry in data.items():
            if key == "parameters":
                if not isinstance(entry, list | tuple) or not all(
                    isinstance(p, str) for p in entry
                ):
                    raise InputRangeError("parameters", entry, "a list of names")
                changes["parameters"] = tuple(entry)
                continue
            if key not in _KEYS:
                raise InputRangeError(
                    "targets", key, f"one of {sorted(_KEYS)} or 'parameters'"
                )
            if not isinstance(entry, Mapping) or "value" not in entry:
                raise InputRangeError(key, entry, "a table with value and tolerance")
            extra = set(entry) - {"value", "tolerance", "weight"}
            if extra:
                raise InputRangeError(key, sorted(extra), "value, tolerance, weight")
            name, factor = _KEYS[key]
            base: Target = getattr(default, name)
            tol = entry.get("tolerance", base.tolerance / factor)
            changes[name] = Target(
                _number(key, entry["value"]) * factor,
                _number(key, tol) * factor,
                _number(key, entry.get("weight", base.weight)),
            )
        return dataclasses.replace(default, **changes)

    @classmethod
    def from_file(cls, path: str | Path) -> CalibrationTargets:
        """Load targets from a ``.toml`` or ``.json`` file.

        Parameters
        ----------
        path : str or Path
            The file (see :meth:`from_mapping` for its keys).

        Returns
        -------
        CalibrationTargets
            The targets.

        Raises
        ------
        InputRangeError
            If the file is missing, of another type, or malformed.
        """
        p = Path(path)
        if p.suffix not in (".toml", ".json"):
            raise InputRangeError("path", str(path), "a .toml or .json file")
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise InputRangeError("path", str(path), "a readable file") from exc
        try:
            data = tomllib.loads(text) if p.suffix == ".toml" else json.loads(text)
        except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
            raise InputRangeError(
                "path", str(path), f"valid {p.suffix}: {exc}"
            ) from exc
        if not isinstance(data, dict):
            raise InputRangeError("path", str(path), "a table of targets")
        return cls.from_mapping(data)


def _number(key: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputRangeError(key, v, "finite numbers")
    return float(v)


@dataclass(frozen=True, slots=True)
class TargetResult:
    """One line of the calibration report.

    Attributes
    ----------
    name : str
        Target name.
    target : float
        Target value (SI).
    achieved : float
        The model's value (SI).
    residual : float
        ``weight * (achieved - target) / tolerance``. [1]
    """

    name: str
    target: float
    achieved: float
    residual: float


@dataclass(frozen=True, slots=True)
class CalibrationReport:
    """Result of :func:`calibrate`.

    Attributes
    ----------
    valve : ValveType
        The calibrated valve type.
    parameters : mapping of str to float
        Fitted parameter values (SI).
    initial_parameters : mapping of str to float
        Starting values (SI).
    targets : tuple of TargetResult
        Each target, achieved value and residual, in priority order (the threshold
        line from the full eq 24 search).
    governing_criterion : str
        Criterion that governs the threshold of the calibrated valve.
    cost : float
        Half the sum of squared residuals at the solution.
    evaluations : int
        Model evaluations used.
    success : bool
        Whether the optimiser converged and every target it fits (weight > 0)
        and the eq 24 threshold (from the full search) is met, within its
        tolerance.
    message : str
        The optimiser's message, and the target missed when one is.
    missed : str or None
        The first target missed, in priority order (None when all are met).
    """

    valve: ValveType
    parameters: Mapping[str, float]
    initial_parameters: Mapping[str, float]
    targets: tuple[TargetResult, ...]
    governing_criterion: str
    cost: float
    evaluations: int
    success: bool
    message: str
    missed: str | None = None


def first_missed(
    results: Sequence[TargetResult], targets: CalibrationTargets
) -> str | None:
    """The first target a report misses, in priority order, or None.

    A target is met when its achieved value is within its tolerance of its
    value. The targets the fit weighs (weight > 0) count, and the eq 24
    threshold always (its line comes from the full threshold search, which the
    fit only approximates through the governing criterion).

    Parameters
    ----------
    results : sequence of TargetResult
        The report's lines (:func:`evaluate_targets`).
    targets : CalibrationTargets
        The targets.

    Returns
    -------
    str or None
        The missed target's name.
    """
    for r in results:
        t = getattr(targets, r.name)
        if t.weight <= 0.0 and r.name != "threshold_clearance":
            continue
        if not abs(r.achieved - r.target) <= t.tolerance:
            return r.name
    return None


MID_STEP = (25.0 * MILLIAMPERE, 35.0 * MILLIAMPERE)
"""Currents of the mid-range step targets: held, then stepped to. [A]"""


def mid_step_metrics(valve: ValveType, *, rtol: float = _RTOL) -> tuple[float, float]:
    """Rise time and overshoot of the mid-range steps (from a held current).

    Parameters
    ----------
    valve : ValveType
        Valve parameters (at its initial clearance).
    rtol : float, optional
        Integrator tolerance (rtol = atol).

    Returns
    -------
    tuple of float
        The 10-90 % rise time of the 25 -> 35 mA step [s], and the larger
        overshoot of the 25 -> 35 and 35 -> 25 mA steps as a fraction of the
        pressure change [1], each from the valve settled at its start
        (:func:`engine.dynamics.held_state`), 0.15 s after the step.
    """
    rise = math.nan
    worst = 0.0
    for a, b in (MID_STEP, MID_STEP[::-1]):
        start = held_state(valve, a)
        cmd = CurrentCommand((0.0, 0.0), (a, b))
        r = simulate(valve, cmd, 0.15, rtol=rtol, atol=rtol, initial_state=start)
        if b < a:
            r = dataclasses.replace(r, brake_pressure=-r.brake_pressure)
        m = step_metrics(r, desired_pressure=valve.supply.rated_pressure, on=0.0)
        worst = max(worst, m.overshoot)
        if b > a:
            rise = m.rise_time
    return rise, worst


def _achieved(
    valve: ValveType, targets: CalibrationTargets, *, full_threshold: bool
) -> tuple[dict[str, float], str]:
    """Model values of every target (SI)."""
    # tight tolerances: the finite-difference Jacobian must see the parameters, not
    # the integrator's noise
    pulse = pulse_metrics(valve, rtol=_RTOL, atol=_RTOL)
    static = valve_static_metrics(valve)
    crit = FailureCriteria()
    governing = "steady_state_error"
    if full_threshold:
        # Table 2 and 61 µm are the paper's symmetric reading of eq 24
        thr = failure_threshold(symmetric_erosion(valve), crit)
        x_thr = thr.clearance
        governing = thr.governing_criterion
    else:
        # the governing criterion's value at the target clearance, mapped to a
        # clearance through the local slope d(error)/dx ~ 0.0175 per um at 61 um:
        # zero exactly when the threshold equals the target
        xt = targets.threshold_clearance.value
        at = pulse_metrics(valve, xt, duration=0.2, rtol=_RTOL, atol=_RTOL)
        slope = 0.0175 / MICROMETRE
        x_thr = xt - (at.steady_state_error - crit.steady_state_error) / slope
    values = {
        "threshold_clearance": x_thr,
        "rise_time": pulse.rise_time,
        "fall_time": pulse.fall_time if pulse.fall_time is not None else math.nan,
        "overshoot": pulse.overshoot,
        "steady_state_error": max(pulse.steady_state_error, 0.0),
        "dead_zone": static.dead_zone,
        "hysteresis": static.hysteresis,
        "linearity": static.linearity,
        "flapper_steady": pulse.flapper_steady,
        "flapper_peak": pulse.flapper_peak,
        "mid_step_rise_time": math.nan,
        "mid_step_overshoot": math.nan,
    }
    mid = targets.mid_step_rise_time.weight or targets.mid_step_overshoot.weight
    if full_threshold or mid:
        rise, over = mid_step_metrics(valve)
        values["mid_step_rise_time"] = rise
        values["mid_step_overshoot"] = over
    return values, governing


def _residuals(values: Mapping[str, float], targets: CalibrationTargets) -> FloatArray:
    out = []
    for name in CalibrationTargets.names():
        t: Target = getattr(targets, name)
        if not t.weight:
            # a reported target (weight 0) is no residual, even when not computed
            out.append(0.0)
            continue
        out.append(t.weight * (values[name] - t.value) / t.tolerance)
    return np.asarray(np.nan_to_num(np.array(out), nan=1e3), dtype=float)


def evaluate_targets(
    valve: ValveType, targets: CalibrationTargets | None = None
) -> tuple[TargetResult, ...]:
    """Evaluate every target on a valve (full eq 24 threshold search).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    targets : CalibrationTargets, optional
        Targets (default: the paper's).

    Returns
    -------
    tuple of TargetResult
        Target, achieved value and residual of each, in priority order.
    """
    tg = CalibrationTargets() if targets is None else targets
    values, _ = _achieved(valve, tg, full_threshold=True)
    res = _residuals(values, tg)
    return tuple(
        TargetResult(name, getattr(tg, name).value, values[name], float(r))
        for name, r in zip(CalibrationTargets.names(), res, strict=True)
    )


def calibrate(
    valve: ValveType,
    targets: CalibrationTargets | None = None,
    *,
    max_evaluations: int = 2000,
    callback: Callable[[int, float], None] | None = None,
) -> CalibrationReport:
    """Fit the calibrated parameters to the targets by least squares.

    Parameters
    ----------
    valve : ValveType
        Starting valve type (its values are the initial guess).
    targets : CalibrationTargets, optional
        Targets and the parameters to fit (default: the paper's, model.md s. 2).
    max_evaluations : int, optional
        Budget of model evaluations, >= 1.
    callback : callable, optional
        Called as ``callback(evaluations, cost)`` after each evaluation (for a
        progress bar).

    Returns
    -------
    CalibrationReport
        The calibrated valve, its parameters and the report of every target.

    Raises
    ------
    InputRangeError
        On a bad budget or a parameter without bounds.

    Notes
    -----
    Parameters are optimised in log space (all are positive; bounds
    :data:`DEFAULT_BOUNDS`) with ``least_squares(method="trf")`` and a 2-point
    finite-difference Jacobian of relative step 5e-3, the simulations run at
    rtol = atol = 1e-6 so that the differences are well above the integrator's
    noise.
    """
    tg = CalibrationTargets() if targets is None else targets
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, int):
        raise InputRangeError("max_evaluations", max_evaluations, "an integer >= 1")
    if max_evaluations < 1:
        raise InputRangeError("max_evaluations", max_evaluations, "an integer >= 1")
    names = tg.parameters
    for n in names:
        if n not in DEFAULT_BOUNDS:
            raise InputRangeError(
                "parameters", n, f"a parameter with bounds: {sorted(DEFAULT_BOUNDS)}"
            )
    x_start = np.array([_get(valve, n) for n in names])
    lo = np.log([DEFAULT_BOUNDS[n][0] for n in names])
    hi = np.log([DEFAULT_BOUNDS[n][1] for n in names])
    u0 = np.clip(np.log(x_start), lo + 1e-9, hi - 1e-9)
    count = [0]

    def make(u: FloatArray) -> ValveType:
        return with_overrides(
            valve, {n: float(v) for n, v in zip(names, np.exp(u), strict=True)}
        )

    def fun(u: FloatArray) -> FloatArray:
        values, _ = _achieved(make(u), tg, full_threshold=False)
        r = _residuals(values, tg)
        count[0] += 1
        if callback is not None:
            callback(count[0], 0.5 * float(r @ r))
        return r

    sol = least_squares(
        fun,
        u0,
        bounds=(lo, hi),
        method="trf",
        diff_step=_DIFF_STEP,
        x_scale=1.0,
        max_nfev=max_evaluations,
    )
    fitted = make(sol.x)
    results = evaluate_targets(fitted, tg)
    thr = failure_threshold(symmetric_erosion(fitted))
    params = {n: float(v) for n, v in zip(names, np.exp(sol.x), strict=True)}
    missed = first_missed(results, tg)
    message = str(sol.message)
    if missed is not None:
        line = next(r for r in results if r.name == missed)
        message += (
            f"; target {missed} missed: achieved {line.achieved:.6g} against "
            f"{line.target:.6g} +- {getattr(tg, missed).tolerance:.3g} (SI)"
        )
    return CalibrationReport(
        valve=fitted,
        parameters=MappingProxyType(params),
        initial_parameters=MappingProxyType(
            {n: float(v) for n, v in zip(names, x_start, strict=True)}
        ),
        targets=results,
        governing_criterion=thr.governing_criterion,
        cost=float(sol.cost),
        evaluations=count[0],
        success=bool(sol.success) and missed is None,
        message=message,
        missed=missed,
    )


def _get(valve: ValveType, dotted: str) -> float:
    component, attr = dotted.split(".", 1)
    return float(getattr(getattr(valve, component), attr))


EXPERIMENT_TARGETS = CalibrationTargets(
    threshold_clearance=Target(61.0 * MICROMETRE, 0.5 * MICROMETRE, 1.0),
    rise_time=Target(44.0 * MILLISECOND, 1.0 * MILLISECOND, 1.0),
    fall_time=Target(45.0 * MILLISECOND, 2.0 * MILLISECOND, 1.0),
    overshoot=Target(0.0, 0.5 * PERCENT, 1.0),
    steady_state_error=Target(0.0, 0.5 * PERCENT, 1.0),
    dead_zone=Target(3.2 * MILLIAMPERE, 0.3 * MILLIAMPERE, 1.0),
    hysteresis=Target(2.0 * PERCENT, 0.2 * PERCENT, 1.0),
    linearity=Target(2.8 * PERCENT, 0.2 * PERCENT, 0.0),
    flapper_steady=Target(14.0 * MICROMETRE, 1.0 * MICROMETRE, 1.0),
    flapper_peak=Target(24.0 * MICROMETRE, 3.0 * MICROMETRE, 1.0),
)
"""Targets with the paper's simulation-vs-bench spread as tolerance (Table 2).

The tolerance of each Table 2 target is the paper's own simulation-experiment
difference (rise 44/43 ms: 1 ms; fall 45/47 ms: 2 ms; dead zone 3.2/3.5 mA:
0.3 mA; hysteresis 2/1.8 %: 0.2 %); overshoot and steady-state error are 0 in
both columns and get the 0.5 % a printed "0" can hide; linearity (2.8/3 %) is
reported but not used (weight 0: the model's 1.1 % is a structural misfit, model.md
section 8). The threshold, which only the paper's model gives (61 µm), gets the
±0.5 µm of its printed precision, the Fig 12 flapper offsets the precision of a
read-off (1 µm settled, 3 µm peak). Used by :func:`parameter_covariance`.
"""


@dataclass(frozen=True, slots=True, eq=False)
class ParameterCovariance:
    """Laplace (Gauss-Newton) posterior of the calibrated parameters.

    Attributes
    ----------
    parameters : tuple of str
        Dotted parameter names.
    values : ndarray
        Parameter values at the expansion point (SI). [SI]
    covariance : ndarray, shape (p, p)
        Posterior covariance of the natural logarithms of the parameters.
        [1]
    jacobian : ndarray, shape (t, p)
        Derivative of each weighted, tolerance-scaled residual with respect to
        each log parameter. [1]
    targets : tuple of str
        Target names, the rows of ``jacobian``.
    prior_log_sd : float
        Standard deviation of the log-normal prior on each parameter. [1]
    """

    parameters: tuple[str, ...]
    values: FloatArray
    covariance: FloatArray
    jacobian: FloatArray
    targets: tuple[str, ...]
    prior_log_sd: float

    @property
    def relative_sd(self) -> FloatArray:
        """Posterior standard deviation of each parameter, relative. [1]"""
        return np.asarray(np.sqrt(np.diag(self.covariance)), dtype=float)

    @property
    def correlation(self) -> FloatArray:
        """Posterior correlation matrix of the log parameters. [1]"""
        sd = self.relative_sd
        return np.asarray(self.covariance / np.outer(sd, sd), dtype=float)

    @property
    def data_sd(self) -> FloatArray:
        """Standard deviation from the targets alone (no prior), relative. [1]

        ``inf`` for a direction the targets do not determine.
        """
        jtj = self.jacobian.T @ self.jacobian
        w, v = np.linalg.eigh(jtj)
        inv = np.where(
            w > 1e-12 * max(w.max(), 1e-300), 1.0 / np.maximum(w, 1e-300), np.inf
        )
        with np.errstate(invalid="ignore"):
            var = (v * v) @ inv
        return np.asarray(np.sqrt(var), dtype=float)


def parameter_covariance(
    valve: ValveType,
    targets: CalibrationTargets | None = None,
    *,
    prior_log_sd: float = 0.5,
) -> ParameterCovariance:
    """Estimate the posterior covariance of the calibrated parameters (Laplace).

    Parameters
    ----------
    valve : ValveType
        The calibrated valve type (the expansion point).
    targets : CalibrationTargets, optional
        Targets and parameters; default :data:`EXPERIMENT_TARGETS` (tolerances =
        the paper's simulation-vs-bench spread).
    prior_log_sd : float, optional
        Standard deviation of an independent normal prior on each log parameter
        (default 0.5: a factor 1.65), > 0; it keeps directions the targets do not
        fix finite. [1]

    Returns
    -------
    ParameterCovariance
        The covariance of the log parameters and the residual Jacobian.

    Raises
    ------
    InputRangeError
        On a bad prior or a parameter without bounds.

    Notes
    -----
    With the residuals :math:`r_k = w_k (y_k(\\theta) - y_k^*)/\\sigma_k` of
    :func:`calibrate` and :math:`u = \\ln\\theta`, the Gauss-Newton (Laplace)
    posterior around the fit is normal with covariance

    .. math:: \\Sigma = (J^T J + I/s^2)^{-1}, \\qquad
       J_{kj} = \\partial r_k/\\partial u_j,

    :math:`J` by forward differences of relative step 5e-3 at rtol = atol = 1e-6
    (the threshold row through the governing criterion's linearised value, as in
    the fit).
    """
    tg = EXPERIMENT_TARGETS if targets is None else targets
    s = prior_log_sd
    if isinstance(s, bool) or not isinstance(s, int | float) or not s > 0.0:
        raise InputRangeError("prior_log_sd", s, "a number > 0")
    names = tg.parameters
    for n in names:
        if n not in DEFAULT_BOUNDS:
            raise InputRangeError(
                "parameters", n, f"a parameter with bounds: {sorted(DEFAULT_BOUNDS)}"
            )
    x0 = np.array([_get(valve, n) for n in names])

    def res(x: FloatArray) -> FloatArray:
        v = with_overrides(valve, {n: float(a) for n, a in zip(names, x, strict=True)})
        values, _ = _achieved(v, tg, full_threshold=False)
        return _residuals(values, tg)

    r0 = res(x0)
    jac = np.empty((len(r0), len(names)))
    for j in range(len(names)):
        x = x0.copy()
        x[j] *= math.exp(_DIFF_STEP)
        jac[:, j] = (res(x) - r0) / _DIFF_STEP
    cov = np.linalg.inv(jac.T @ jac + np.eye(len(names)) / (s * s))
    return ParameterCovariance(
        parameters=tuple(names),
        values=x0,
        covariance=0.5 * (cov + cov.T),
        jacobian=jac,
        targets=CalibrationTargets.names(),
        prior_log_sd=float(s),
    )
