"""Remaining life of a fleet of valves of one type at once, vectorised.

:func:`fleet_remaining_life` evaluates the closed forms of
:func:`engine.forecast.remaining_life` for every valve with array operations and
ranks the valves by remaining flight cycles (:class:`FleetRemainingLife`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from engine.erosion import dynamic_rate_table
from engine.exceptions import InputRangeError
from engine.forecast import HOLD, Forecast, _threshold
from engine.life import (
    MAX_LEVEL,
    MIN_LEVEL,
    FloatArray,
    _array,
    _exposure,
    valve_depth_per_cycle,
    wear_map,
)
from engine.parameters import ValveType
from engine.threshold import health_index

__all__ = [
    "FleetRemainingLife",
    "fleet_remaining_life",
]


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
    forecast: Forecast = HOLD,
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
    forecast : Forecast, optional
        Scenario ``"hold"`` (default, :data:`engine.forecast.HOLD`) or
        ``"schedule"``, as :func:`engine.forecast.remaining_life`.
    feedback : bool, optional
        Clearance feedback (eq 19), default False.
    threshold : float or None, optional
        Failure clearance; default the type's. [m]
    depth_per_cycle : array_like or None, optional
        :math:`k` per valve or one; default the type's rate at each valve's
        initial clearance (:func:`engine.life.valve_depth_per_cycle`, the table
        elsewhere). [m per flight cycle]
    valve_ids : sequence of str, optional
        Valve identifiers for error messages.

    Returns
    -------
    FleetRemainingLife
        Per-valve answers and the ranking.

    Raises
    ------
    InputRangeError
        For a ``"future"`` forecast, malformed offsets, non-finite values, levels
        out of range, a sample before its valve's install count, two samples of a
        valve at one count with different levels, or an as-of count before a
        valve's last sample; the message names the valve and sample.

    Notes
    -----
    Same closed forms as :func:`engine.forecast.remaining_life`, evaluated for all
    samples with array operations (a sort, segment sums by ``np.add.reduceat`` and a
    valves-by-steps matrix for the schedule).
    """
    scenario = forecast.scenario
    if scenario == "future":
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
    period = forecast.period

    # exposure: between consecutive samples of a valve, before the first, after last
    pair = np.zeros(c.size)
    if c.size > 1:
        pair[:-1] = np.where(same_valve, _exposure(dc, lv[:-1], lv[1:]), 0.0)
    between = np.bincount(owner, weights=pair, minlength=n_valves)
    rate_first = np.exp2(np.nan_to_num(l_first) - 6.0)
    onesl = np.exp2(np.nan_to_num(l_last) - 6.0)
    expo = between + (np.nan_to_num(c_first) - install) * rate_first
    since = np.maximum(as_of - np.nan_to_num(c_last), 0.0)
    if scenario == "schedule":
        # the past after the last sample follows the schedule too (one level
        # path for the past and the future, as engine.forecast)
        n_steps = math.ceil(MAX_LEVEL - MIN_LEVEL) + 1
        j_past = np.floor(since / period)
        top = np.maximum(MAX_LEVEL, np.nan_to_num(l_last))
        s = np.arange(n_steps)[None, :]
        lvl_s = np.minimum(np.nan_to_num(l_last)[:, None] + s, top[:, None])
        full = np.clip(j_past[:, None] - s, 0.0, 1.0)
        after = (
            period * np.sum(full * np.exp2(lvl_s - 6.0), axis=1)
            + np.maximum(j_past - n_steps, 0.0) * period * np.exp2(top - 6.0)
            + (since - j_past * period)
            * np.exp2(np.minimum(np.nan_to_num(l_last) + j_past, top) - 6.0)
        )
    else:
        after = since * onesl
    expo = np.where(has, expo + after, 0.0)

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

    if scenario == "hold":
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
