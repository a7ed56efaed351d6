"""Compiled conditioned quantiles of one remaining-life Monte Carlo (model.md sec 7).

A compiled mirror of :meth:`engine.uncertainty._Sample.conditioned_quantiles`,
:meth:`~engine.uncertainty._Sample.conditioned_probability_failed` and
:meth:`~engine.uncertainty._Sample.probability_failed` for the common answer:
paper mode (:math:`x = x_0 + k \\Lambda`), the future one open-ended segment at
a constant level per draw (``hold``, or after the last known level), the answer
conditioned on survival to a count. The numpy path evaluates its conditional
CDFs in some forty array operations per answer, each on a few thousand numbers,
so its time is the operations' call overhead; here the same arithmetic runs in
one compiled call (numba, machine code cached on disk).

The same formulas in the same order, element by element: the normal CDF from
the same table (:data:`engine.uncertainty._CDF_TABLE`), the same order
statistics and interpolation. Only the sums differ in their rounding (numpy
adds pairwise, here in sequence), so the quantiles agree with the numpy path's
to about 1e-12 of their value (tested), far inside the Monte Carlo's error.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["conditioned_answer", "warm_up"]

FloatArray = npt.NDArray[np.float64]

_F = TypeVar("_F", bound=Callable[..., Any])

_TINY = 1e-300
"""The smallest exposure a logarithm is taken of (:func:`engine.uncertainty._log`)."""


def _jit(fn: _F) -> _F:
    """Compile ``fn`` in nopython mode, machine code cached on disk."""
    return cast(_F, numba.njit(cache=True, nogil=True)(fn))


@_jit
def _phi(pos: float, table: FloatArray, diff: FloatArray, n: float) -> float:
    """The tabulated normal CDF at table position ``pos``
    (:func:`engine.uncertainty._normal_cdf`)."""
    t = max(pos, 0.0)
    t = min(t, n)
    i = int(t)
    t -= i
    t *= diff[i]
    t += table[i]
    return float(t)


@_jit
def _log(x: float) -> float:
    return math.log(max(x, _TINY))


@_jit
def _grid(
    row: FloatArray, keep: FloatArray, probs: FloatArray, levels: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Sorted unique weighted quantiles of ``row`` (weights ``keep``) at
    ``probs`` (:func:`engine.uncertainty._weighted_quantile`, mid-point rule),
    and those at ``levels`` (where the search for each level starts)."""
    order = np.argsort(row)
    w = keep[order]
    cw = np.cumsum(w) - 0.5 * w
    cw /= cw[-1] + 0.5 * w[-1]
    ordered = row[order]
    q = np.sort(np.interp(probs, cw, ordered))
    out = np.empty(q.size)
    m = 0
    for j in range(q.size):
        if m == 0 or q[j] != out[m - 1]:
            out[m] = q[j]
            m += 1
    return out[:m], np.interp(levels, cw, ordered)


_LOG_E, _LOG_GF, _BOUND, _GONE, _SPAN, _EXPOSURE, _RATE = range(7)
"""Rows of the per-draw terms the CDFs share (:func:`_kernel` fills them)."""


@_jit
def _joint(
    r: int,
    q: float,
    pre: FloatArray,
    x0: float,
    k: float,
    scale: float,
    shift: float,
    table: FloatArray,
    diff: FloatArray,
) -> float:
    """The draws' mean of P(answer ``r`` <= ``q`` and survival): ``r`` 0
    clearance, 1 remaining cycles, 2 health (``_Sample._joint_cdfs``); ``pre``
    the per-draw terms (rows ``_LOG_E`` ...)."""
    d = pre.shape[1]
    n_table = float(table.size - 2)
    log_e, log_gf, gone = pre[_LOG_E], pre[_LOG_GF], pre[_GONE]
    s = 0.0
    if r == 0:
        log_g = _log((q - x0) / k)
        bound = pre[_BOUND]
        for i in range(d):
            t = min(log_g - log_e[i], bound[i])
            s += 1.0 - _phi(-shift - t * scale, table, diff, n_table)
    elif r == 1:
        qq = max(q, 0.0)
        rate, exposure = pre[_RATE], pre[_EXPOSURE]
        for i in range(d):
            have = _log(rate[i] * qq + exposure[i])
            v = _phi((have * scale - shift) - log_gf[i] * scale, table, diff, n_table)
            s += max(v - gone[i], 0.0)
    else:
        # the exposure to health q is (th - x0)(1 - q)/k: its logarithm the sum
        # of a per-grid-point and a per-draw (``_SPAN``) term
        log_q = _log(1.0 - min(max(q, 0.0), 1.0))
        span = pre[_SPAN]
        for i in range(d):
            log_g = log_q + span[i]
            v = _phi((log_e[i] * scale - shift) - log_g * scale, table, diff, n_table)
            s += max(v - gone[i], 0.0)
    return float(s / d)


@_jit
def _cdf_at(
    p: FloatArray,
    j: int,
    r: int,
    grid: FloatArray,
    norm: float,
    pre: FloatArray,
    x0: float,
    k: float,
    scale: float,
    shift: float,
    table: FloatArray,
    diff: FloatArray,
) -> float:
    """The conditioned CDF of answer ``r`` at grid point ``j``: ``p[j]``,
    evaluated (and kept there) the first time it is asked for."""
    if np.isnan(p[j]):
        joint = _joint(r, grid[j], pre, x0, k, scale, shift, table, diff)
        p[j] = min(joint / norm, 1.0)
    return float(p[j])


@_jit
def _kernel(
    x: FloatArray,
    left: FloatArray,
    health: FloatArray,
    exposure: FloatArray,
    survival_exposure: FloatArray,
    failure_exposure: FloatArray,
    threshold: FloatArray,
    future_rate: FloatArray,
    x0: float,
    k: float,
    sigma: float,
    levels: FloatArray,
    probs: FloatArray,
    table: FloatArray,
    diff: FloatArray,
    lo: float,
    step: float,
    out: FloatArray,
) -> tuple[float, float, float]:
    """Fill ``out`` (3 x levels: clearance, remaining, health) and give
    (surviving share, conditioned and unconditioned failed probability); a
    surviving share of 0 leaves ``out`` unset.

    Each CDF is monotone in its argument (every draw's term is, and rounded
    sums of larger terms are not smaller), so the interpolation at a level needs
    only the two grid points around it: they are found from the grid point at
    the level itself, stepping outward, each CDF evaluated once at most (the
    numpy path evaluates the whole grid; the answer is the same)."""
    d = x.size
    n_table = float(table.size - 2)
    scale = 1.0 / (sigma * step)
    shift = lo / step
    pre = np.empty((7, d))
    keep = np.empty(d)
    total = 0.0
    now_sum = 0.0
    joint_sum = 0.0
    for i in range(d):
        log_e = _log(exposure[i])
        log_gf = _log(failure_exposure[i])
        log_s = _log(survival_exposure[i])
        gone = _phi((log_s * scale - shift) - log_gf * scale, table, diff, n_table)
        pre[_LOG_E, i] = log_e
        pre[_LOG_GF, i] = log_gf
        pre[_BOUND, i] = log_gf - log_s
        pre[_GONE, i] = gone
        pre[_SPAN, i] = _log(threshold[i] - x0) - math.log(k)
        pre[_EXPOSURE, i] = exposure[i]
        pre[_RATE, i] = future_rate[i]
        keep[i] = 1.0 - gone
        total += keep[i]
        now = _phi((log_e * scale - shift) - log_gf * scale, table, diff, n_table)
        now_sum += now
        joint_sum += max(now - gone, 0.0)
    if total <= 0.0:
        return total, 1.0, now_sum / d
    norm = total / d
    for r in range(3):
        row = x if r == 0 else (left if r == 1 else health)
        grid, at_level = _grid(row, keep, probs, levels)
        m = grid.size
        p = np.full(m, np.nan)
        for li in range(levels.size):
            level = levels[li]
            a = min(np.searchsorted(grid, at_level[li]), m - 1)
            # a: the last grid point whose CDF is at most the level (-1: none)
            if (
                _cdf_at(p, a, r, grid, norm, pre, x0, k, scale, shift, table, diff)
                <= level
            ):
                while a + 1 < m and (
                    _cdf_at(
                        p, a + 1, r, grid, norm, pre, x0, k, scale, shift, table, diff
                    )
                    <= level
                ):
                    a += 1
            else:
                a -= 1
                while a >= 0 and (
                    _cdf_at(p, a, r, grid, norm, pre, x0, k, scale, shift, table, diff)
                    > level
                ):
                    a -= 1
            if a < 0:
                out[r, li] = grid[0]
            elif a == m - 1:
                out[r, li] = grid[m - 1]
            elif p[a] == level:
                out[r, li] = grid[a]
            else:  # numpy.interp's formula
                slope = (grid[a + 1] - grid[a]) / (p[a + 1] - p[a])
                out[r, li] = slope * (level - p[a]) + grid[a]
    return total, joint_sum / total, now_sum / d


def conditioned_answer(
    x: FloatArray,
    left: FloatArray,
    health: FloatArray,
    exposure: FloatArray,
    survival_exposure: FloatArray,
    failure_exposure: FloatArray,
    threshold: FloatArray,
    future_rate: FloatArray,
    x0: float,
    depth_per_cycle: float,
    sigma: float,
    levels: FloatArray,
    probs: FloatArray,
    table: FloatArray,
    diff: FloatArray,
    lo: float,
    step: float,
) -> tuple[FloatArray, float, float] | None:
    """Compute the survival-conditioned quantiles and failed probabilities.

    The quantiles of clearance, remaining cycles and health given survival, and
    the conditioned and unconditioned probability of having failed.

    Parameters
    ----------
    x, left, health : ndarray
        Per draw: clearance [m], remaining cycles [flight cycles], health [1].
    exposure, survival_exposure : ndarray
        Per draw: past exposure to the as-of and to the survival count (before
        the erosion factor). [flight cycles]
    failure_exposure : ndarray
        Per draw: exposure from the installed clearance to the threshold
        (:math:`G_f`). [flight cycles]
    threshold : ndarray
        Per draw: the threshold clearance. [m]
    future_rate : ndarray
        Per draw: future exposure per flight cycle, :math:`2^{l - 6}`. [1]
    x0 : float
        Installed clearance. [m]
    depth_per_cycle : float
        :math:`k` (paper mode). [m per flight cycle]
    sigma : float
        Log-sigma of the erosion factor (> 0). [1]
    levels : ndarray
        Probability levels of the quantiles. [1]
    probs : ndarray
        Probabilities of the weighted order statistics the CDFs are evaluated
        at (clipped to [0, 1]). [1]
    table, diff : ndarray
        The normal CDF at ``lo + step * i`` (:data:`engine.uncertainty._CDF_TABLE`)
        and its differences.
    lo, step : float
        The table's first point and step.

    Returns
    -------
    tuple or None
        ``(quantiles (3 x levels), conditioned failed, unconditioned failed)``;
        None when no draw survives (the caller's fallback then applies).
    """
    out = np.empty((3, levels.size))
    total, failed, unconditioned = _kernel(
        x,
        left,
        health,
        exposure,
        survival_exposure,
        failure_exposure,
        threshold,
        future_rate,
        float(x0),
        float(depth_per_cycle),
        float(sigma),
        levels,
        probs,
        table,
        diff,
        float(lo),
        float(step),
        out,
    )
    if not total > 0.0:
        return None
    return out, failed, unconditioned


def warm_up() -> None:
    """Load the kernel, or compile it once and cache it on disk.

    One answer of eight draws; :func:`engine.compiled.warm_up` calls it at
    service start.
    """
    from engine.uncertainty import _CDF_DIFF, _CDF_LO, _CDF_STEP, _CDF_TABLE

    draws = np.linspace(1.0, 2.0, 8)
    levels = np.array([0.05, 0.5, 0.95])
    conditioned_answer(
        50e-6 + 1e-6 * draws,
        draws,
        draws / 4.0,
        draws,
        draws,
        4.0 * draws,
        61e-6 + 0.0 * draws,
        draws,
        x0=50e-6,
        depth_per_cycle=1e-9,
        sigma=0.35,
        levels=levels,
        probs=np.linspace(0.0, 1.0, 9),
        table=_CDF_TABLE,
        diff=_CDF_DIFF,
        lo=_CDF_LO,
        step=_CDF_STEP,
    )
