"""Erosion rate of the flapper: the calibrated curve and the dynamic rate (eqs 18-20).

The paper computes its erosion rates with Fluent CFD (eqs 11-18), which we cannot
run. valve-life uses a calibrated curve of the erosion rate against the
nozzle-flapper distance :math:`L_d` (Fig 11), doubled per contamination level
(Fig 16) and linear in the particle mass flow (Fig 15), and averages it over the
flapper motion simulated by :mod:`engine.dynamics` (Figs 12-13) to get the
*dynamic* erosion rate :math:`E_d` that drives the service life (Table 4).

The curve, at contamination level 6 (``docs/model.md``, "Erosion, life and
contamination"):

- anchors :math:`E(50\\,µm) = 1.35 \\times 10^{-9}` (sec 4.1.2(1), the maximum of
  Fig 10), :math:`E(70\\,µm) = 3.9 \\times 10^{-10}` with :math:`dE/dL = 0` (the
  minimum of Fig 11), :math:`E(90\\,µm) = 1.1 \\times E(70\\,µm)` ("decreases on the
  whole"), and :math:`E(50\\,µm - x_{ss})`, solved so that the model's own dynamic
  rate at 50 µm and level 6 is Table 4's :math:`2.7452 \\times 10^{-9}`
  (:math:`x_{ss}` is the model's settled flapper offset, 13.9 µm);
- :math:`\\ln E` interpolated by a monotone piecewise-cubic Hermite (PCHIP)
  through the anchors; log-linear below the first anchor, continuing the secant
  of the first two (this gives the spec's 1.03e-8 at 10 µm and 3.72e-9 at 30 µm);
  flat above the last anchor (the end slope is set to zero there, so the curve is
  continuously differentiable everywhere);
- :math:`E(L_d, l) = E_6(L_d)\\, 2^{l - 6}\\, \\dot m / \\dot m_{ref}`.

A valve type may replace the curve by its own (``valve.wear.erosion_curve_*``,
CFD or test data at level 6), interpolated the same way.

References
----------
.. [1] Paper, sec 4.1.2 and Figs 10-16; Table 4.
.. [2] F. N. Fritsch and R. E. Carlson, "Monotone piecewise cubic interpolation",
   SIAM J. Numer. Anal. 17(2), 238-246, 1980. :doi:`10.1137/0717021`
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import overload

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator
from scipy.optimize import brentq

from engine.exceptions import InputRangeError
from engine.parameters import PAPER_VALVE, ValveType
from engine.units import MICROMETRE

__all__ = [
    "ANCHOR_RATE_50UM",
    "ANCHOR_RATE_70UM",
    "DUTY_DURATION",
    "RATE_RATIO_90_TO_70",
    "REFERENCE_LEVEL",
    "TABLE4_DYNAMIC_RATE",
    "DynamicErosionResponse",
    "DynamicRateTable",
    "ErosionCurve",
    "calibrated_curve",
    "default_curve",
    "dynamic_erosion_rate",
    "dynamic_erosion_response",
    "dynamic_rate_table",
    "erosion_curve",
    "erosion_rate",
    "level_factor",
    "time_average_rate",
]

FloatArray = npt.NDArray[np.float64]

REFERENCE_LEVEL = 6.0
"""Contamination level at which curves are given (Figs 10-13, Table 4). [1]"""

TABLE4_DYNAMIC_RATE = 2.7452e-9
"""Table 4's dynamic erosion rate at 50 µm, level 6. [kg m⁻² s⁻¹]"""

ANCHOR_RATE_50UM = 1.35e-9
"""Erosion rate at 50 µm, the zero-position maximum (sec 4.1.2(1)). [kg m⁻² s⁻¹]"""

ANCHOR_RATE_70UM = 3.9e-10
"""Erosion rate at 70 µm, the minimum of Fig 11. [kg m⁻² s⁻¹]"""

RATE_RATIO_90_TO_70 = 1.1
"""Assumed ratio E(90 µm)/E(70 µm): Fig 11 rises slightly past its minimum. [1]"""

DUTY_DURATION = 0.2
"""Default duty cycle: the rated 60 mA step held for 0.2 s. [s]

This is the paper's pulse width; Figs 12-13 show the step response settling within
it.
"""


# --------------------------------------------------------------------------- curve
@dataclass(frozen=True, slots=True)
class ErosionCurve:
    """Erosion rate against nozzle-flapper distance at contamination level 6.

    Attributes
    ----------
    distances : tuple of float
        Anchor distances, strictly increasing, at least two. [m]
    rates : tuple of float
        Erosion rates at the anchors, level 6, positive. [kg m⁻² s⁻¹]
    source : str
        ``"calibrated"`` (valve-life's curve) or ``"user"`` (a valve type's own).

    Raises
    ------
    InputRangeError
        If the anchors are not finite, not increasing, or a rate is not positive.
    """

    distances: tuple[float, ...]
    rates: tuple[float, ...]
    source: str = "user"

    def __post_init__(self) -> None:
        d = tuple(float(v) for v in self.distances)
        r = tuple(float(v) for v in self.rates)
        if len(d) < 2 or len(d) != len(r):
            raise InputRangeError(
                "erosion_curve_rates",
                len(r),
                f"as many rates as distances ({len(d)}), at least two",
            )
        if not all(math.isfinite(v) and v >= 0.0 for v in d) or any(
            b <= a for a, b in itertools.pairwise(d)
        ):
            raise InputRangeError(
                "erosion_curve_distances",
                self.distances,
                "finite distances >= 0, strictly increasing [m]",
            )
        if not all(math.isfinite(v) and v > 0.0 for v in r):
            raise InputRangeError(
                "erosion_curve_rates", self.rates, "finite rates > 0 [kg m^-2 s^-1]"
            )
        object.__setattr__(self, "distances", d)
        object.__setattr__(self, "rates", r)

    @overload
    def __call__(self, distance: float, level: float = 6.0) -> float: ...
    @overload
    def __call__(self, distance: FloatArray, level: float = 6.0) -> FloatArray: ...
    def __call__(
        self, distance: float | FloatArray, level: float = 6.0
    ) -> float | FloatArray:
        """Erosion rate at a distance and level, see :func:`erosion_rate`.

        Parameters
        ----------
        distance : float or ndarray
            Nozzle-flapper distance :math:`L_d`; negative values count as 0. [m]
        level : float, optional
            Contamination level (default 6). [1]

        Returns
        -------
        float or ndarray
            Erosion rate. [kg m⁻² s⁻¹]
        """
        ln_rate = _ln_interpolant(self.distances, self.rates)
        d = np.maximum(np.asarray(distance, dtype=np.float64), 0.0)
        out = np.exp(ln_rate(d)) * level_factor(level)
        if np.ndim(distance) == 0:
            return float(out)
        return out


@functools.lru_cache(maxsize=64)
def _ln_interpolant(
    distances: tuple[float, ...], rates: tuple[float, ...]
) -> _LogCurve:
    return _LogCurve(distances, rates)


class _LogCurve:
    """ln E(L): PCHIP between anchors, log-linear below, flat above."""

    def __init__(self, distances: tuple[float, ...], rates: tuple[float, ...]) -> None:
        x = np.asarray(distances, dtype=np.float64)
        y = np.log(np.asarray(rates, dtype=np.float64))
        self.x0, self.x1 = float(x[0]), float(x[-1])
        self.y0, self.y1 = float(y[0]), float(y[-1])
        self.slope0 = float((y[1] - y[0]) / (x[1] - x[0]))
        if len(x) == 2:
            slopes = np.array([self.slope0, self.slope0])
        else:
            slopes = PchipInterpolator(x, y).derivative()(x)
            slopes[0] = self.slope0
        slopes[-1] = 0.0
        self.spline = CubicHermiteSpline(x, y, slopes)

    def __call__(self, d: FloatArray) -> FloatArray:
        inside = np.clip(d, self.x0, self.x1)
        y: FloatArray = np.asarray(self.spline(inside), dtype=np.float64)
        below = d < self.x0
        return np.where(below, self.y0 + self.slope0 * (d - self.x0), y)


def level_factor(level: float | FloatArray) -> float | FloatArray:
    """Factor on the erosion rate for a contamination level, :math:`2^{l - 6}`.

    Parameters
    ----------
    level : float or ndarray
        Contamination level :math:`l` (GJB420B; see
        :func:`engine.contamination.erosion_level`). [1]

    Returns
    -------
    float or ndarray
        :math:`2^{l-6}` (Fig 16: the concentration doubles per level and the rate is
        linear in it, Fig 15). [1]
    """
    if isinstance(level, bool) or not np.all(np.isfinite(level)):
        raise InputRangeError("level", level, "a finite contamination level")
    factor = np.exp2(np.asarray(level, dtype=np.float64) - REFERENCE_LEVEL)
    return float(factor) if np.ndim(level) == 0 else factor


def default_curve(
    first_anchor_distance: float, first_anchor_rate: float
) -> ErosionCurve:
    """Build valve-life's curve shape with a given first anchor (model.md sec 5).

    Parameters
    ----------
    first_anchor_distance : float
        Distance of the first anchor, :math:`50\\,µm - x_{ss}`, below 50 µm. [m]
    first_anchor_rate : float
        Erosion rate there at level 6. [kg m⁻² s⁻¹]

    Returns
    -------
    ErosionCurve
        Anchors at the first distance, 50, 70 and 90 µm.

    Raises
    ------
    InputRangeError
        If the first anchor is not between 0 and 50 µm.
    """
    if not 0.0 < first_anchor_distance < 50.0 * MICROMETRE:
        raise InputRangeError(
            "first_anchor_distance", first_anchor_distance, "0 < distance < 5e-05 m"
        )
    return ErosionCurve(
        (first_anchor_distance, 50 * MICROMETRE, 70 * MICROMETRE, 90 * MICROMETRE),
        (
            first_anchor_rate,
            ANCHOR_RATE_50UM,
            ANCHOR_RATE_70UM,
            RATE_RATIO_90_TO_70 * ANCHOR_RATE_70UM,
        ),
        source="calibrated",
    )


def time_average_rate(
    curve: ErosionCurve,
    t: FloatArray,
    flapper_offset: FloatArray,
    clearance: float,
    level: float = 6.0,
) -> float:
    """Time-averaged erosion rate over a flapper trajectory (Fig 13).

    Parameters
    ----------
    curve : ErosionCurve
        Erosion rate against distance.
    t : ndarray
        Sample times, increasing; the average is over ``t[0]`` to ``t[-1]``. [s]
    flapper_offset : ndarray
        Flapper offset :math:`x_d(t)`, positive towards the eroded nozzle. [m]
    clearance : float
        Zero-position clearance :math:`x_{d0}`. [m]
    level : float, optional
        Contamination level (default 6). [1]

    Returns
    -------
    float
        :math:`E_d = \\frac{1}{T}\\int_0^T E(x_{d0} - x_d(t), l)\\, dt`
        (trapezoidal rule). [kg m⁻² s⁻¹]

    Raises
    ------
    InputRangeError
        If the arrays differ in shape, have fewer than two samples, or ``t`` does
        not increase.
    """
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(flapper_offset, dtype=np.float64)
    if t.ndim != 1 or t.shape != x.shape or t.size < 2:
        raise InputRangeError(
            "flapper_offset", x.shape, f"a 1-D array shaped like t {t.shape}, >= 2"
        )
    if not np.all(np.diff(t) > 0.0):
        raise InputRangeError("t", "non-increasing", "strictly increasing times [s]")
    rate = curve(clearance - x, level)
    return float(np.trapezoid(rate, t) / (t[-1] - t[0]))


# ------------------------------------------------------------------- dynamics link
@functools.lru_cache(maxsize=256)
def _flapper_motion(
    valve: ValveType, clearance: float, current: float, duration: float
) -> tuple[FloatArray, FloatArray]:
    from engine.commands import CurrentCommand
    from engine.dynamics import simulate

    points = max(2001, round(duration / 1e-4) + 1)
    result = simulate(
        valve,
        CurrentCommand.step(current),
        duration,
        clearance=clearance,
        points=min(points, 20001),
    )
    t = result.t.copy()
    x = result.flapper_offset.copy()
    t.setflags(write=False)
    x.setflags(write=False)
    return t, x


def _wear_key(valve: ValveType) -> ValveType:
    """The valve with wear settings that do not change its flapper motion reset.

    The dynamic rate depends on the dynamics and the curve only, so two types that
    differ only in eroded density, erosion time or threshold share one cache entry.
    """
    from dataclasses import replace

    from engine.parameters import Wear

    wear = Wear(
        erosion_curve_distances=valve.wear.erosion_curve_distances,
        erosion_curve_rates=valve.wear.erosion_curve_rates,
    )
    return replace(valve, name="", description="", wear=wear)


@functools.cache
def calibrated_curve() -> ErosionCurve:
    """Return valve-life's calibrated erosion-rate curve (model.md sec 5).

    It is computed on the first call and cached.

    Returns
    -------
    ErosionCurve
        The default curve whose first anchor, at :math:`50\\,µm - x_{ss}`, is solved
        so that :func:`dynamic_erosion_rate` of the ``nfpsv-paper`` valve at 50 µm,
        level 6, over the default duty, equals Table 4's 2.7452e-9 kg/(m² s).

    Raises
    ------
    IntegrationError
        If the dynamics fail.

    Notes
    -----
    The curve describes the flow at the nozzle (pressures, nozzle size, oil and
    particles), not the torque motor, so it is calibrated once on the paper's
    valve and shared by every valve type without a curve of its own: a type whose
    flapper settles elsewhere gets a different dynamic rate, as it should.
    :math:`x_{ss}` is the model's flapper offset at the end of the duty. The root
    is found by Brent's method on :math:`\\ln E_1` to 1e-12 relative.
    """
    clearance = 50.0 * MICROMETRE
    t, x = _flapper_motion(
        _wear_key(PAPER_VALVE),
        clearance,
        PAPER_VALVE.supply.rated_current,
        DUTY_DURATION,
    )
    settled = float(x[-1])
    distance = clearance - settled

    def mismatch(ln_rate: float) -> float:
        curve = default_curve(distance, math.exp(ln_rate))
        return math.log(time_average_rate(curve, t, x, clearance) / TABLE4_DYNAMIC_RATE)

    low, high = math.log(ANCHOR_RATE_50UM), math.log(1e-6)
    ln_rate = brentq(mismatch, low, high, xtol=1e-14, rtol=1e-14, maxiter=200)
    return default_curve(distance, math.exp(float(ln_rate)))


def erosion_curve(valve: ValveType) -> ErosionCurve:
    """The erosion-rate curve of a valve type.

    Parameters
    ----------
    valve : ValveType
        Valve type; ``valve.wear.erosion_curve_distances`` and ``..._rates`` (both
        set) give its own curve at level 6.

    Returns
    -------
    ErosionCurve
        The type's own curve, or :func:`calibrated_curve`.

    Raises
    ------
    InputRangeError
        If only one of the two curve fields is set, or the curve is malformed.
    """
    d = valve.wear.erosion_curve_distances
    r = valve.wear.erosion_curve_rates
    if d is None and r is None:
        return calibrated_curve()
    if d is None or r is None:
        raise InputRangeError(
            "wear.erosion_curve_rates",
            r,
            "both erosion_curve_distances and erosion_curve_rates, or neither",
        )
    return ErosionCurve(tuple(d), tuple(r), source="user")


@overload
def erosion_rate(
    valve: ValveType, distance: float, level: float = 6.0, mass_flow_ratio: float = 1.0
) -> float: ...
@overload
def erosion_rate(
    valve: ValveType,
    distance: FloatArray,
    level: float = 6.0,
    mass_flow_ratio: float = 1.0,
) -> FloatArray: ...
def erosion_rate(
    valve: ValveType,
    distance: float | FloatArray,
    level: float = 6.0,
    mass_flow_ratio: float = 1.0,
) -> float | FloatArray:
    """Static erosion rate at a nozzle-flapper distance (Figs 11, 15, 16).

    Parameters
    ----------
    valve : ValveType
        Valve type (its own curve, or the calibrated one).
    distance : float or ndarray
        Nozzle-flapper distance :math:`L_d` (eq 20), ``>= 0``. [m]
    level : float, optional
        Contamination level :math:`l` (default 6). [1]
    mass_flow_ratio : float, optional
        Particle mass flow relative to the level's own (Fig 15: linear), > 0. [1]

    Returns
    -------
    float or ndarray
        :math:`E(L_d, l) = E_6(L_d)\\, 2^{l-6}\\, \\dot m/\\dot m_{ref}`.
        [kg m⁻² s⁻¹]

    Raises
    ------
    InputRangeError
        For a negative or non-finite distance, a non-finite level, or a mass-flow
        ratio that is not positive.
    """
    d = np.asarray(distance, dtype=np.float64)
    if not np.all(np.isfinite(d)) or np.any(d < 0.0):
        raise InputRangeError("distance", distance, "finite distances >= 0 [m]")
    if not (math.isfinite(mass_flow_ratio) and mass_flow_ratio > 0.0):
        raise InputRangeError("mass_flow_ratio", mass_flow_ratio, "a finite ratio > 0")
    value = erosion_curve(valve)(d, level) * mass_flow_ratio
    return float(value) if np.ndim(distance) == 0 else np.asarray(value)


def _duty(
    valve: ValveType, current: float | None, duration: float
) -> tuple[float, float]:
    i = valve.supply.rated_current if current is None else float(current)
    if not (math.isfinite(i) and 0.0 < i <= 10.0 * valve.supply.rated_current):
        raise InputRangeError(
            "current", current, "0 < current <= 10 x rated current [A]"
        )
    if not (math.isfinite(duration) and 0.01 <= duration <= 2.0):
        raise InputRangeError("duration", duration, "0.01 <= duration <= 2 s")
    return i, float(duration)


@functools.lru_cache(maxsize=1024)
def _dynamic_rate6(
    valve: ValveType, clearance: float, current: float, duration: float
) -> float:
    t, x = _flapper_motion(_wear_key(valve), clearance, current, duration)
    return time_average_rate(erosion_curve(valve), t, x, clearance)


def dynamic_erosion_rate(
    valve: ValveType,
    clearance: float | None = None,
    level: float = 6.0,
    *,
    current: float | None = None,
    duration: float = DUTY_DURATION,
    mass_flow_ratio: float = 1.0,
) -> float:
    """Dynamic erosion rate of the approached nozzle's flapper face (Fig 13).

    Parameters
    ----------
    valve : ValveType
        Valve type.
    clearance : float or None, optional
        Zero-position clearance :math:`x_{d0}` (eq 19); default the valve's
        initial clearance. [m]
    level : float, optional
        Contamination level :math:`l` (default 6). [1]
    current : float or None, optional
        Duty-cycle current, a step held for ``duration``; default the rated
        60 mA. [A]
    duration : float, optional
        Duty-cycle length, 0.01-2 s (default :data:`DUTY_DURATION`, 0.2 s). [s]
    mass_flow_ratio : float, optional
        Particle mass flow relative to the level's own (Fig 15), > 0. [1]

    Returns
    -------
    float
        :math:`E_d = \\frac{1}{T}\\int_0^T E(x_{d0} - x_d(t), l)\\,dt` with
        :math:`x_d(t)` from :func:`engine.dynamics.simulate`. [kg m⁻² s⁻¹]

    Raises
    ------
    InputRangeError
        On a bad clearance, current, duration, level or mass-flow ratio.
    IntegrationError
        If the dynamics fail.

    Notes
    -----
    The level-6 rate is computed once per valve type (only its dynamics and curve
    matter), clearance and duty, and cached; the level and mass flow scale it
    exactly. The far nozzle (:math:`x_{d0} + x_d`) erodes less and is not
    counted, as in the paper.
    """
    from engine.model import check_clearance

    x0 = check_clearance(valve, clearance)
    i, T = _duty(valve, current, duration)
    if not (math.isfinite(mass_flow_ratio) and mass_flow_ratio > 0.0):
        raise InputRangeError("mass_flow_ratio", mass_flow_ratio, "a finite ratio > 0")
    return float(
        _dynamic_rate6(valve, x0, i, T) * level_factor(level) * mass_flow_ratio
    )


@dataclass(frozen=True, slots=True, eq=False)
class DynamicErosionResponse:
    """Erosion rate along the flapper motion (Fig 13).

    Attributes
    ----------
    t : ndarray
        Times. [s]
    distance : ndarray
        Approached nozzle-flapper distance :math:`x_{d0} - x_d(t)`. [m]
    erosion_rate : ndarray
        Instantaneous erosion rate. [kg m⁻² s⁻¹]
    mean_rate : float
        Time average, the dynamic erosion rate. [kg m⁻² s⁻¹]
    clearance : float
        Zero-position clearance. [m]
    level : float
        Contamination level. [1]
    """

    t: FloatArray
    distance: FloatArray
    erosion_rate: FloatArray
    mean_rate: float
    clearance: float
    level: float


def dynamic_erosion_response(
    valve: ValveType,
    clearance: float | None = None,
    level: float = 6.0,
    *,
    current: float | None = None,
    duration: float = DUTY_DURATION,
) -> DynamicErosionResponse:
    """Time history of the erosion rate over the duty cycle (Fig 13).

    Parameters
    ----------
    valve : ValveType
        Valve type.
    clearance : float or None, optional
        Zero-position clearance; default the initial one. [m]
    level : float, optional
        Contamination level (default 6). [1]
    current : float or None, optional
        Duty current; default the rated one. [A]
    duration : float, optional
        Duty length (default 0.2 s). [s]

    Returns
    -------
    DynamicErosionResponse
        Times, distance, rate and its mean.

    Raises
    ------
    InputRangeError
        On bad arguments (see :func:`dynamic_erosion_rate`).
    IntegrationError
        If the dynamics fail.
    """
    from engine.model import check_clearance

    x0 = check_clearance(valve, clearance)
    i, T = _duty(valve, current, duration)
    t, x = _flapper_motion(_wear_key(valve), x0, i, T)
    distance = x0 - x
    rate = np.asarray(erosion_curve(valve)(distance, level))
    return DynamicErosionResponse(
        t=t,
        distance=distance,
        erosion_rate=rate,
        mean_rate=time_average_rate(erosion_curve(valve), t, x, x0, level),
        clearance=x0,
        level=float(level),
    )


# ----------------------------------------------------------------- clearance table
TABLE_BELOW = 6.0 * MICROMETRE
"""Clearance-table span below the valve's initial clearance. [m]"""
TABLE_ABOVE = 30.0 * MICROMETRE
"""Clearance-table span above the valve's initial clearance. [m]"""
TABLE_STEP = 1.0 * MICROMETRE
"""Clearance-table node spacing. [m]"""


@dataclass(frozen=True, slots=True)
class DynamicRateTable:
    """Dynamic erosion rate (level 6) tabulated against clearance, for fast lookup.

    Attributes
    ----------
    clearances : tuple of float
        Table nodes, increasing; the valve's initial clearance is one of them. [m]
    rates : tuple of float
        :func:`dynamic_erosion_rate` at each node, level 6. [kg m⁻² s⁻¹]
    """

    clearances: tuple[float, ...]
    rates: tuple[float, ...]

    def __call__(self, clearance: float | FloatArray, level: float = 6.0) -> FloatArray:
        """Interpolated dynamic rate (PCHIP in ln E, exact at the nodes).

        Parameters
        ----------
        clearance : float or ndarray
            Zero-position clearance within the table. [m]
        level : float, optional
            Contamination level (default 6). [1]

        Returns
        -------
        ndarray
            Dynamic erosion rate. [kg m⁻² s⁻¹]

        Raises
        ------
        InputRangeError
            If a clearance is outside the table.
        """
        c = np.asarray(clearance, dtype=np.float64)
        lo, hi = self.clearances[0], self.clearances[-1]
        if (
            not np.all(np.isfinite(c))
            or np.any(c < lo * (1 - 1e-12))
            or np.any(c > hi * (1 + 1e-12))
        ):
            raise InputRangeError(
                "clearance", clearance, f"{lo:.4g} m <= clearance <= {hi:.4g} m"
            )
        ln = _table_interpolant(self.clearances, self.rates)(np.clip(c, lo, hi))
        return np.asarray(np.exp(ln) * level_factor(level), dtype=np.float64)


@functools.lru_cache(maxsize=64)
def _table_interpolant(
    clearances: tuple[float, ...], rates: tuple[float, ...]
) -> PchipInterpolator:
    return PchipInterpolator(np.asarray(clearances), np.log(np.asarray(rates)))


@functools.lru_cache(maxsize=64)
def dynamic_rate_table(valve: ValveType) -> DynamicRateTable:
    """Tabulate the dynamic erosion rate against clearance, once per valve type.

    Parameters
    ----------
    valve : ValveType
        Valve type.

    Returns
    -------
    DynamicRateTable
        Nodes every 1 µm from 6 µm below to 30 µm above the initial clearance
        (37 simulations, cached); used by the clearance-feedback mode (eq 19) and
        for initial clearances other than the type's own.

    Raises
    ------
    IntegrationError
        If the dynamics fail at a node.
    """
    from engine.model import MAX_CLEARANCE_FACTOR

    x0 = valve.pilot.initial_clearance
    below = round(TABLE_BELOW / TABLE_STEP)
    above = round(TABLE_ABOVE / TABLE_STEP)
    nodes = [x0 + k * TABLE_STEP for k in range(-below, above + 1)]
    nodes = [c for c in nodes if 0.0 < c <= MAX_CLEARANCE_FACTOR * x0]
    rates = [dynamic_erosion_rate(valve, c) for c in nodes]
    return DynamicRateTable(tuple(nodes), tuple(rates))
