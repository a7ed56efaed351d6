"""Frequency response of the valve against wear (first harmonic by simulation).

At a steady operating point the blind brake cavity closes both metering edges
(or pins the brake pressure at supply), so the linearisation of current -> brake
pressure is identically zero, and a small sine inside the hysteresis band
(:math:`2 (k_h + k_s) x_0 / A_f`) moves nothing. The brake-pressure response is
therefore computed by simulation: the valve is settled at a bias current, then
driven for four periods by :math:`i(t) = i_b + \\hat i \\sin(2\\pi f t)`
(default 30 ± 6 mA, a ±2 MPa swing, well outside the 0.42 MPa band), and the
first harmonic of :math:`P_b(t)` over the last two periods (the first two let
the hysteresis loop establish) gives

.. math:: G(f) = \\frac{\\hat P_{b,1}(f)}{\\hat i}, \\qquad
   \\hat y_1 = \\frac{2}{T} \\int_T y(t)\\, e^{-j 2\\pi f t}\\, dt,

reported relative to its value at the lowest frequency of the grid. The
bandwidth is the frequency where :math:`|G|` falls 3 dB below that value and
:math:`f_{90}` the frequency where the phase reaches -90° (both interpolated in
:math:`\\log f`). The current -> flapper and current -> pilot pressure paths do
linearise: :func:`pilot_response` evaluates
:math:`C (j\\omega I - A)^{-1} B` with the analytic Jacobian
(:mod:`engine.jacobian`) at the settled state.

Per valve type the response is tabulated over the clearance once
(:func:`frequency_table`, a type table with ``to_dict``/``from_dict``); a
valve's response is then read at its clearance (:meth:`FrequencyTable.at`)
without a simulation.

References
----------
.. [1] Paper, eqs 1-10 (the model simulated); Table 2 (the step response whose
   rise time, 44 ms, sets the scale of the bandwidth).
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.integrate import odeint

from engine.commands import CurrentCommand
from engine.exceptions import InputRangeError, IntegrationError
from engine.model import MAX_CLEARANCE_FACTOR, _coefficients, _compile_rhs, check_gaps
from engine.parameters import ValveType
from engine.units import MICROMETRE, MILLIAMPERE

__all__ = [
    "DEFAULT_AMPLITUDE",
    "DEFAULT_BIAS",
    "DEFAULT_FREQUENCIES",
    "TABULATED_AMPLITUDES",
    "FrequencyResponse",
    "FrequencyTable",
    "PilotResponse",
    "check_amplitude",
    "frequency_response",
    "frequency_table",
    "pilot_response",
]

FloatArray = npt.NDArray[np.float64]

DEFAULT_BIAS = 30.0 * MILLIAMPERE
"""Bias current of the sine test (half the rated current). [A]"""

DEFAULT_AMPLITUDE = 6.0 * MILLIAMPERE
"""Amplitude of the sine test (about ±2 MPa of brake pressure). [A]"""

TABULATED_AMPLITUDES = tuple(a * MILLIAMPERE for a in (1.5, 3.0, 6.0, 12.0))
"""Sine amplitudes about the bias a type's frequency table is computed for. [A]

The brake-pressure response is a harmonic (describing-function) figure: the
linearised current -> brake pressure response is zero (blind cavity), so the
gain, bandwidth and -90° frequency depend on the amplitude and are stated with
it."""

DEFAULT_FREQUENCIES = (
    1.0,
    2.0,
    3.0,
    4.0,
    5.0,
    6.0,
    8.0,
    10.0,
    12.0,
    15.0,
    18.0,
    21.0,
    24.0,
    26.0,
    28.0,
    30.0,
    33.0,
)
"""Frequency grid of the sine test. [Hz]"""

_SETTLE = 0.15  # s at the bias before the sine (the 44 ms step settles in it)
_PER_PERIOD = 64  # output samples per period
_LEAD = 2  # periods before the analysed ones (the hysteresis loop establishes)
_ANALYSED = 2  # periods of the first-harmonic projection
_SCALE = np.array([1e-3, 1.0, 1e6, 1e6, 1e-4, 1e-2, 1e6])


@dataclass(frozen=True, slots=True, eq=False)
class FrequencyResponse:
    """First-harmonic response of current -> brake pressure at one clearance.

    Attributes
    ----------
    frequencies : ndarray
        Frequencies of the grid. [Hz]
    gain : ndarray
        :math:`|G(f)|`, first-harmonic brake-pressure amplitude per ampere.
        [Pa A⁻¹]
    gain_db : ndarray
        :math:`20 \\log_{10}(|G(f)|/|G(f_0)|)`, relative to the lowest frequency.
        [dB]
    phase_deg : ndarray
        Phase of :math:`G(f)`, unwrapped, relative to the lowest frequency's.
        [deg]
    bandwidth : float
        Frequency of -3 dB (NaN if not reached on the grid). [Hz]
    phase_90 : float
        Frequency of -90° (NaN if not reached on the grid). [Hz]
    clearance : float
        Mean nozzle gap. [m]
    clearance_by_nozzle : tuple of float
        Gaps of nozzle 1 and nozzle 2. [m]
    bias : float
        Bias current. [A]
    amplitude : float
        Sine amplitude. [A]
    """

    frequencies: FloatArray
    gain: FloatArray
    gain_db: FloatArray
    phase_deg: FloatArray
    bandwidth: float
    phase_90: float
    clearance: float
    clearance_by_nozzle: tuple[float, float]
    bias: float
    amplitude: float


def _crossing(f: FloatArray, y: FloatArray, level: float) -> float:
    """First frequency where ``y`` falls to ``level`` (linear in log f)."""
    below = np.nonzero(y <= level)[0]
    if below.size == 0:
        return math.nan
    k = int(below[0])
    if k == 0:
        return float(f[0])
    lf = np.log(f[k - 1 : k + 1])
    y0, y1 = float(y[k - 1]), float(y[k])
    w = (y0 - level) / (y0 - y1) if y0 != y1 else 0.0
    return float(math.exp(float(lf[0]) + w * float(lf[1] - lf[0])))


def _check_test(
    valve: ValveType,
    bias: float,
    amplitude: float,
    frequencies: Sequence[float],
    top: float = 1000.0,
) -> tuple[float, float, FloatArray]:
    rated = valve.supply.rated_current
    b = float(bias)
    a = float(amplitude)
    if not (math.isfinite(b) and 0.0 < b <= 10.0 * rated):
        raise InputRangeError("bias", bias, "0 < bias <= 10 x rated current [A]")
    if not (math.isfinite(a) and 0.0 < a <= b):
        raise InputRangeError("amplitude", amplitude, "0 < amplitude <= bias [A]")
    f = np.asarray(frequencies, dtype=np.float64)
    if (
        f.ndim != 1
        or f.size < 2
        or not np.all(np.isfinite(f))
        or np.any(np.diff(f) <= 0.0)
        or f[0] <= 0.0
        or f[-1] > top
    ):
        raise InputRangeError(
            "frequencies",
            frequencies,
            f"at least 2 increasing frequencies in (0, {top:g}] Hz",
        )
    return b, a, f


@functools.lru_cache(maxsize=512)
def _settled(valve: ValveType, gaps: tuple[float, float], bias: float) -> FloatArray:
    from engine.dynamics import simulate

    res = simulate(valve, CurrentCommand.step(bias), _SETTLE, clearance=gaps, points=3)
    y: FloatArray = np.array(res.states[-1], dtype=np.float64)
    y.setflags(write=False)
    return y


def _harmonic(
    valve: ValveType,
    gaps: tuple[float, float],
    bias: float,
    amplitude: float,
    frequency: float,
) -> complex:
    """First harmonic of P_b per ampere over periods 3-4 of the sine."""
    from engine.jacobian import _compile_jac

    m = _coefficients(valve, gaps, "nonlinear")
    fun = _compile_rhs(m)
    jac = _compile_jac(m)
    w = 2.0 * math.pi * frequency
    period = 1.0 / frequency

    def f(y: FloatArray, t: float) -> list[float]:
        return fun(y, t, bias + amplitude * math.sin(w * t), 0.0, 0.0)

    def j(y: FloatArray, t: float) -> FloatArray:
        return jac(y, t, 0.0, 0.0, 0.0)

    periods = _LEAD + _ANALYSED
    t = np.linspace(0.0, periods * period, periods * _PER_PERIOD + 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol, info = odeint(
            f,
            _settled(valve, gaps, bias),
            t,
            Dfun=j,
            rtol=1e-4,
            atol=1e-4 * _SCALE,
            full_output=True,
            mxstep=200_000,
            h0=1e-7,
            hmax=period / 32.0,
        )
    if str(info["message"]) != "Integration successful." or not np.all(
        np.isfinite(sol)
    ):
        raise IntegrationError(
            f"sine test failed at {frequency:g} Hz (clearance {gaps}): "
            f"{info['message']}"
        )
    start = _LEAD * _PER_PERIOD
    tt = t[start:]
    pb = sol[start:, 6]
    # first-harmonic projection over whole periods (trapezoid, periodic grid)
    e = np.exp(-1j * w * tt)
    y1 = 2.0 / (_ANALYSED * period) * np.trapezoid(pb * e, tt)
    i1 = amplitude * np.exp(-1j * math.pi / 2.0)  # sin = cos(wt - pi/2)
    return complex(y1 / i1)


def frequency_response(
    valve: ValveType,
    clearance: float | tuple[float, float] | None = None,
    *,
    bias: float = DEFAULT_BIAS,
    amplitude: float = DEFAULT_AMPLITUDE,
    frequencies: Sequence[float] = DEFAULT_FREQUENCIES,
) -> FrequencyResponse:
    """Simulate the first-harmonic response of current -> brake pressure.

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    clearance : float, pair of float, or None, optional
        One clearance or the gaps of nozzle 1 and nozzle 2; default the initial
        clearance. [m]
    bias : float, optional
        Bias current, ``0 < bias <= 10 x rated`` (default 30 mA). [A]
    amplitude : float, optional
        Sine amplitude, ``0 < amplitude <= bias`` (default 6 mA). [A]
    frequencies : sequence of float, optional
        At least two increasing frequencies in (0, 1000] Hz (default
        :data:`DEFAULT_FREQUENCIES`). [Hz]

    Returns
    -------
    FrequencyResponse
        Gain, phase, bandwidth and -90° frequency.

    Raises
    ------
    InputRangeError
        On a bad clearance, bias, amplitude or grid.
    IntegrationError
        If a simulation fails.

    Notes
    -----
    Each frequency costs one simulation of four periods from the state settled
    at the bias (:func:`engine.dynamics.simulate`, 0.15 s), with
    :math:`i(t) = i_b + \\hat i \\sin(2 \\pi f t)` evaluated exactly inside
    ODEPACK's LSODA (analytic Jacobian, ``rtol = atol = 1e-4``, at least 32
    steps a period); the first harmonic is taken over the last two periods.
    """
    gaps = check_gaps(valve, clearance)
    b, a, f = _check_test(valve, bias, amplitude, frequencies)
    g = np.array([_harmonic(valve, gaps, b, a, float(fk)) for fk in f])
    gain = np.abs(g)
    if not gain[0] > 0.0:
        raise InputRangeError(
            "amplitude", amplitude, "a sine that moves the brake pressure at all"
        )
    db = 20.0 * np.log10(gain / gain[0])
    phase = np.degrees(np.unwrap(np.angle(g)))
    phase -= phase[0]
    return FrequencyResponse(
        frequencies=f,
        gain=gain,
        gain_db=db,
        phase_deg=phase,
        bandwidth=_crossing(f, db, -3.0),
        phase_90=_crossing(f, phase, -90.0),
        clearance=0.5 * (gaps[0] + gaps[1]),
        clearance_by_nozzle=gaps,
        bias=b,
        amplitude=a,
    )


@dataclass(frozen=True, slots=True, eq=False)
class PilotResponse:
    """Small-signal response of the pilot stage from the Jacobian.

    Attributes
    ----------
    frequencies : ndarray
        Frequencies. [Hz]
    flapper : ndarray
        :math:`x_d(j\\omega)/i(j\\omega)`, complex. [m A⁻¹]
    pilot_pressure : ndarray
        :math:`(P_1 - P_2)(j\\omega)/i(j\\omega)`, complex. [Pa A⁻¹]
    flapper_bandwidth : float
        -3 dB frequency of the flapper path (NaN if not reached). [Hz]
    """

    frequencies: FloatArray
    flapper: npt.NDArray[np.complex128]
    pilot_pressure: npt.NDArray[np.complex128]
    flapper_bandwidth: float


def pilot_response(
    valve: ValveType,
    clearance: float | tuple[float, float] | None = None,
    *,
    bias: float = DEFAULT_BIAS,
    frequencies: Sequence[float] = (1.0, 10.0, 100.0, 300.0, 1000.0, 3000.0),
) -> PilotResponse:
    """Linearise current -> flapper and current -> pilot pressure (Jacobian).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    clearance : float, pair of float, or None, optional
        One clearance or both gaps; default the initial clearance. [m]
    bias : float, optional
        Current at which the state is settled (default 30 mA). [A]
    frequencies : sequence of float, optional
        At least two increasing frequencies in (0, 1e5] Hz. [Hz]

    Returns
    -------
    PilotResponse
        :math:`C (j\\omega I - A)^{-1} B` for the two outputs.

    Raises
    ------
    InputRangeError
        On a bad clearance, bias or grid.
    IntegrationError
        If settling fails.

    Notes
    -----
    :math:`A` is the analytic Jacobian at the settled state, :math:`B` the
    current's column (:math:`K_t / J_a` in the armature row). The brake-pressure
    row of :math:`A` is zero there (both metering edges closed), which is why
    the brake pressure needs :func:`frequency_response`.
    """
    from engine.jacobian import _compile_jac

    gaps = check_gaps(valve, clearance)
    b, _, f = _check_test(valve, bias, bias, frequencies, top=1e5)
    m = _coefficients(valve, gaps, "nonlinear")
    y = np.array(_settled(valve, gaps, b))
    a_mat = np.array(_compile_jac(m)(y, 0.0, b, 0.0, 0.0))
    bvec = np.zeros(7)
    bvec[1] = m.torque_constant / m.inertia
    eye = np.eye(7)
    xs = np.array([np.linalg.solve(2j * math.pi * fk * eye - a_mat, bvec) for fk in f])
    flapper = np.asarray(xs[:, 0] * m.flapper_length, dtype=np.complex128)
    pilot = np.asarray(xs[:, 2] - xs[:, 3], dtype=np.complex128)
    mag = np.abs(flapper)
    db = 20.0 * np.log10(mag / mag[0])
    return PilotResponse(
        frequencies=f,
        flapper=flapper,
        pilot_pressure=pilot,
        flapper_bandwidth=_crossing(f, db, -3.0),
    )


@dataclass(frozen=True, slots=True)
class FrequencyTable:
    """A type's brake-pressure frequency response tabulated over clearance.

    A type table: computed once per valve type (:func:`frequency_table`),
    stored with the type (:meth:`to_dict`) and read back (:meth:`from_dict`).

    Attributes
    ----------
    clearances : tuple of float
        Mean-gap nodes, increasing; the initial clearance is one of them. [m]
    gaps_1, gaps_2 : tuple of float
        Gaps of nozzle 1 and nozzle 2 at each node (equal unless the type erodes
        per nozzle, then on its wear path). [m]
    frequencies : tuple of float
        Frequency grid. [Hz]
    gain_db : tuple of tuple of float
        Gain relative to the new valve's gain at the lowest frequency, per node
        and frequency. [dB]
    phase_deg : tuple of tuple of float
        Phase per node and frequency. [deg]
    bandwidth : tuple of float
        -3 dB frequency per node, relative to the node's own lowest-frequency
        gain (NaN if not reached). [Hz]
    phase_90 : tuple of float
        -90° frequency per node (NaN if not reached). [Hz]
    bias : float
        Bias current of the test. [A]
    amplitude : float
        Sine amplitude of the test. [A]
    """

    clearances: tuple[float, ...]
    gaps_1: tuple[float, ...]
    gaps_2: tuple[float, ...]
    frequencies: tuple[float, ...]
    gain_db: tuple[tuple[float, ...], ...]
    phase_deg: tuple[tuple[float, ...], ...]
    bandwidth: tuple[float, ...]
    phase_90: tuple[float, ...]
    bias: float
    amplitude: float

    def at(self, clearance: float) -> dict[str, Any]:
        """Read the response at a mean clearance (linear between nodes).

        Parameters
        ----------
        clearance : float
            Mean gap, within the table. [m]

        Returns
        -------
        dict
            ``frequencies`` [Hz], ``gain_db`` [dB, relative to new],
            ``phase_deg`` [deg], ``bandwidth`` and ``phase_90`` [Hz],
            ``clearance_by_nozzle`` [m].

        Raises
        ------
        InputRangeError
            If the clearance is outside the table.
        """
        c = np.asarray(self.clearances)
        x = float(clearance)
        lo, hi = float(c[0]), float(c[-1])
        if not (math.isfinite(x) and lo * (1 - 1e-9) <= x <= hi * (1 + 1e-9)):
            raise InputRangeError(
                "clearance", clearance, f"{lo:.4g} m <= clearance <= {hi:.4g} m"
            )
        x = min(max(x, lo), hi)
        k = min(max(int(np.searchsorted(c, x, side="right")) - 1, 0), len(c) - 2)
        w = (x - c[k]) / (c[k + 1] - c[k])
        gain = np.asarray(self.gain_db)
        phase = np.asarray(self.phase_deg)

        def mix(v: FloatArray) -> FloatArray:
            return np.asarray((1.0 - w) * v[k] + w * v[k + 1])

        def mix_scalar(v: tuple[float, ...]) -> float:
            a, b = v[k], v[k + 1]
            if math.isnan(a) or math.isnan(b):
                return a if w < 0.5 else b
            return float((1.0 - w) * a + w * b)

        return {
            "frequencies": np.asarray(self.frequencies),
            "gain_db": mix(gain),
            "phase_deg": mix(phase),
            "bandwidth": mix_scalar(self.bandwidth),
            "phase_90": mix_scalar(self.phase_90),
            "clearance_by_nozzle": (
                mix_scalar(self.gaps_1),
                mix_scalar(self.gaps_2),
            ),
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (SI; NaN as None).

        Returns
        -------
        dict
            Every field under its name with a unit suffix.
        """

        def clean(v: float) -> float | None:
            return None if math.isnan(v) else float(v)

        return {
            "clearances_m": list(self.clearances),
            "gaps_1_m": list(self.gaps_1),
            "gaps_2_m": list(self.gaps_2),
            "frequencies_hz": list(self.frequencies),
            "gain_db": [list(r) for r in self.gain_db],
            "phase_deg": [list(r) for r in self.phase_deg],
            "bandwidth_hz": [clean(v) for v in self.bandwidth],
            "phase_90_hz": [clean(v) for v in self.phase_90],
            "bias_a": self.bias,
            "amplitude_a": self.amplitude,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FrequencyTable:
        """Rebuild from :meth:`to_dict`'s form.

        Parameters
        ----------
        data : mapping
            As :meth:`to_dict` returns.

        Returns
        -------
        FrequencyTable
            The table.
        """

        def num(v: float | None) -> float:
            return math.nan if v is None else float(v)

        return cls(
            clearances=tuple(float(v) for v in data["clearances_m"]),
            gaps_1=tuple(float(v) for v in data["gaps_1_m"]),
            gaps_2=tuple(float(v) for v in data["gaps_2_m"]),
            frequencies=tuple(float(v) for v in data["frequencies_hz"]),
            gain_db=tuple(tuple(float(v) for v in r) for r in data["gain_db"]),
            phase_deg=tuple(tuple(float(v) for v in r) for r in data["phase_deg"]),
            bandwidth=tuple(num(v) for v in data["bandwidth_hz"]),
            phase_90=tuple(num(v) for v in data["phase_90_hz"]),
            bias=float(data["bias_a"]),
            amplitude=float(data["amplitude_a"]),
        )


FREQUENCY_TABLE_BELOW = 6.0 * MICROMETRE
"""Span of the frequency table below the initial clearance (new valves set
tighter). [m]"""

FREQUENCY_TABLE_SPAN = 30.0 * MICROMETRE
"""Span of the frequency table above the initial (mean) clearance. [m]"""

FREQUENCY_TABLE_STEP = 2.0 * MICROMETRE
"""Node spacing of the frequency table. [m]"""


def check_amplitude(amplitude: float) -> float:
    """Return ``amplitude`` if it is one of :data:`TABULATED_AMPLITUDES`.

    Parameters
    ----------
    amplitude : float
        Sine amplitude about the bias. [A]

    Returns
    -------
    float
        The tabulated amplitude (exactly as in the tuple). [A]

    Raises
    ------
    InputRangeError
        If it is not one of them (within 1e-9 relative).
    """
    for a in TABULATED_AMPLITUDES:
        if math.isfinite(amplitude) and abs(float(amplitude) - a) <= 1e-9 * a:
            return a
    allowed = ", ".join(f"{a / MILLIAMPERE:g}" for a in TABULATED_AMPLITUDES)
    raise InputRangeError("amplitude", amplitude, f"one of {allowed} mA (in A)")


@functools.lru_cache(maxsize=32)
def frequency_table(
    valve: ValveType, amplitude: float = DEFAULT_AMPLITUDE
) -> FrequencyTable:
    """Tabulate the brake-pressure frequency response over clearance, once a type.

    Parameters
    ----------
    valve : ValveType
        Valve type.
    amplitude : float, optional
        Sine amplitude about the 30 mA bias, one of :data:`TABULATED_AMPLITUDES`
        (default 6 mA). [A]

    Returns
    -------
    FrequencyTable
        Nodes every 2 µm from 6 µm below to 30 µm above the initial clearance
        (mean gap; above the initial clearance a per-nozzle type's nodes lie on
        its wear path, :func:`engine.duty.nozzle_gaps`, below it both gaps are
        equal, a new valve set tighter), at 30 mA ± ``amplitude`` over
        :data:`DEFAULT_FREQUENCIES`; gains relative to the new valve's gain at
        the lowest frequency, bandwidth and -90° frequency relative to each
        node's own.

    Raises
    ------
    InputRangeError
        If the amplitude is not tabulated.
    IntegrationError
        If a simulation fails.
    """
    amp = check_amplitude(amplitude)
    x0 = valve.pilot.initial_clearance
    below = round(FREQUENCY_TABLE_BELOW / FREQUENCY_TABLE_STEP)
    above = round(FREQUENCY_TABLE_SPAN / FREQUENCY_TABLE_STEP)
    means = [x0 + k * FREQUENCY_TABLE_STEP for k in range(-below, above + 1)]
    pairs = [(s, s) for s in means]
    if valve.wear.erosion == "per_nozzle":
        from engine.duty import nozzle_depth_per_cycle, nozzle_gaps

        depths = nozzle_depth_per_cycle(valve)
        for k, s in enumerate(means):
            if s > x0:
                g1, g2 = nozzle_gaps(s, x0, depths)
                pairs[k] = (float(g1), float(g2))
    top = MAX_CLEARANCE_FACTOR * x0
    keep = [k for k, p in enumerate(pairs) if max(p) <= top]
    means = [means[k] for k in keep]
    pairs = [pairs[k] for k in keep]
    responses = [frequency_response(valve, p, amplitude=amp) for p in pairs]
    ref = responses[below].gain[0]
    return FrequencyTable(
        clearances=tuple(means),
        gaps_1=tuple(p[0] for p in pairs),
        gaps_2=tuple(p[1] for p in pairs),
        frequencies=tuple(float(v) for v in responses[0].frequencies),
        gain_db=tuple(
            tuple(float(v) for v in 20.0 * np.log10(r.gain / ref)) for r in responses
        ),
        phase_deg=tuple(tuple(float(v) for v in r.phase_deg) for r in responses),
        bandwidth=tuple(r.bandwidth for r in responses),
        phase_90=tuple(r.phase_90 for r in responses),
        bias=responses[0].bias,
        amplitude=responses[0].amplitude,
    )
