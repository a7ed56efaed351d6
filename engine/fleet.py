"""Remaining life of a fleet of valves of one type at once, vectorised.

:func:`fleet_remaining_life` evaluates the closed forms of
:func:`engine.forecast.remaining_life` for every valve with array operations and
ranks the valves by remaining flight cycles (:class:`FleetRemainingLife`);
:func:`fleet_life_distribution` adds the Monte Carlo quantiles of every valve in one
vectorised pass (:class:`FleetLifeDistribution`, the due list's p05).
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
    _cycles_for,
    _exposure,
    valve_depth_per_cycle,
    wear_map,
)
from engine.parameters import ValveType
from engine.threshold import health_index
from engine.threshold_distribution import ThresholdDistribution
from engine.uncertainty import Uncertainty

__all__ = [
    "FLEET_DRAWS",
    "QUANTILE_LEVELS",
    "FleetLifeDistribution",
    "FleetRemainingLife",
    "fleet_life_distribution",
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
    failure_flight_cycles : ndarray
        Predicted count at failure: the as-of count plus the remaining cycles, or,
        for a failed valve, the count where its clearance reached the threshold
        (NaN without samples, or failed under clearance feedback). [flight cycles]
    """

    remaining_flight_cycles: npt.NDArray[np.int64]
    remaining_flight_cycles_exact: FloatArray
    clearance: FloatArray
    erosion: FloatArray
    health: FloatArray
    failed: npt.NDArray[np.bool_]
    ranking: npt.NDArray[np.intp]
    threshold: float
    failure_flight_cycles: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class _Fleet:
    """A fleet's checked inputs and per-valve exposure terms (internal)."""

    n_valves: int
    has: npt.NDArray[np.bool_]
    cycles: FloatArray
    levels: FloatArray
    owner: npt.NDArray[np.intp]
    offsets: npt.NDArray[np.intp]
    install: FloatArray
    c_first: FloatArray
    l_first: FloatArray
    c_last: FloatArray
    l_last: FloatArray
    as_of: FloatArray
    x0: FloatArray
    threshold: float
    k: FloatArray | None
    pair: FloatArray
    between: FloatArray
    pre: FloatArray
    tail: FloatArray
    exposure: FloatArray
    clearance: FloatArray
    needed: FloatArray
    scenario: str
    period: float


def _per_valve(name: str, value: npt.ArrayLike, n: int) -> FloatArray:
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
    if not np.all(np.isfinite(arr)):
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise InputRangeError(name, float(arr[i]), "finite values", f"valve #{i}")
    return arr


def _prepare_fleet(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    offsets: npt.ArrayLike,
    install_cycles: npt.ArrayLike,
    initial_clearance: npt.ArrayLike | None,
    as_of_cycles: npt.ArrayLike | None,
    forecast: Forecast,
    feedback: bool,
    threshold: float | None,
    depth_per_cycle: npt.ArrayLike | None,
    valve_ids: Sequence[str] | None,
) -> _Fleet:
    """Check the fleet's inputs and compute the per-valve exposure terms."""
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

    return _Fleet(
        n_valves=n_valves,
        has=has,
        cycles=c,
        levels=lv,
        owner=owner,
        offsets=off,
        install=install,
        c_first=c_first,
        l_first=l_first,
        c_last=c_last,
        l_last=l_last,
        as_of=as_of,
        x0=x0,
        threshold=th,
        k=None if feedback else k,
        pair=pair,
        between=between.astype(np.float64),
        pre=np.where(has, (np.nan_to_num(c_first) - install) * rate_first, 0.0),
        tail=np.where(has, (as_of - np.nan_to_num(c_last)) * onesl, 0.0),
        exposure=expo,
        clearance=x,
        needed=needed,
        scenario=scenario,
        period=period,
    )


def _left(
    f: _Fleet,
    needed: FloatArray,
    rows: slice | None = None,
    shift: FloatArray | None = None,
) -> FloatArray:
    """Cycles from the as-of count until ``needed`` level-6 cycles of exposure have
    accumulated, for the valves ``rows`` (default all); ``needed`` is shaped (V,)
    or (V, D), and ``shift`` (D,) adds a level error to every future level."""
    sel = slice(None) if rows is None else rows
    l_last = np.nan_to_num(f.l_last[sel])
    as_of = f.as_of[sel]
    c_last = np.nan_to_num(f.c_last[sel])
    n_valves = l_last.size
    n = needed if shift is None else needed / np.exp2(shift)[None, :]
    if f.scenario == "hold":
        onesl = np.exp2(l_last - 6.0)
        out: FloatArray = n / (onesl if n.ndim == 1 else onesl[:, None])
        return out
    steps = int(max(1, math.ceil(MAX_LEVEL - MIN_LEVEL))) + 1
    since = np.maximum(as_of - c_last, 0.0)
    j0 = np.floor(since / f.period)
    into = since - j0 * f.period
    step = np.arange(steps)[None, :]
    cap = np.maximum(MAX_LEVEL, l_last)[:, None]
    lvl = np.minimum(l_last[:, None] + j0[:, None] + step, cap)
    length = np.full((n_valves, steps), f.period)
    length[:, 0] = f.period - into
    length[:, -1] = np.inf
    rate = np.exp2(lvl - 6.0)
    cum = np.cumsum(length[:, :-1] * rate[:, :-1], axis=1)
    before = np.concatenate((np.zeros((n_valves, 1)), cum), axis=1)
    len_before = np.concatenate(
        (np.zeros((n_valves, 1)), np.cumsum(length[:, :-1], axis=1)), axis=1
    )
    if n.ndim == 1:
        idx = np.sum(cum < n[:, None], axis=1)
        r1 = np.arange(n_valves)
        out = len_before[r1, idx] + (n - before[r1, idx]) / rate[r1, idx]
        return out
    idx = np.sum(cum[:, None, :] < n[:, :, None], axis=2)
    r2 = np.arange(n_valves)[:, None]
    out = len_before[r2, idx] + (n - before[r2, idx]) / rate[r2, idx]
    return out


def _crossing(f: _Fleet) -> FloatArray:
    """Flight-cycle count where each failed valve's clearance reached the threshold
    (the past, exactly: the history's exposure inverted in the interval where it
    crossed); NaN for a valve not failed or without samples."""
    n_valves = f.n_valves
    out = np.full(n_valves, np.nan)
    if f.k is None or f.cycles.size == 0:
        return out
    failed = f.has & (f.clearance >= f.threshold)
    if not failed.any():
        return out
    target = (f.threshold - f.x0) / f.k  # level-6 cycles of exposure to the threshold
    first = f.offsets[:-1]
    # exposure from install to each sample: the pre-install segment plus the pairs
    # of the valve before it (an exclusive cumulative sum within each valve)
    excl = np.cumsum(f.pair) - f.pair
    cum = f.pre[f.owner] + excl - excl[first[f.owner]]
    reached = cum >= target[f.owner]
    for_valve = np.where(reached, f.owner, n_valves)
    first_reach = np.full(n_valves + 1, f.cycles.size, dtype=np.intp)
    np.minimum.at(first_reach, for_valve, np.arange(f.cycles.size))
    first_reach = first_reach[:-1]
    # not reached by the last sample: in the tail at the last level
    in_tail = failed & (first_reach >= f.offsets[1:])
    last = np.clip(f.offsets[1:] - 1, 0, f.cycles.size - 1)
    rate_last = np.exp2(np.nan_to_num(f.l_last) - 6.0)
    out = np.where(
        in_tail,
        np.nan_to_num(f.c_last) + (target - cum[last]) / rate_last,
        out,
    )
    # before the first sample: the first sample's level since install
    i = np.minimum(first_reach, f.cycles.size - 1)
    at_first = failed & ~in_tail & (first_reach == first)
    rate_first = np.exp2(np.nan_to_num(f.l_first) - 6.0)
    out = np.where(at_first, f.install + target / rate_first, out)
    # between samples i-1 and i: the level linear in between
    mid = failed & ~in_tail & ~at_first
    j = np.maximum(i - 1, 0)
    a = f.levels[j]
    n = f.cycles[i] - f.cycles[j]
    slope = np.where(n > 0, (f.levels[i] - a) / np.where(n > 0, n, 1.0), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        inside = _cycles_for(np.maximum(target - cum[j], 0.0), a, slope)
    out = np.where(mid, f.cycles[j] + np.minimum(inside, n), out)
    return out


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
    f = _prepare_fleet(
        valve,
        cycles,
        levels,
        offsets,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        forecast,
        feedback,
        threshold,
        depth_per_cycle,
        valve_ids,
    )
    has, x, x0, th, needed = f.has, f.clearance, f.x0, f.threshold, f.needed
    left = _left(f, needed)
    failed = has & (x >= th)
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
        failed=failed,
        ranking=np.argsort(left, kind="stable").astype(np.intp),
        threshold=th,
        failure_flight_cycles=np.where(
            failed, _crossing(f), np.where(has, f.as_of + left, np.nan)
        ),
    )


# ------------------------------------------------------- fleet Monte Carlo (p05)
FLEET_DRAWS = 1024
"""Default draws of :func:`fleet_life_distribution` per valve.

The p05 of 1024 draws is within about 1.4 percentage points of the true 5 %
quantile.
"""
QUANTILE_LEVELS: FloatArray = np.linspace(0.0, 1.0, 101)
"""Probability levels of the quantile grid of :class:`FleetLifeDistribution`."""


@dataclass(frozen=True, slots=True, eq=False)
class FleetLifeDistribution:
    """Result of :func:`fleet_life_distribution` (one row per valve).

    Attributes
    ----------
    deterministic : FleetRemainingLife
        The answers without uncertainty (:func:`fleet_remaining_life`).
    levels : ndarray
        Probability levels of the quantile grid, 0 to 1 in steps of 0.01. [1]
    quantiles : ndarray
        Remaining flight cycles at each level, shaped (valves, levels), numpy's
        "linear" quantile of the draws; NaN rows for valves without samples.
        [flight cycles]
    probability_failed : ndarray
        Share of draws already past their threshold; NaN without samples. [1]
    uncertainty : Uncertainty
        The settings used.
    """

    deterministic: FleetRemainingLife
    levels: FloatArray
    quantiles: FloatArray
    probability_failed: FloatArray
    uncertainty: Uncertainty

    def quantile(self, q: float) -> FloatArray:
        """Remaining flight cycles at probability ``q`` (0.05 is p05).

        Parameters
        ----------
        q : float
            Probability level, 0 to 1. [1]

        Returns
        -------
        ndarray
            One value per valve, interpolated on the grid. [flight cycles]
        """
        if not 0.0 <= q <= 1.0:
            raise InputRangeError("q", q, "a probability from 0 to 1")
        pos = q * (self.levels.size - 1)
        lo = math.floor(pos + 1e-9)
        hi = min(lo + 1, self.levels.size - 1)
        w = max(pos - lo, 0.0)
        out: FloatArray = self.quantiles[:, lo] * (1.0 - w) + self.quantiles[:, hi] * w
        return out

    def probability_within(self, cycles: npt.ArrayLike) -> FloatArray:
        """Probability that each valve fails within ``cycles`` more flight cycles.

        Parameters
        ----------
        cycles : array_like
            Flight cycles from each valve's as-of count, per valve or one for all;
            a negative value gives the probability of having failed already.
            [flight cycles]

        Returns
        -------
        ndarray
            :math:`P(\\mathrm{remaining} \\le n)`, read off the quantile grid by
            linear interpolation (resolution 0.01); NaN without samples. [1]
        """
        n_valves = self.quantiles.shape[0]
        n = np.broadcast_to(np.asarray(cycles, dtype=np.float64), (n_valves,))
        q = self.quantiles
        below = np.sum(q <= n[:, None], axis=1)
        top = self.levels.size
        lo = np.clip(below - 1, 0, top - 1)
        hi = np.clip(below, 0, top - 1)
        rows = np.arange(n_valves)
        q_lo, q_hi = q[rows, lo], q[rows, hi]
        span = q_hi - q_lo
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(span > 0, (n - q_lo) / np.where(span > 0, span, 1.0), 0.0)
        p = self.levels[lo] + frac * (self.levels[hi] - self.levels[lo])
        p = np.where(below == 0, 0.0, np.where(below >= top, 1.0, p))
        p = np.where(n < 0, self.probability_failed, p)
        out: FloatArray = np.where(np.isnan(q[:, 0]), np.nan, p)
        return out


def fleet_life_distribution(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    offsets: npt.ArrayLike,
    *,
    install_cycles: npt.ArrayLike = 0.0,
    initial_clearance: npt.ArrayLike | None = None,
    as_of_cycles: npt.ArrayLike | None = None,
    forecast: Forecast = HOLD,
    threshold: float | None = None,
    depth_per_cycle: npt.ArrayLike | None = None,
    valve_ids: Sequence[str] | None = None,
    uncertainty: Uncertainty | None = None,
    block: int = 512,
    threshold_distribution: ThresholdDistribution | None = None,
) -> FleetLifeDistribution:
    """Remaining-life quantiles of many valves of one type in one vectorised pass.

    The arguments before ``uncertainty`` are those of :func:`fleet_remaining_life`
    (without clearance feedback).

    Parameters
    ----------
    valve : ValveType or None
        Valve type shared by the fleet.
    cycles, levels : array_like
        All valves' samples, flat (CSR layout). [flight cycles], [1]
    offsets : array_like of int
        ``V + 1`` non-decreasing offsets.
    install_cycles : array_like, optional
        Count at install. [flight cycles]
    initial_clearance : array_like or None, optional
        Clearance at install. [m]
    as_of_cycles : array_like or None, optional
        Count to forecast from. [flight cycles]
    forecast : Forecast, optional
        ``"hold"`` or ``"schedule"``.
    threshold : float or None, optional
        Failure clearance. [m]
    depth_per_cycle : array_like or None, optional
        :math:`k` per valve or one. [m per flight cycle]
    valve_ids : sequence of str, optional
        Valve identifiers for error messages.
    uncertainty : Uncertainty, optional
        Spreads and seed of :class:`engine.uncertainty.Uncertainty`; default
        ``Uncertainty(draws=FLEET_DRAWS)`` (1024 draws).
    block : int, optional
        Valves per array operation (bounds memory: ``block x draws`` doubles per
        intermediate; default 512).
    threshold_distribution : ThresholdDistribution, optional
        The type's threshold distribution: each draw takes its threshold from it
        (shifted by ``threshold - nominal``), as
        :func:`engine.uncertainty.remaining_life_distribution` does; default
        normal around the threshold with ``threshold_sigma``.

    Returns
    -------
    FleetLifeDistribution
        The deterministic answers and the quantile grid per valve.

    Raises
    ------
    InputRangeError
        As :func:`fleet_remaining_life`.

    Notes
    -----
    Each draw :math:`d` takes, as :func:`engine.uncertainty.
    remaining_life_distribution` does, an erosion-rate factor
    :math:`f_d = e^{\\sigma_{\\ln} z_d}`, a threshold :math:`x_{th} + \\sigma_{th}
    z'_d` and a level error :math:`e_d` uniform in :math:`\\pm` the half-width. The
    level error applies to the last sample's level (the exposure since it and
    every future level, where it matters most); the exposure between samples is
    taken at the reported levels (the factor's spread dominates it). With the
    exposure :math:`E` (level-6 cycles) the clearance is :math:`x = x_0 + k f_d E`
    and the remaining cycles are those that accumulate :math:`(x_{th,d} - x)/(k
    f_d)` more exposure at the future levels shifted by :math:`e_d`. The same
    standard draws serve every valve (common random numbers), so the whole fleet
    is a few array operations on ``block x draws`` arrays, no per-valve loop.
    """
    u = Uncertainty(draws=FLEET_DRAWS) if uncertainty is None else uncertainty
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise InputRangeError("block", block, "an integer >= 1")
    f = _prepare_fleet(
        valve,
        cycles,
        levels,
        offsets,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        forecast,
        False,
        threshold,
        depth_per_cycle,
        valve_ids,
    )
    det = fleet_remaining_life(
        valve,
        cycles,
        levels,
        offsets,
        install_cycles=install_cycles,
        initial_clearance=initial_clearance,
        as_of_cycles=as_of_cycles,
        forecast=forecast,
        threshold=threshold,
        depth_per_cycle=depth_per_cycle,
        valve_ids=valve_ids,
    )
    assert f.k is not None
    rng = np.random.default_rng(u.seed)
    factor = np.exp(u.erosion_sigma_ln * rng.standard_normal(u.draws))[None, :]
    if threshold_distribution is None:
        th = f.threshold + u.threshold_sigma * rng.standard_normal(u.draws)[None, :]
    else:
        u_cal, u_unit = rng.uniform(0.0, 1.0, (2, u.draws))
        th = threshold_distribution.sample(u_cal, u_unit)[None, :] + (
            f.threshold - float(threshold_distribution.nominal)
        )
    if u.class_reading == "upper_bound":  # the level lies in (k - 1, k]
        shift = -rng.uniform(0.0, 1.0, u.draws)
    else:
        shift = u.level_halfwidth * rng.uniform(-1.0, 1.0, u.draws)
    tail_scale = np.exp2(shift)[None, :]
    n_valves = f.n_valves
    levels_q = QUANTILE_LEVELS
    grid = np.full((n_valves, levels_q.size), np.nan)
    p_failed = np.full(n_valves, np.nan)
    pos = levels_q * (u.draws - 1)
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, u.draws - 1)
    w = pos - lo
    for start in range(0, n_valves, block):
        rows = slice(start, min(start + block, n_valves))
        k = f.k[rows, None]
        past = f.between[rows] + f.pre[rows]
        expo = past[:, None] + f.tail[rows, None] * tail_scale
        x = f.x0[rows, None] + k * factor * expo
        needed = (th - x) / (k * factor)
        left = _left(f, needed, rows, shift)
        left = np.where(needed <= 0.0, 0.0, left)
        left.sort(axis=1)
        block_grid = left[:, lo] * (1.0 - w) + left[:, hi] * w
        has = f.has[rows]
        grid[rows] = np.where(has[:, None], block_grid, np.nan)
        p_failed[rows] = np.where(has, np.mean(x >= th, axis=1), np.nan)
    return FleetLifeDistribution(
        deterministic=det,
        levels=levels_q,
        quantiles=grid,
        probability_failed=p_failed,
        uncertainty=u,
    )
