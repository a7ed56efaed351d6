"""Failure threshold of the nozzle-flapper clearance (eq 24; model.md section 4).

The clearance :math:`x_{d0}` grows while the flapper erodes, so eq 24 takes the
*smallest* clearance at which any criterion fails:

.. math:: x_{d0}^{fail} = \\min(p_{\\alpha_s}, p_{\\beta_\\sigma}, p_{\\gamma_E})

- :math:`p_{\\alpha_s}`: the regulation time (±5 % band) of the paper's pulse test
  exceeds :math:`\\alpha_s` (default 2) times its value at the initial clearance;
- :math:`p_{\\beta_\\sigma}`: the overshoot exceeds :math:`\\beta_\\sigma` (25 %);
- :math:`p_{\\gamma_E}`: the steady-state error
  :math:`(P_{des} - P_b(t_{off}))/P_{des}` exceeds :math:`\\gamma_E` (20 %).

Each is found by a scan from the initial clearance to the largest allowed
clearance (``engine.model.MAX_CLEARANCE_FACTOR`` times the initial) in steps of
2.5 µm, then bisection to 0.05 µm; a criterion never failing in that range has
clearance ``None``. The regulation time is not monotone in the clearance (it
jumps up when a late ripple of the response leaves the ±5 % band: on
``nfpsv-paper`` 50 ms at 52.5 µm, 97 ms at 53 µm, 73 ms at 58.5 µm, 107 ms at
59.1 µm), so below the other criteria's smallest clearance it is scanned in steps of
0.25 µm before bisecting. The test is the 60 mA, 0.2 s pulse, simulated to the end of
the pulse. Also here: the prognostics contract (progpy style), the health index
(:func:`health_index`, and :func:`health` for a valve type: 1 new, 0 at the
threshold) and :func:`threshold_met`.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle
   Flapper Pressure Servo Valve Used in Aircraft Brake System", sec 4.2.1, eq 24,
   Fig 17.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from engine.duty import wear_path
from engine.exceptions import InputRangeError
from engine.metrics import StepMetrics, pulse_metrics
from engine.model import MAX_CLEARANCE_FACTOR, check_clearance
from engine.parameters import ValveType
from engine.units import MICROMETRE

__all__ = [
    "CRITERIA",
    "CriterionResult",
    "FailureCriteria",
    "ThresholdResult",
    "cached_failure_threshold",
    "check_healthy_when_new",
    "failure_threshold",
    "health",
    "health_index",
    "threshold_met",
]

CRITERIA = ("regulation_time", "overshoot", "steady_state_error")
"""Names of the eq 24 criteria, in the paper's order."""

_SCAN_STEP = 2.5 * MICROMETRE
_FINE_STEP = 0.25 * MICROMETRE
_TOLERANCE = 0.05 * MICROMETRE
_RTOL = 1e-4


@dataclass(frozen=True, slots=True)
class FailureCriteria:
    """Limits of eq 24.

    Attributes
    ----------
    regulation_time_factor : float
        :math:`\\alpha_s`: failure when the regulation time exceeds this multiple of
        its value at the initial clearance (> 1; default 2). [1]
    overshoot : float
        :math:`\\beta_\\sigma`: largest allowed overshoot (> 0; default 0.25). [1]
    steady_state_error : float
        :math:`\\gamma_E`: largest allowed steady-state error (0 < value < 1;
        default 0.20). [1]

    Raises
    ------
    InputRangeError
        If a limit is out of its range.
    """

    regulation_time_factor: float = 2.0
    overshoot: float = 0.25
    steady_state_error: float = 0.20

    def __post_init__(self) -> None:
        checks = (
            ("regulation_time_factor", self.regulation_time_factor, 1.0, math.inf),
            ("overshoot", self.overshoot, 0.0, math.inf),
            ("steady_state_error", self.steady_state_error, 0.0, 1.0),
        )
        for name, value, lo, hi in checks:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok or not (math.isfinite(value) and lo < value < hi):
                raise InputRangeError(name, value, f"{lo:g} < {name} < {hi:g}")


@dataclass(frozen=True, slots=True)
class CriterionResult:
    """One criterion of eq 24.

    Attributes
    ----------
    limit : float
        The limit in the criterion's unit (regulation time [s], overshoot and
        steady-state error [1]).
    clearance : float or None
        Smallest clearance at which the limit is exceeded, ``None`` if never in the
        searched range. [m]
    """

    limit: float
    clearance: float | None


@dataclass(frozen=True, slots=True)
class ThresholdResult:
    """Result of :func:`failure_threshold`.

    Attributes
    ----------
    clearance : float
        Failure threshold :math:`x_{d0}^{fail}`, the smallest criterion clearance.
        [m]
    governing_criterion : str
        Name of the governing criterion (one of :data:`CRITERIA`), or ``"fixed"``
        when the valve type fixes the threshold (``wear.failure_threshold``).
    criteria : mapping of str to CriterionResult
        Every criterion's limit and clearance.
    brake_pressure : float or None
        Brake pressure at the end of the pulse at the threshold (``None`` for a
        fixed threshold). [Pa]
    initial_regulation_time : float or None
        Regulation time at the initial clearance. [s]
    searched_up_to : float
        Largest clearance searched. [m]
    clearance_by_nozzle : tuple of float or None
        Per-nozzle erosion: the gaps of nozzle 1 and nozzle 2 at the threshold,
        where the wear path crosses the failure boundary in the two-gap plane
        (``None`` for symmetric erosion, where both equal ``clearance``). [m]
    """

    clearance: float
    governing_criterion: str
    criteria: Mapping[str, CriterionResult] = field(
        default_factory=lambda: MappingProxyType({})
    )
    brake_pressure: float | None = None
    initial_regulation_time: float | None = None
    searched_up_to: float = math.nan
    clearance_by_nozzle: tuple[float, float] | None = None


def _check_valve(valve: ValveType) -> None:
    if not isinstance(valve, ValveType):
        raise InputRangeError("valve", valve, "a ValveType")


def failure_threshold(
    valve: ValveType,
    criteria: FailureCriteria | None = None,
    *,
    report_all: bool = True,
) -> ThresholdResult:
    """Failure threshold of the clearance by eq 24 (model.md section 4).

    Parameters
    ----------
    valve : ValveType
        Valve parameters. When ``valve.wear.failure_threshold`` is set, that value
        is returned (governing criterion ``"fixed"``).
    criteria : FailureCriteria, optional
        Limits :math:`\\alpha_s, \\beta_\\sigma, \\gamma_E` (default 2, 25 %, 20 %).
    report_all : bool, optional
        ``True`` (default): every criterion's own clearance is searched up to the
        largest clearance. ``False``: a criterion is searched only up to the
        smallest clearance found so far, and reports ``None`` beyond it (the
        threshold is the same, found with fewer simulations).

    Returns
    -------
    ThresholdResult
        The threshold, the governing criterion, and each criterion's clearance.

    Raises
    ------
    InputRangeError
        If no criterion fails up to the largest allowed clearance, or a fixed
        threshold is outside the allowed clearance range.
    IntegrationError
        If a simulation fails.

    Notes
    -----
    With per-nozzle erosion (``wear.erosion = "per_nozzle"``) the criteria are
    evaluated on the two-gap state :math:`(x_{d01}, x_{d02})` reached on the
    type's wear path (:func:`engine.duty.nozzle_gaps`, the per-nozzle depths per
    cycle at the initial clearance), and the threshold is the mean gap where the
    path first crosses the eq 24 boundary; the search stops where the faster
    gap reaches ``MAX_CLEARANCE_FACTOR`` times the initial clearance.
    """
    _check_valve(valve)
    crit = FailureCriteria() if criteria is None else criteria
    if not isinstance(crit, FailureCriteria):
        raise InputRangeError("criteria", criteria, "a FailureCriteria")
    x_init = valve.pilot.initial_clearance
    x_max = MAX_CLEARANCE_FACTOR * x_init
    limits = {
        "overshoot": crit.overshoot,
        "steady_state_error": crit.steady_state_error,
    }
    fixed = valve.wear.failure_threshold
    if fixed is not None:
        check_clearance(valve, fixed)
        if fixed <= x_init:
            raise InputRangeError(
                "valve.wear.failure_threshold",
                fixed,
                f"{x_init:.4g} m < threshold <= {x_max:.4g} m",
            )
        return ThresholdResult(
            clearance=float(fixed),
            governing_criterion="fixed",
            criteria=MappingProxyType(
                {name: CriterionResult(math.nan, None) for name in CRITERIA}
            ),
            searched_up_to=float(fixed),
        )

    path = wear_path(valve)
    gaps_at = None if path is None else path[0]
    if path is not None:
        x_max = path[1]
    cache: dict[float, StepMetrics] = {}

    def metrics_at(x: float) -> StepMetrics:
        x = min(x, x_max)
        if x not in cache:
            where: float | tuple[float, float] = (
                x if gaps_at is None else _capped(valve, gaps_at(x))
            )
            cache[x] = pulse_metrics(
                valve, where, width=0.2, duration=0.2, rtol=_RTOL, atol=_RTOL
            )
        return cache[x]

    new = metrics_at(x_init)
    reg_limit = crit.regulation_time_factor * new.regulation_time
    tests: dict[str, tuple[float, Callable[[StepMetrics], bool]]] = {
        "regulation_time": (reg_limit, lambda m: m.regulation_time > reg_limit),
        "overshoot": (limits["overshoot"], lambda m: m.overshoot > crit.overshoot),
        "steady_state_error": (
            limits["steady_state_error"],
            lambda m: m.steady_state_error > crit.steady_state_error,
        ),
    }
    n = math.ceil((x_max - x_init) / _SCAN_STEP - 1e-9)
    grid = [x_init + k * (x_max - x_init) / n for k in range(n + 1)]
    n_fine = math.ceil((x_max - x_init) / _FINE_STEP - 1e-9)
    fine = [x_init + k * (x_max - x_init) / n_fine for k in range(n_fine + 1)]

    def first_crossing(
        failed: Callable[[StepMetrics], bool], xs: list[float], start: float
    ) -> float | None:
        prev = start
        for x in xs:
            if failed(metrics_at(x)):
                lo, hi = prev, x
                while hi - lo > _TOLERANCE:
                    mid = 0.5 * (lo + hi)
                    if failed(metrics_at(mid)):
                        hi = mid
                    else:
                        lo = mid
                return hi
            prev = x
        return None

    found: dict[str, CriterionResult] = {}
    best = x_max
    # the smooth criteria first, on the coarse grid; the regulation time jumps
    # (model.md section 7), so below the best clearance so far it is scanned on
    # the fine grid, beyond it (reporting only) on the coarse one
    for name in ("steady_state_error", "overshoot", "regulation_time"):
        limit, failed = tests[name]
        clearance: float | None = None
        if failed(new):
            clearance = x_init
        elif name == "regulation_time":
            below = [x for x in fine[1:] if x <= best]
            clearance = first_crossing(failed, below, x_init)
            if clearance is None and report_all:
                start = below[-1] if below else x_init
                clearance = first_crossing(
                    failed, [x for x in grid[1:] if x > start], start
                )
        else:
            xs = grid[1:] if report_all else [x for x in grid[1:] if x <= best]
            if not report_all and xs and xs[-1] < best:
                xs.append(min(xs[-1] + _SCAN_STEP, x_max))
            clearance = first_crossing(failed, xs, x_init)
        if clearance is not None:
            best = min(best, clearance)
        found[name] = CriterionResult(limit, clearance)
    found = {name: found[name] for name in CRITERIA}
    candidates = [(r.clearance, name) for name, r in found.items() if r.clearance]
    if not candidates:
        raise InputRangeError(
            "criteria",
            crit,
            f"limits that fail at some clearance <= {x_max:.4g} m "
            "(none failed in the searched range)",
        )
    x_fail, governing = min(candidates)
    return ThresholdResult(
        clearance=float(x_fail),
        governing_criterion=governing,
        criteria=MappingProxyType(found),
        brake_pressure=metrics_at(x_fail).final_pressure,
        initial_regulation_time=new.regulation_time,
        searched_up_to=x_max,
        clearance_by_nozzle=None if gaps_at is None else gaps_at(float(x_fail)),
    )


def _capped(valve: ValveType, gaps: tuple[float, float]) -> tuple[float, float]:
    top = MAX_CLEARANCE_FACTOR * valve.pilot.initial_clearance
    return min(gaps[0], top), min(gaps[1], top)


@functools.lru_cache(maxsize=256)
def _cached(valve: ValveType, criteria: FailureCriteria) -> ThresholdResult:
    return failure_threshold(valve, criteria)


def cached_failure_threshold(
    valve: ValveType, criteria: FailureCriteria | None = None
) -> ThresholdResult:
    """:func:`failure_threshold`, cached per (valve, criteria).

    Parameters
    ----------
    valve : ValveType
        Valve parameters (frozen, hashable: the cache key).
    criteria : FailureCriteria, optional
        Limits of eq 24.

    Returns
    -------
    ThresholdResult
        As :func:`failure_threshold`.
    """
    _check_valve(valve)
    return _cached(valve, FailureCriteria() if criteria is None else criteria)


def check_healthy_when_new(
    valve: ValveType, criteria: FailureCriteria | None = None
) -> ThresholdResult:
    """Check that a new valve of this type is healthy (threshold above install).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    criteria : FailureCriteria, optional
        Limits of eq 24.

    Returns
    -------
    ThresholdResult
        The type's threshold (:func:`cached_failure_threshold`), when it lies above
        the initial (install) clearance.

    Raises
    ------
    InputRangeError
        Named ``threshold_clearance``, if the threshold is at or below the initial
        clearance: every new valve of the type would already have failed; the
        detail names the criterion that fails on a new valve and its value.
    IntegrationError
        If a simulation fails.
    """
    _check_valve(valve)
    res = cached_failure_threshold(valve, criteria)
    x0 = valve.pilot.initial_clearance
    if res.clearance > x0:
        return res
    crit = res.criteria.get(res.governing_criterion)
    limit = f" (limit {crit.limit:.4g})" if crit is not None else ""
    raise InputRangeError(
        "threshold_clearance",
        res.clearance,
        f"a failure threshold above the initial clearance {x0 / MICROMETRE:.2f} um",
        f"criterion {res.governing_criterion!r}{limit} already fails at the initial "
        "clearance, so a new valve of this type cannot be healthy",
    )


def _check_clearance_value(clearance: float) -> float:
    ok = isinstance(clearance, int | float | np.floating) and not isinstance(
        clearance, bool
    )
    if not ok or not (math.isfinite(clearance) and clearance > 0.0):
        raise InputRangeError("clearance", clearance, "a finite clearance > 0 m")
    return float(clearance)


def health(
    clearance: float, valve: ValveType, criteria: FailureCriteria | None = None
) -> float:
    """Health index: 1 at the initial clearance, 0 at the failure threshold.

    Parameters
    ----------
    clearance : float
        Present zero-position clearance, > 0. [m]
    valve : ValveType
        Valve parameters.
    criteria : FailureCriteria, optional
        Limits of eq 24.

    Returns
    -------
    float
        :math:`(x_{fail} - x)/(x_{fail} - x_{init})` clipped to [0, 1]. [1]

    Raises
    ------
    InputRangeError
        If ``clearance`` is not a finite positive number.
    """
    x = _check_clearance_value(clearance)
    _check_valve(valve)
    x_fail = cached_failure_threshold(valve, criteria).clearance
    return float(health_index(x, valve.pilot.initial_clearance, x_fail))


def health_index(
    clearance: npt.NDArray[np.float64] | float,
    initial_clearance: npt.NDArray[np.float64] | float,
    threshold: npt.NDArray[np.float64] | float,
) -> npt.NDArray[np.float64]:
    """Health index: 1 at the initial clearance, 0 at the threshold.

    This is progpy's ``event_state``, vectorised; :func:`health` is its value for
    a valve type's own threshold.

    Parameters
    ----------
    clearance : float or ndarray
        Present clearance. [m]
    initial_clearance : float or ndarray
        Clearance when new (at install). [m]
    threshold : float or ndarray
        Failure clearance. [m]

    Returns
    -------
    ndarray
        :math:`(x_{fail} - x)/(x_{fail} - x_0)` clipped to [0, 1]; where the
        threshold is not above the initial clearance, 1 below it and 0 at or past
        it. [1]
    """
    x = np.asarray(clearance, dtype=np.float64)
    th = np.asarray(threshold, dtype=np.float64)
    x0 = np.asarray(initial_clearance, dtype=np.float64)
    positive = th > x0
    span = np.where(positive, th - x0, 1.0)
    h = np.where(positive, (th - x) / span, np.where(x < th, 1.0, 0.0))
    # np.clip(h, 0, 1), without its Python wrapper (on every Monte Carlo answer)
    return np.asarray(np.minimum(np.maximum(h, 0.0), 1.0))


def threshold_met(
    clearance: float, valve: ValveType, criteria: FailureCriteria | None = None
) -> bool:
    """Whether the clearance has reached the failure threshold (progpy contract).

    Parameters
    ----------
    clearance : float
        Present zero-position clearance, > 0. [m]
    valve : ValveType
        Valve parameters.
    criteria : FailureCriteria, optional
        Limits of eq 24.

    Returns
    -------
    bool
        ``clearance >= threshold``.

    Raises
    ------
    InputRangeError
        If ``clearance`` is not a finite positive number.
    """
    x = _check_clearance_value(clearance)
    _check_valve(valve)
    return bool(x >= cached_failure_threshold(valve, criteria).clearance)
