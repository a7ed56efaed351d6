"""The coil-current command :math:`i(t)` driving the valve (model.md section 2).

The paper's valve is driven by an ideal current source: :class:`CurrentCommand` is a
piecewise-linear current through breakpoints (steps, the paper's 60 mA / 0.2 s
pulse, triangular sweeps). The integrators (:mod:`engine.integrators`) step exactly
onto each breakpoint.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np
import numpy.typing as npt

from engine.exceptions import InputRangeError

__all__ = ["CurrentCommand"]

FloatArray = npt.NDArray[np.float64]


def _finite(name: str, value: float, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise InputRangeError(name, value, allowed)
    v = float(value)
    if not math.isfinite(v):
        raise InputRangeError(name, value, allowed)
    return v


@dataclass(frozen=True, slots=True)
class CurrentCommand:
    """Piecewise-linear coil current :math:`i(t)`, an ideal current source.

    Attributes
    ----------
    times : tuple of float
        Breakpoint times, non-decreasing; a time given twice marks a jump (the
        current takes the second value from that instant on). [s]
    currents : tuple of float
        Current at each breakpoint; held constant before the first and after the
        last breakpoint. [A]

    Raises
    ------
    InputRangeError
        If the tuples differ in length or are empty, a value is not finite, the
        times decrease, or a time appears more than twice.
    """

    times: tuple[float, ...]
    currents: tuple[float, ...]

    def __post_init__(self) -> None:
        times = tuple(_finite("times", t, "finite times [s]") for t in self.times)
        currents = tuple(
            _finite("currents", c, "finite currents [A]") for c in self.currents
        )
        if not times or len(times) != len(currents):
            raise InputRangeError(
                "currents",
                len(currents),
                f"as many currents as times ({len(times)}), at least one",
            )
        for k in range(1, len(times)):
            if times[k] < times[k - 1]:
                raise InputRangeError(
                    "times", self.times, "non-decreasing breakpoint times [s]"
                )
            if k >= 2 and times[k] == times[k - 2]:
                raise InputRangeError(
                    "times", self.times, "each breakpoint time at most twice (a jump)"
                )
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "currents", currents)

    # constructors -------------------------------------------------------------------
    @classmethod
    def step(cls, amplitude: float, start: float = 0.0) -> CurrentCommand:
        """Build a step from zero to ``amplitude`` at ``start``.

        Parameters
        ----------
        amplitude : float
            Current after the step. [A]
        start : float, optional
            Time of the step. [s]

        Returns
        -------
        CurrentCommand
            The command.
        """
        return cls((start, start), (0.0, amplitude))

    @classmethod
    def square_wave(
        cls, amplitude: float = 0.06, width: float = 0.2, start: float = 0.0
    ) -> CurrentCommand:
        """Build a single rectangular pulse, the paper's test signal (60 mA, 0.2 s).

        Parameters
        ----------
        amplitude : float, optional
            Pulse current (default 60 mA). [A]
        width : float, optional
            Pulse width (default 0.2 s), > 0. [s]
        start : float, optional
            Time of the rising edge. [s]

        Returns
        -------
        CurrentCommand
            The command.

        Raises
        ------
        InputRangeError
            If ``width`` is not positive.
        """
        w = _finite("width", width, "width > 0 s")
        if w <= 0.0:
            raise InputRangeError("width", width, "width > 0 s")
        end = start + w
        return cls((start, start, end, end), (0.0, amplitude, amplitude, 0.0))

    @classmethod
    def triangle(cls, peak: float, rate: float, start: float = 0.0) -> CurrentCommand:
        """Build a triangular sweep 0 -> ``peak`` -> 0 at a constant ``rate``.

        Parameters
        ----------
        peak : float
            Peak current, > 0. [A]
        rate : float
            Sweep rate, > 0 (the paper's static test: 1.2 mA/s). [A s⁻¹]
        start : float, optional
            Start of the sweep. [s]

        Returns
        -------
        CurrentCommand
            The command.

        Raises
        ------
        InputRangeError
            If ``peak`` or ``rate`` is not positive.
        """
        p = _finite("peak", peak, "peak > 0 A")
        r = _finite("rate", rate, "rate > 0 A/s")
        if p <= 0.0:
            raise InputRangeError("peak", peak, "peak > 0 A")
        if r <= 0.0:
            raise InputRangeError("rate", rate, "rate > 0 A/s")
        half = p / r
        return cls((start, start + half, start + 2 * half), (0.0, p, 0.0))

    @classmethod
    def piecewise_linear(
        cls, times: Sequence[float], currents: Sequence[float]
    ) -> CurrentCommand:
        """Build a piecewise-linear current through the given breakpoints.

        Parameters
        ----------
        times : sequence of float
            Non-decreasing breakpoint times (a repeated time is a jump). [s]
        currents : sequence of float
            Current at each breakpoint. [A]

        Returns
        -------
        CurrentCommand
            The command.

        Raises
        ------
        InputRangeError
            If the sequences differ in length or are empty, a value is not finite,
            the times decrease, or a time appears more than twice.
        """
        return cls(tuple(float(t) for t in times), tuple(float(c) for c in currents))

    # evaluation ---------------------------------------------------------------------
    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Distinct breakpoint times, increasing; the integrator steps onto each. [s]"""
        return tuple(sorted(set(self.times)))

    @overload
    def __call__(self, t: float) -> float: ...

    @overload
    def __call__(self, t: FloatArray) -> FloatArray: ...

    def __call__(self, t: float | FloatArray) -> float | FloatArray:
        """Evaluate the current (right-continuous at a jump).

        Parameters
        ----------
        t : float or ndarray
            Time. [s]

        Returns
        -------
        float or ndarray
            Current. [A]
        """
        return self.current(t)

    @overload
    def current(self, t: float) -> float: ...

    @overload
    def current(self, t: FloatArray) -> FloatArray: ...

    def current(self, t: float | FloatArray) -> float | FloatArray:
        """Evaluate the current, vectorised, right-continuous at a jump.

        Parameters
        ----------
        t : float or ndarray
            Time. [s]

        Returns
        -------
        float or ndarray
            Current. [A]

        Notes
        -----
        For :math:`t_k \\le t < t_{k+1}`,

        .. math:: i(t) = i_k + \\frac{t - t_k}{t_{k+1} - t_k}(i_{k+1} - i_k),

        :math:`i_k` taken as the second value at a repeated time (a jump), and
        :math:`i(t) = i_0` before the first, the last current after the last
        breakpoint.
        """
        if isinstance(t, int | float):
            return self._scalar(float(t))
        times = np.asarray(self.times)
        currents = np.asarray(self.currents)
        tt = np.asarray(t, dtype=float)
        k = np.searchsorted(times, tt, side="right")  # times[k-1] <= t < times[k]
        k0 = np.clip(k - 1, 0, len(times) - 1)
        k1 = np.clip(k, 0, len(times) - 1)
        t0 = times[k0]
        t1 = times[k1]
        dt = t1 - t0
        frac = np.where(dt > 0.0, (tt - t0) / np.where(dt > 0.0, dt, 1.0), 0.0)
        frac = np.clip(frac, 0.0, 1.0)
        out = currents[k0] + frac * (currents[k1] - currents[k0])
        out = np.where(k == 0, currents[0], out)
        if np.ndim(t) == 0:
            return float(out)
        return np.asarray(out, dtype=float)

    def _scalar(self, t: float) -> float:
        times, currents = self.times, self.currents
        k = bisect.bisect_right(times, t)  # times[k-1] <= t < times[k]
        if k == 0:
            return currents[0]
        if k == len(times):
            return currents[-1]
        t0, t1 = times[k - 1], times[k]
        c0, c1 = currents[k - 1], currents[k]
        if t1 <= t0:
            return c0
        return c0 + (t - t0) / (t1 - t0) * (c1 - c0)

    def segments(self, t0: float, t1: float) -> list[tuple[float, float, float, float]]:
        """Split ``[t0, t1]`` at the breakpoints into linear pieces.

        Parameters
        ----------
        t0, t1 : float
            Interval, ``t0 < t1``. [s]

        Returns
        -------
        list of tuple
            ``(start, end, current_at_start, slope)`` of each piece, with the
            current right-continuous at ``start``. [s, s, A, A s⁻¹]
        """
        cuts = [t0] + [b for b in self.breakpoints if t0 < b < t1] + [t1]
        out = []
        for a, b in itertools.pairwise(cuts):
            if not b > a:
                continue
            ia = self._scalar(a)
            # left limit at b: the first current listed at b, else interpolated
            k = bisect.bisect_left(self.times, b)
            if k < len(self.times) and self.times[k] == b:
                ib = self.currents[k]
            else:
                ib = self._scalar(b)
            out.append((a, b, ia, (ib - ia) / (b - a)))
        return out
