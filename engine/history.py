"""A valve's own oil-sample history and the clearance it implies (model.md sec 7).

- :func:`validate_history`: checks and orders the samples (:class:`OilHistory`);
- :func:`clearance_history`: the exact erosion of the history, the level varying
  linearly in flight cycles between oil samples, with its :class:`Ledger`.

The level path is a list of segments, each linear in flight cycles between two
anchor levels; :mod:`engine.forecast` and :mod:`engine.uncertainty` extend it past
the as-of count. The closed forms are those of :mod:`engine.life`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from engine.exceptions import InputRangeError
from engine.life import (
    MAX_LEVEL,
    MIN_LEVEL,
    FloatArray,
    WearMap,
    _array,
    _exposure,
    _finite,
    _positive,
    wear_map,
)
from engine.parameters import ValveType

__all__ = [
    "ClearanceEstimate",
    "Ledger",
    "LedgerRow",
    "OilHistory",
    "clearance_history",
    "validate_history",
]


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
    level_steps : ndarray
        Counts where the level path steps (a flush, a fluid change), strictly
        increasing: no interpolation across them (:func:`validate_history`).
        [flight cycles]
    """

    cycles: FloatArray
    levels: FloatArray
    install_cycles: float
    order: npt.NDArray[np.intp]
    input_ids: tuple[str, ...] | None = None
    level_steps: FloatArray = field(default_factory=lambda: np.empty(0))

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
    level_steps: npt.ArrayLike | None = None,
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
    level_steps : array_like, optional
        Counts where the level steps (a flush or fluid change), any order: the
        level is not interpolated across a step. Between samples at ``c_j`` and
        ``c_{j+1}`` with a step ``s``, ``c_j < s <= c_{j+1}``, the level of
        sample ``j`` holds to ``s`` and that of sample ``j + 1`` (which is taken
        after the event) holds back to ``s``. [flight cycles]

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
    steps = _steps(level_steps)
    c.setflags(write=False)
    lv.setflags(write=False)
    return OilHistory(
        cycles=c,
        levels=lv,
        install_cycles=install,
        order=order,
        input_ids=None if ids is None else tuple(ids),
        level_steps=steps,
    )


def _steps(level_steps: npt.ArrayLike | None) -> FloatArray:
    if level_steps is None:
        return np.empty(0)
    s = np.asarray(level_steps, dtype=np.float64).ravel()
    bad = ~np.isfinite(s)
    if bad.any():
        raise InputRangeError(
            "level_steps", float(s[np.flatnonzero(bad)[0]]), "finite counts"
        )
    s = np.unique(s)
    s.setflags(write=False)
    return s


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


def _known_segments(h: OilHistory, then: _Segments | None = None) -> _Segments:
    """Install -> first sample (first level held), then sample to sample (linear;
    an interval with a level step holds its two ends' levels either side of the
    first step in it); ``then``: segments to append (one concatenation)."""
    c, lv = h.cycles, h.levels
    m = c.size
    idx = np.arange(m - 1, dtype=np.intp)
    if h.level_steps.size and m > 1:
        pos = np.searchsorted(h.level_steps, c[:-1], side="right")
        has = pos < h.level_steps.size
        s = np.where(has, h.level_steps[np.minimum(pos, h.level_steps.size - 1)], 0.0)
        split = has & (s <= c[1:])
        if split.any():
            stepped = _stepped_segments(h, split, s)
            return stepped if then is None else _concat([stepped, then])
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
    return _concat([pre, between] if then is None else [pre, between, then])


def _stepped_segments(
    h: OilHistory, split: npt.NDArray[np.bool_], s: FloatArray
) -> _Segments:
    """:func:`_known_segments` with the intervals ``split`` cut at ``s``: the
    start's level held before the step, the end's level held from it."""
    c, lv = h.cycles, h.levels
    m = c.size
    columns: tuple[list[Any], ...] = (
        [h.install_cycles],
        [c[0] - h.install_cycles],
        [lv[0]],
        [lv[0]],
        [0],
        [0],
        [0.0],
        [0.0],
    )
    starts, lengths, base_a, base_b, ia, ib, fs, fe = columns
    for j in range(m - 1):
        if not split[j]:
            pieces = [(c[j], c[j + 1] - c[j], lv[j], lv[j + 1], j, j + 1, 0.0, 1.0)]
        else:
            pieces = [(c[j], s[j] - c[j], lv[j], lv[j], j, j, 0.0, 0.0)]
            if c[j + 1] > s[j]:
                after = (s[j], c[j + 1] - s[j], lv[j + 1], lv[j + 1], j + 1, j + 1)
                pieces.append((*after, 0.0, 0.0))
        for p in pieces:
            for seq, v in zip(columns, p, strict=True):
                seq.append(v)
    return _make(starts, lengths, base_a, base_b, ia, ib, fs, fe)


def _clip(seg: _Segments, lo: float, hi: float) -> _Segments:
    """Keep the parts of the segments within [lo, hi] (hi may be inf)."""
    end = seg.start + seg.length
    s = np.maximum(seg.start, lo)
    e = np.minimum(end, hi)
    keep = e > s
    # this runs on every answer: index only when something is dropped, and
    # np.where / np.clip written out (the same values, fewer passes)
    if keep.all():
        start, length, fs0, fe0 = seg.start, seg.length, seg.fs, seg.fe
        base_a, base_b, ia, ib = seg.base_a, seg.base_b, seg.ia, seg.ib
    else:
        k = np.flatnonzero(keep)
        start, length, s, e = seg.start[k], seg.length[k], s[k], e[k]
        fs0, fe0 = seg.fs[k], seg.fe[k]
        base_a, base_b, ia, ib = seg.base_a[k], seg.base_b[k], seg.ia[k], seg.ib[k]
    open_ended = np.flatnonzero(~np.isfinite(length))
    span = length.copy()
    span[open_ended] = 1.0
    frac_s = np.minimum(np.maximum((s - start) / span, 0.0), 1.0)
    frac_s[open_ended] = 0.0
    frac_e = np.minimum(np.maximum((e - start) / span, 0.0), 1.0)
    frac_e[open_ended] = 0.0
    dfs = fe0 - fs0
    return _Segments(
        s,
        e - s,
        base_a,
        base_b,
        ia,
        ib,
        fs0 + dfs * frac_s,
        fs0 + dfs * frac_e,
    )


def _past(h: OilHistory, known: _Segments, as_of: float) -> _Segments:
    """History segments from install to ``as_of`` (the last level held after the
    last sample); ``known`` is :func:`_known_segments` of ``h``."""
    li = h.cycles.size - 1
    lv = float(h.levels[-1])
    hold = _make(
        [float(h.cycles[-1])], [math.inf], [lv], [lv], [li], [li], [0.0], [0.0]
    )
    return _clip(_concat([known, hold]), h.install_cycles, as_of)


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
    level_steps: npt.ArrayLike | None = None,
) -> tuple[OilHistory, float, float, WearMap]:
    h = validate_history(cycles, levels, install_cycles, sample_ids, level_steps)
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
    level_steps: npt.ArrayLike | None = None,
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
    level_steps : array_like, optional
        Counts where the level steps (flush, fluid change); see
        :func:`validate_history`. [flight cycles]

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
        level_steps,
    )
    past = _past(h, _known_segments(h), a)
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
