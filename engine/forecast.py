"""Remaining life of a valve under a forecast of its oil (model.md sec 7).

:func:`remaining_life` gives the flight cycles left until the clearance reaches the
failure threshold: the past is integrated as in
:func:`engine.history.clearance_history`, the future follows the known samples
after the as-of count, if any, then a scenario (``hold``, ``schedule`` or explicit
future levels), optionally with the clearance feedback of eq 19.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from engine.exceptions import InputRangeError
from engine.history import (
    OilHistory,
    _clip,
    _known_segments,
    _make,
    _Segments,
    _setup,
)
from engine.life import (
    MAX_LEVEL,
    MIN_LEVEL,
    FloatArray,
    WearMap,
    _array,
    _cycles_for,
    _exposure,
    _positive,
    failure_threshold_clearance,
)
from engine.parameters import ValveType

__all__ = [
    "HOLD",
    "Forecast",
    "RemainingLife",
    "remaining_life",
]

Scenario = Literal["hold", "schedule", "future"]


def _check_scenario(scenario: str) -> str:
    if scenario not in ("hold", "schedule", "future"):
        raise InputRangeError("scenario", scenario, "'hold', 'schedule' or 'future'")
    return scenario


def _period(flights_per_maintenance: float, maintenances_per_level: float) -> float:
    m = _positive("flights_per_maintenance", flights_per_maintenance, "flight cycles")
    n = _positive("maintenances_per_level", maintenances_per_level, "1")
    return m * n


def _check_future(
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
    if not np.all(np.isfinite(fc)) or np.any(np.diff(fc) <= 0):
        raise InputRangeError(
            "future_cycles", fc.tolist(), "strictly increasing flight-cycle counts"
        )
    if not np.all(np.isfinite(fl)) or np.any(fl < MIN_LEVEL) or np.any(fl > MAX_LEVEL):
        raise InputRangeError("future_levels", fl.tolist(), "levels from -2 to 12")
    return fc, fl


@dataclass(frozen=True, slots=True)
class Forecast:
    """How the oil's contamination goes on after the last sample (the scenario).

    Attributes
    ----------
    scenario : {"hold", "schedule", "future"}
        Levels after the last sample: ``"hold"`` (default) keeps the last level;
        ``"schedule"`` is the paper's, one level worse every
        ``flights_per_maintenance * maintenances_per_level`` cycles counted from
        the last sample (at most level 12); ``"future"`` follows
        ``future_cycles``/``future_levels`` (linear between, the last held).
    future_cycles : array_like or None
        Scenario ``"future"`` only: strictly increasing flight-cycle counts, all
        after the last sample (checked against the history when it is used);
        stored as a tuple of float. [flight cycles]
    future_levels : array_like or None
        Scenario ``"future"`` only: the level at each of ``future_cycles``, -2 to
        12; stored as a tuple of float. [1]
    flights_per_maintenance : float
        :math:`M` of the schedule, > 0 (default 500). [flight cycles]
    maintenances_per_level : float
        :math:`n_i` of the schedule, > 0 (default 10). [1]

    Raises
    ------
    InputRangeError
        On an unknown scenario, future levels without scenario ``"future"`` (or
        the reverse), malformed future counts or levels, or a schedule period
        that is not a finite positive number; the message names the field.
    """

    scenario: Scenario = "hold"
    future_cycles: npt.ArrayLike | None = None
    future_levels: npt.ArrayLike | None = None
    flights_per_maintenance: float = 500
    maintenances_per_level: float = 10

    def __post_init__(self) -> None:
        _check_scenario(self.scenario)
        fc, fl = _check_future(self.scenario, self.future_cycles, self.future_levels)
        if fc is not None and fl is not None:
            object.__setattr__(self, "future_cycles", tuple(fc.tolist()))
            object.__setattr__(self, "future_levels", tuple(fl.tolist()))
        _period(self.flights_per_maintenance, self.maintenances_per_level)

    @property
    def period(self) -> float:
        """Flight cycles between two steps of the schedule, M n_i. [flight cycles]"""
        return _period(self.flights_per_maintenance, self.maintenances_per_level)


HOLD = Forecast()
"""The default forecast: the last sample's level holds."""


def _future_after(
    h: OilHistory, forecast: Forecast
) -> tuple[FloatArray | None, FloatArray | None]:
    """The future counts and levels, checked to come after the last sample."""
    if forecast.future_cycles is None or forecast.future_levels is None:
        return None, None
    fc = np.asarray(forecast.future_cycles, dtype=np.float64)
    if fc[0] <= h.cycles[-1]:
        raise InputRangeError(
            "future_cycles",
            fc.tolist(),
            f"strictly increasing counts after the last sample ({h.cycles[-1]:g})",
        )
    return fc, np.asarray(forecast.future_levels, dtype=np.float64)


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


def _paths(
    h: OilHistory,
    as_of: float,
    scenario: str,
    period: float,
    future_cycles: FloatArray | None,
    future_levels: FloatArray | None,
) -> tuple[_Segments, _Segments]:
    """History segments (install to as-of) and forecast segments (as-of onward).

    One level path for both: the known samples, then the scenario from the last
    sample on. So under ``schedule`` an as-of count after the last sample sees the
    scheduled levels in the past as well as in the future (a stale last sample
    does not hold its level for the past while the forecast starts higher); under
    ``hold`` this is the last level held, as in :func:`engine.history._past`.
    """
    scen = _scenario_segments(h, scenario, period, future_cycles, future_levels)
    path = _known_segments(h, scen)
    return _clip(path, h.install_cycles, as_of), _clip(path, as_of, math.inf)


def _crossing(
    future: _Segments,
    needed: FloatArray,
    noise: FloatArray | None,
    first: int = 0,
    levels: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Cycles along ``future`` until the exposure reaches ``needed`` (per draw).

    Levels are laid out segments x draws (``noise`` is samples x draws);
    ``levels``: ``future.levels(noise, first)`` when the caller has it already.
    """
    a, b = future.levels(noise, first) if levels is None else levels
    draws = needed.shape[0]
    if future.length.size == 1 and not math.isfinite(float(future.length[0])):
        # one open-ended segment at a constant level (``hold``, or after the last
        # known level): the general path below reduces to exactly this quotient
        # (its slope is 0, so the log1p factor of _cycles_for is 1)
        rate = np.exp2(np.subtract(a[0], 6.0))
        held: FloatArray = np.divide(needed, rate)
        held[needed <= 0.0] = 0.0
        return held
    if a.ndim == 1:
        a = a[:, None]
        b = b[:, None]
    if a.shape[1] != draws:
        a = np.broadcast_to(a, (a.shape[0], draws))
    if b.shape[1] != draws:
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


def remaining_life(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    *,
    install_cycles: float = 0.0,
    initial_clearance: float | None = None,
    as_of_cycles: float | None = None,
    forecast: Forecast = HOLD,
    feedback: bool = False,
    threshold: float | None = None,
    depth_per_cycle: float | None = None,
    sample_ids: Sequence[str] | None = None,
    level_steps: npt.ArrayLike | None = None,
) -> RemainingLife:
    """Flight cycles left until the clearance reaches the failure threshold.

    Parameters
    ----------
    valve : ValveType or None
        Valve type (may be ``None`` with ``depth_per_cycle``, ``threshold`` and
        ``initial_clearance`` given).
    cycles, levels : array_like
        Oil samples: flight-cycle counts and levels (see
        :func:`engine.history.clearance_history`).
    install_cycles : float, optional
        Count at install (default 0). [flight cycles]
    initial_clearance : float or None, optional
        Clearance at install; default the type's. [m]
    as_of_cycles : float or None, optional
        Count to forecast from; default the last sample's. [flight cycles]
    forecast : Forecast, optional
        Levels after the last sample (default :data:`HOLD`, the last level held).
    feedback : bool, optional
        Clearance feedback (eq 19): the dynamic rate follows the clearance
        (default False, the paper's mode).
    threshold : float or None, optional
        Failure clearance; default the type's (eq 24, cached). [m]
    depth_per_cycle : float or None, optional
        :math:`k` at level 6; default the valve's. [m per flight cycle]
    sample_ids : sequence of str, optional
        Sample identifiers for error messages.
    level_steps : array_like, optional
        Counts where the level steps (flush, fluid change): see
        :func:`engine.history.validate_history`. [flight cycles]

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
    The past (install to as-of) is integrated as in
    :func:`engine.history.clearance_history`; the forecast follows the known samples
    after the as-of count, if any, then the scenario. Both are exact closed forms;
    the crossing is found by inverting the closed form within the segment where the
    exposure reaches
    :math:`G(x_{fail}) - G(x)` (paper mode: :math:`(x_{fail} - x)/k`).
    """
    prep = _prepare(
        valve,
        cycles,
        levels,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        forecast,
        feedback,
        threshold,
        depth_per_cycle,
        sample_ids,
        level_steps,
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
    forecast: Forecast,
    feedback: bool,
    threshold: float | None,
    depth_per_cycle: float | None,
    sample_ids: Sequence[str] | None,
    level_steps: npt.ArrayLike | None = None,
) -> _Prepared:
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
        level_steps,
    )
    th = _threshold(valve, threshold)
    fc, fl = _future_after(h, forecast)
    past, future = _paths(h, a, forecast.scenario, forecast.period, fc, fl)
    return _Prepared(h, a, x0, wm, th, forecast.scenario, feedback, past, future)


def _health(x: float, x0: float, th: float) -> float:
    """:func:`engine.threshold.health_index` of one clearance, in floats (the same
    arithmetic, without the array calls; on every answer)."""
    if th > x0:
        return min(max((th - x) / (th - x0), 0.0), 1.0)
    return 1.0 if x < th else 0.0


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
        health=_health(x, x0, th),
        failed=x >= th,
        scenario=p.scenario,
        feedback=p.feedback,
        samples=int(h.cycles.size),
        last_sample_flight_cycles=float(h.cycles[-1]),
        last_level=float(h.levels[-1]),
    )
