"""Duty profile of a flight cycle and per-nozzle (one-sided) erosion (eqs 19, 25).

The paper erodes the flapper for :math:`T_0` = 120 s per flight at the rated
60 mA and applies the approached face's dynamic rate to the clearance as a whole.
A brake valve's jets erode whenever the system is pressurised, at whatever
current the brake asks for, and a unipolar current holds the flapper toward one
nozzle, so that face erodes faster than the other. This module generalises both:

- a **duty profile** (:class:`DutyProfile`): segments of pressurised time at a
  held current (taxi, landing braking, parking brake, pressurised idle). The
  depth eroded per flight cycle at contamination level 6 is

  .. math:: k_j = \\frac{1}{\\rho_e} \\sum_s T_s\\, E_{d,j}(i_s)

  with :math:`E_{d,j}(i)` the dynamic erosion rate of face :math:`j` (Fig 13: the
  time average over the 0.2 s step response to :math:`i`, as
  :func:`engine.erosion.dynamic_erosion_rate`);
- **per-nozzle erosion** (``wear.erosion = "per_nozzle"``): face 1 sees the
  distance :math:`x_{d01} - x_d(t)`, face 2 :math:`x_{d02} + x_d(t)`, and each gap
  grows at its own :math:`k_j`. ``"symmetric"`` (the paper) grows both gaps at
  the approached face's rate (face 1 for :math:`i \\ge 0`, face 2 below).

The valve's clearance at the API is the mean gap
:math:`\\bar x = (x_{d01} + x_{d02})/2`, growing at :math:`(k_1 + k_2)/2`; in the
paper's mode (rates taken at the clearance at install) the gaps move on a
straight line through the two-gap plane, :func:`nozzle_gaps` maps the mean gap
to both, and the eq 24 threshold is where that line crosses the failure
boundary (:func:`engine.threshold.failure_threshold`).

References
----------
.. [1] Paper, sec 4.1.2 (dynamic erosion rate), eq 25 (depth per cycle), Fig 18
   (mission profile).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.interpolate import PchipInterpolator

from engine.exceptions import InputRangeError
from engine.parameters import ValveType

__all__ = [
    "EROSION_MODES",
    "DutyProfile",
    "DutyRateTable",
    "DutySegment",
    "duty_profile",
    "duty_rate_table",
    "face_erosion_rates",
    "mean_depth_per_cycle",
    "nozzle_depth_per_cycle",
    "nozzle_gaps",
    "symmetric_erosion",
    "uses_duty_model",
    "wear_path",
]

FloatArray = npt.NDArray[np.float64]

EROSION_MODES = ("symmetric", "per_nozzle")
"""Allowed values of ``wear.erosion``."""


@dataclass(frozen=True, slots=True)
class DutySegment:
    """One segment of a flight cycle's duty: a current held while pressurised.

    Attributes
    ----------
    name : str
        What the segment is ("landing braking").
    current : float
        Coil current held, ``|current| <= 10 x rated``. [A]
    duration : float
        Pressurised time at that current per flight cycle, > 0. [s]
    """

    name: str
    current: float
    duration: float


@dataclass(frozen=True, slots=True)
class DutyProfile:
    """The duty of one flight cycle, the segments in order.

    Attributes
    ----------
    segments : tuple of DutySegment
        The segments (at least one).
    """

    segments: tuple[DutySegment, ...]

    @property
    def total_time(self) -> float:
        """Pressurised time per flight cycle, :math:`\\sum_s T_s`. [s]"""
        return float(sum(s.duration for s in self.segments))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (SI: A, s).

        Returns
        -------
        dict
            ``{"segments": [{"name", "current_a", "duration_s"}, ...]}``.
        """
        return {
            "segments": [
                {"name": s.name, "current_a": s.current, "duration_s": s.duration}
                for s in self.segments
            ]
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DutyProfile:
        """Rebuild from :meth:`to_dict`'s form.

        Parameters
        ----------
        data : mapping
            As :meth:`to_dict` returns.

        Returns
        -------
        DutyProfile
            The profile.
        """
        return cls(
            tuple(
                DutySegment(
                    str(s["name"]), float(s["current_a"]), float(s["duration_s"])
                )
                for s in data["segments"]
            )
        )


def uses_duty_model(valve: ValveType) -> bool:
    """Whether a type needs this module (its own duty or per-nozzle erosion).

    Parameters
    ----------
    valve : ValveType
        Valve type.

    Returns
    -------
    bool
        False for the paper's duty with symmetric erosion (``nfpsv-paper``): the
        wear then follows :func:`engine.life.valve_depth_per_cycle` unchanged.
    """
    return valve.wear.erosion != "symmetric" or valve.wear.duty_currents is not None


def duty_profile(valve: ValveType) -> DutyProfile:
    """The duty profile of a valve type.

    Parameters
    ----------
    valve : ValveType
        Valve type; ``wear.duty_names``, ``wear.duty_currents``,
        ``wear.duty_times`` give the duty, or ``None`` for the paper's.

    Returns
    -------
    DutyProfile
        The type's segments; by default one, ``"braking (paper)"``: the rated
        current held for ``wear.erosion_time_per_flight``.

    Raises
    ------
    InputRangeError
        If the duty fields are inconsistent (lengths differ, a time is not > 0,
        a current is beyond 10 x rated) or ``wear.erosion`` is unknown.
    """
    wear = valve.wear
    if wear.erosion not in EROSION_MODES:
        raise InputRangeError("wear.erosion", wear.erosion, f"one of {EROSION_MODES}")
    if wear.duty_currents is None:
        if wear.duty_times is not None or wear.duty_names is not None:
            raise InputRangeError(
                "wear.duty_currents", None, "duty currents with the duty times"
            )
        return DutyProfile(
            (
                DutySegment(
                    "braking (paper)",
                    valve.supply.rated_current,
                    wear.erosion_time_per_flight,
                ),
            )
        )
    currents = tuple(wear.duty_currents)
    times = tuple(wear.duty_times or ())
    names = tuple(wear.duty_names or (f"segment {k + 1}" for k in range(len(currents))))
    if not currents or len(times) != len(currents) or len(names) != len(currents):
        raise InputRangeError(
            "wear.duty_times",
            times,
            f"as many duty times and names as currents ({len(currents)}), at least one",
        )
    top = 10.0 * valve.supply.rated_current
    for i in currents:
        if not (math.isfinite(i) and abs(i) <= top):
            raise InputRangeError("wear.duty_currents", i, f"|current| <= {top:g} A")
    for t in times:
        if not (math.isfinite(t) and t > 0.0):
            raise InputRangeError("wear.duty_times", t, "times > 0 [s]")
    return DutyProfile(
        tuple(
            DutySegment(n, float(i), float(t))
            for n, i, t in zip(names, currents, times, strict=True)
        )
    )


@functools.lru_cache(maxsize=4096)
def _face_rates(
    valve: ValveType, gaps: tuple[float, float], current: float
) -> tuple[float, float]:
    from engine.erosion import (
        DUTY_DURATION,
        _flapper_motion,
        _wear_key,
        erosion_curve,
    )

    key = _wear_key(valve)
    clearance: float | tuple[float, float] = gaps[0] if gaps[0] == gaps[1] else gaps
    t, x = _flapper_motion(key, clearance, current, DUTY_DURATION)
    curve = erosion_curve(valve)
    span = t[-1] - t[0]
    e1 = float(np.trapezoid(curve(gaps[0] - x), t) / span)
    e2 = float(np.trapezoid(curve(gaps[1] + x), t) / span)
    return e1, e2


def face_erosion_rates(
    valve: ValveType,
    current: float,
    clearance: float | tuple[float, float] | None = None,
) -> tuple[float, float]:
    """Dynamic erosion rates of both flapper faces at a held current (level 6).

    Parameters
    ----------
    valve : ValveType
        Valve type.
    current : float
        Coil current of the step held for 0.2 s, ``|current| <= 10 x rated``. [A]
    clearance : float, pair of float, or None, optional
        One clearance or the gaps :math:`(x_{d01}, x_{d02})`; default the initial
        clearance. [m]

    Returns
    -------
    tuple of float
        :math:`E_{d,1} = \\overline{E(x_{d01} - x_d(t))}` and
        :math:`E_{d,2} = \\overline{E(x_{d02} + x_d(t))}` over the step response.
        [kg m⁻² s⁻¹]

    Raises
    ------
    InputRangeError
        On a bad current or clearance.
    IntegrationError
        If the dynamics fail.

    Notes
    -----
    :math:`E_{d,1}` at the rated current is
    :func:`engine.erosion.dynamic_erosion_rate` (the paper's approached face).
    """
    from engine.model import check_gaps

    gaps = check_gaps(valve, clearance)
    top = 10.0 * valve.supply.rated_current
    if not (isinstance(current, int | float) and math.isfinite(current)) or not (
        abs(current) <= top
    ):
        raise InputRangeError("current", current, f"|current| <= {top:g} A")
    return _face_rates(valve, gaps, float(current))


def nozzle_depth_per_cycle(
    valve: ValveType, clearance: float | tuple[float, float] | None = None
) -> tuple[float, float]:
    """Depth eroded per flight cycle from each nozzle's gap at level 6.

    Parameters
    ----------
    valve : ValveType
        Valve type (its duty, erosion mode, eroded density).
    clearance : float, pair of float, or None, optional
        Gaps at which the rates are taken; default the initial clearance. [m]

    Returns
    -------
    tuple of float
        :math:`(k_1, k_2)`, :math:`k_j = \\sum_s T_s E_{d,j}(i_s)/\\rho_e`;
        symmetric erosion gives both the approached face's
        :math:`\\sum_s T_s E_{d,a(s)}(i_s)/\\rho_e` (face 1 for
        :math:`i_s \\ge 0`). [m per flight cycle]

    Raises
    ------
    InputRangeError
        On a bad duty or clearance.
    IntegrationError
        If the dynamics fail.
    """
    duty = duty_profile(valve)
    k1 = k2 = 0.0
    symmetric = valve.wear.erosion == "symmetric"
    for seg in duty.segments:
        e1, e2 = face_erosion_rates(valve, seg.current, clearance)
        if symmetric:
            e = e1 if seg.current >= 0.0 else e2
            k1 += seg.duration * e
            k2 += seg.duration * e
        else:
            k1 += seg.duration * e1
            k2 += seg.duration * e2
    rho = valve.wear.eroded_density
    return k1 / rho, k2 / rho


def mean_depth_per_cycle(valve: ValveType, clearance: float | None = None) -> float:
    """Growth of the mean gap per flight cycle at level 6, :math:`(k_1 + k_2)/2`.

    Parameters
    ----------
    valve : ValveType
        Valve type.
    clearance : float or None, optional
        Clearance (both gaps) at which the rates are taken; default the initial
        one. [m]

    Returns
    -------
    float
        :math:`(k_1 + k_2)/2`. [m per flight cycle]

    Raises
    ------
    InputRangeError
        On a bad duty or clearance.
    IntegrationError
        If the dynamics fail.
    """
    k1, k2 = nozzle_depth_per_cycle(valve, clearance)
    return 0.5 * (k1 + k2)


def nozzle_gaps(
    mean_clearance: float | FloatArray,
    initial_clearance: float,
    depths: tuple[float, float],
) -> tuple[FloatArray, FloatArray]:
    """Both nozzle gaps at a mean gap, on the straight wear path from install.

    Parameters
    ----------
    mean_clearance : float or ndarray
        Mean gap :math:`\\bar x`. [m]
    initial_clearance : float
        Clearance at install (both gaps). [m]
    depths : tuple of float
        :math:`(k_1, k_2)` at install (:func:`nozzle_depth_per_cycle`), > 0.
        [m per flight cycle]

    Returns
    -------
    tuple of ndarray
        :math:`x_{d0j} = x_0 + (\\bar x - x_0)\\, 2 k_j / (k_1 + k_2)`. [m]
    """
    k1, k2 = depths
    s = np.asarray(mean_clearance, dtype=np.float64)
    grow = s - initial_clearance
    w = 2.0 / (k1 + k2)
    return (
        np.asarray(initial_clearance + grow * (k1 * w)),
        np.asarray(initial_clearance + grow * (k2 * w)),
    )


@dataclass(frozen=True, slots=True)
class DutyRateTable:
    """Per-nozzle depth per flight cycle (level 6) against the install clearance.

    A type table: computed once per valve type (:func:`duty_rate_table`), stored
    with the type (:meth:`to_dict`) and read back (:meth:`from_dict`), so a
    request never runs a simulation.

    Attributes
    ----------
    clearances : tuple of float
        Nodes (both gaps equal, as installed), increasing. [m]
    depth_1, depth_2 : tuple of float
        :math:`k_1, k_2` at each node (:func:`nozzle_depth_per_cycle`).
        [m per flight cycle]
    duty : DutyProfile
        The duty the depths are for.
    erosion : str
        ``wear.erosion`` of the type.
    """

    clearances: tuple[float, ...]
    depth_1: tuple[float, ...]
    depth_2: tuple[float, ...]
    duty: DutyProfile
    erosion: str

    def __call__(self, clearance: float) -> tuple[float, float]:
        """:math:`(k_1, k_2)` at an install clearance (PCHIP in ln k).

        Parameters
        ----------
        clearance : float
            Install clearance within the table. [m]

        Returns
        -------
        tuple of float
            :math:`(k_1, k_2)`. [m per flight cycle]

        Raises
        ------
        InputRangeError
            If the clearance is outside the table.
        """
        lo, hi = self.clearances[0], self.clearances[-1]
        c = float(clearance)
        if not (math.isfinite(c) and lo * (1 - 1e-12) <= c <= hi * (1 + 1e-12)):
            raise InputRangeError(
                "clearance", clearance, f"{lo:.4g} m <= clearance <= {hi:.4g} m"
            )
        c = min(max(c, lo), hi)
        f1 = _ln_pchip(self.clearances, self.depth_1)
        f2 = _ln_pchip(self.clearances, self.depth_2)
        return float(np.exp(f1(c))), float(np.exp(f2(c)))

    def mean_depth(self, clearance: FloatArray) -> FloatArray:
        """Growth of the mean gap per cycle, :math:`(k_1 + k_2)/2`, vectorised.

        Parameters
        ----------
        clearance : ndarray
            Clearances, clipped to the table. [m]

        Returns
        -------
        ndarray
            :math:`(k_1 + k_2)/2`. [m per flight cycle]
        """
        lo, hi = self.clearances[0], self.clearances[-1]
        c = np.clip(np.asarray(clearance, dtype=np.float64), lo, hi)
        f1 = _ln_pchip(self.clearances, self.depth_1)
        f2 = _ln_pchip(self.clearances, self.depth_2)
        return np.asarray(0.5 * (np.exp(f1(c)) + np.exp(f2(c))), dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (SI).

        Returns
        -------
        dict
            ``clearances_m``, ``depth_1_m``, ``depth_2_m``, ``duty``, ``erosion``.
        """
        return {
            "clearances_m": list(self.clearances),
            "depth_1_m": list(self.depth_1),
            "depth_2_m": list(self.depth_2),
            "duty": self.duty.to_dict(),
            "erosion": self.erosion,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DutyRateTable:
        """Rebuild from :meth:`to_dict`'s form.

        Parameters
        ----------
        data : mapping
            As :meth:`to_dict` returns.

        Returns
        -------
        DutyRateTable
            The table.
        """
        return cls(
            tuple(float(v) for v in data["clearances_m"]),
            tuple(float(v) for v in data["depth_1_m"]),
            tuple(float(v) for v in data["depth_2_m"]),
            DutyProfile.from_dict(data["duty"]),
            str(data["erosion"]),
        )


@functools.lru_cache(maxsize=64)
def _ln_pchip(x: tuple[float, ...], y: tuple[float, ...]) -> PchipInterpolator:
    return PchipInterpolator(np.asarray(x), np.log(np.asarray(y)))


@functools.lru_cache(maxsize=64)
def duty_rate_table(valve: ValveType) -> DutyRateTable:
    """Tabulate the per-nozzle depth per cycle against clearance, once per type.

    Parameters
    ----------
    valve : ValveType
        Valve type.

    Returns
    -------
    DutyRateTable
        Nodes every 1 µm from 6 µm below to 30 µm above the initial clearance
        (the nodes of :func:`engine.erosion.dynamic_rate_table`), one 0.2 s
        simulation per node and distinct duty current.

    Raises
    ------
    InputRangeError
        On a bad duty.
    IntegrationError
        If the dynamics fail at a node.
    """
    from engine.erosion import TABLE_ABOVE, TABLE_BELOW, TABLE_STEP
    from engine.model import MAX_CLEARANCE_FACTOR

    duty = duty_profile(valve)
    x0 = valve.pilot.initial_clearance
    below = round(TABLE_BELOW / TABLE_STEP)
    above = round(TABLE_ABOVE / TABLE_STEP)
    nodes = [x0 + k * TABLE_STEP for k in range(-below, above + 1)]
    nodes = [c for c in nodes if 0.0 < c <= MAX_CLEARANCE_FACTOR * x0]
    pairs = [nozzle_depth_per_cycle(valve, c) for c in nodes]
    return DutyRateTable(
        tuple(nodes),
        tuple(p[0] for p in pairs),
        tuple(p[1] for p in pairs),
        duty,
        valve.wear.erosion,
    )


def wear_path(
    valve: ValveType,
) -> tuple[Callable[[float], tuple[float, float]], float] | None:
    """The type's wear path in the two-gap plane, for per-nozzle erosion.

    Parameters
    ----------
    valve : ValveType
        Valve type.

    Returns
    -------
    tuple or None
        ``None`` for symmetric erosion. Otherwise ``(gaps_at, top)``:
        ``gaps_at(x)`` gives both gaps at the mean gap ``x`` on the straight
        path from the initial clearance (:func:`nozzle_gaps` with the depths per
        cycle of :func:`nozzle_depth_per_cycle` there), and ``top`` is the mean
        gap at which the faster gap reaches the model's largest clearance. [m]

    Raises
    ------
    InputRangeError
        On a bad duty.
    IntegrationError
        If the dynamics fail.
    """
    if valve.wear.erosion != "per_nozzle":
        return None
    from engine.model import MAX_CLEARANCE_FACTOR

    x0 = valve.pilot.initial_clearance
    depths = nozzle_depth_per_cycle(valve)

    def gaps_at(x: float) -> tuple[float, float]:
        g1, g2 = nozzle_gaps(x, x0, depths)
        return float(g1), float(g2)

    fastest = 2.0 * max(depths) / (depths[0] + depths[1])
    top = x0 + (MAX_CLEARANCE_FACTOR - 1.0) * x0 / fastest
    return gaps_at, top


def symmetric_erosion(valve: ValveType) -> ValveType:
    """The same type with symmetric erosion (the paper's reading of eq 24).

    Parameters
    ----------
    valve : ValveType
        Valve type.

    Returns
    -------
    ValveType
        ``valve`` with ``wear.erosion = "symmetric"`` (itself if already so):
        what calibration fits, since Table 2 and the paper's 61 µm are both gaps
        at one clearance.
    """
    if valve.wear.erosion == "symmetric":
        return valve
    return dataclasses.replace(
        valve, wear=dataclasses.replace(valve.wear, erosion="symmetric")
    )
