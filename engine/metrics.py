"""Performance metrics of the valve (Table 2, Fig 12; model.md section 3).

Step metrics come from a simulated pulse (:func:`engine.dynamics.simulate`), static
metrics from the quasi-static characteristic
(:func:`engine.quasi_static.static_characteristic`). The definitions, exactly:

- **Desired output** :math:`P_{des}`: 21 MPa at the rated 60 mA
  (``valve.supply.rated_pressure``).
- **Step**: from :math:`P_0 = P_b(t_{on})` at the rising command edge to
  :math:`P_\\infty = P_b(t_{off})` at the end of the pulse;
  :math:`\\Delta = P_\\infty - P_0`.
- **Rise time**: time from :math:`P_0 + 0.1\\Delta` to :math:`P_0 + 0.9\\Delta`
  (10-90 %); ``rise_time_0_90`` from the command edge to :math:`P_0 + 0.9\\Delta`.
- **Fall time**: likewise on the falling edge, from :math:`P_\\infty` to the
  pressure at the end of the simulation (10-90 % and 0-90 % of that step).
- **Overshoot**: :math:`(\\max_{[t_{on}, t_{off}]} P_b - P_\\infty)/\\Delta`, at
  least 0.
- **Regulation (settling) time**: from the command edge to the last exit of
  :math:`P_b` from the band :math:`P_\\infty \\pm 5\\,\\%\\,\\Delta` before
  :math:`t_{off}` (also :math:`\\pm 2\\,\\%`).
- **Steady-state error**: :math:`(P_{des} - P_b(t_{off}))/P_{des}`.
- **Flapper**: peak offset :math:`\\max x_d` during the pulse and settled offset
  :math:`x_d(t_{off})` (Fig 12: 24 µm and 14 µm in the paper).
- **Dead zone**: the current at which :math:`P_b - P_r` on the rising branch first
  exceeds 1 % of the span :math:`P_{des} - P_r`.
- **Hysteresis**: :math:`\\max |P_{up} - P_{down}|` at equal current, divided by
  :math:`P_{des}`.
- **Linearity**: the largest deviation of the mean curve
  :math:`(P_{up} + P_{down})/2` from its least-squares straight line, over the
  points where the mean is within 5-95 % of the span, divided by
  :math:`P_{des}`.

Crossing times are linearly interpolated between output samples.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle
   Flapper Pressure Servo Valve Used in Aircraft Brake System", Table 2, Figs 3,
   4, 12 and 17.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from engine.commands import CurrentCommand
from engine.dynamics import SimulationResult, simulate
from engine.exceptions import InputRangeError
from engine.parameters import ValveType
from engine.quasi_static import StaticCharacteristic, static_characteristic

__all__ = [
    "StaticMetrics",
    "StepMetrics",
    "pulse_metrics",
    "static_metrics",
    "step_metrics",
    "valve_static_metrics",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class StepMetrics:
    """Metrics of a pulse response (model.md section 3; module docstring).

    Attributes
    ----------
    rise_time : float
        10-90 % rise time. [s]
    rise_time_0_90 : float
        Command edge to 90 %. [s]
    fall_time : float or None
        10-90 % fall time (``None`` when the simulation has no falling edge). [s]
    fall_time_0_90 : float or None
        Falling command edge to 90 % of the fall. [s]
    overshoot : float
        Overshoot as a fraction of the step. [1]
    steady_state_error : float
        :math:`(P_{des} - P_b(t_{off}))/P_{des}`. [1]
    regulation_time : float
        Settling time into the ±5 % band. [s]
    regulation_time_2pct : float
        Settling time into the ±2 % band. [s]
    final_pressure : float
        :math:`P_b(t_{off})`, the brake pressure at the end of the pulse. [Pa]
    initial_pressure : float
        :math:`P_b(t_{on})`. [Pa]
    peak_pressure : float
        Largest brake pressure during the pulse. [Pa]
    flapper_peak : float
        Largest flapper offset during the pulse. [m]
    flapper_steady : float
        Flapper offset at the end of the pulse. [m]
    desired_pressure : float
        :math:`P_{des}` used for the steady-state error. [Pa]
    clearance : float
        Zero-position clearance simulated. [m]
    """

    rise_time: float
    rise_time_0_90: float
    fall_time: float | None
    fall_time_0_90: float | None
    overshoot: float
    steady_state_error: float
    regulation_time: float
    regulation_time_2pct: float
    final_pressure: float
    initial_pressure: float
    peak_pressure: float
    flapper_peak: float
    flapper_steady: float
    desired_pressure: float
    clearance: float


@dataclass(frozen=True, slots=True)
class StaticMetrics:
    """Metrics of the static characteristic (Table 2; module docstring).

    Attributes
    ----------
    dead_zone : float
        Current at which the rising branch first exceeds 1 % of span. [A]
    hysteresis : float
        Largest branch difference over the desired pressure. [1]
    linearity : float
        Largest deviation of the mean curve from its least-squares line over the
        desired pressure. [1]
    clearance : float
        Zero-position clearance. [m]
    """

    dead_zone: float
    hysteresis: float
    linearity: float
    clearance: float


def _crossing(t: FloatArray, y: FloatArray, level: float, rising: bool) -> float:
    """First time ``y`` crosses ``level`` (upwards if ``rising``), interpolated."""
    above = y >= level if rising else y <= level
    if not above.any():
        return math.nan
    k = int(np.argmax(above))
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def _last_exit(t: FloatArray, y: FloatArray, centre: float, half: float) -> float:
    """Last time ``y`` is outside ``centre +- half``, interpolated; t[0] if never."""
    out = np.abs(y - centre) > half
    if not out.any():
        return float(t[0])
    k = int(len(out) - 1 - np.argmax(out[::-1]))
    if k == len(out) - 1:
        return float(t[k])
    # interpolate the band crossing between k (outside) and k+1 (inside)
    d0 = abs(y[k] - centre) - half
    d1 = abs(y[k + 1] - centre) - half
    frac = d0 / (d0 - d1) if d0 != d1 else 0.0
    return float(t[k] + frac * (t[k + 1] - t[k]))


def _pulse_edges(
    command: CurrentCommand, duration: float
) -> tuple[float, float | None]:
    times, cur = command.times, command.currents
    base = cur[0]
    on: float | None = None
    for k in range(1, len(times)):
        if cur[k] != base:
            on = times[k - 1]
            break
    if on is None:
        raise InputRangeError("result", "constant current", "a command with a step")
    off: float | None = None
    # the pulse ends at the last breakpoint whose current falls back toward base
    for k in range(len(times) - 1, 0, -1):
        if abs(cur[k] - base) < abs(cur[k - 1] - base) and times[k - 1] > on:
            off = times[k - 1]
            break
    if off is not None and off >= duration:
        off = None
    return on, off


def step_metrics(
    result: SimulationResult,
    *,
    desired_pressure: float,
    on: float | None = None,
    off: float | None = None,
) -> StepMetrics:
    """Rise/fall time, overshoot, regulation time, error and flapper metrics.

    Parameters
    ----------
    result : SimulationResult
        A simulated pulse or step response.
    desired_pressure : float
        Desired brake pressure :math:`P_{des}` (21 MPa for the paper's valve). [Pa]
    on : float, optional
        Rising command edge; default the first change of the command. [s]
    off : float, optional
        End of the pulse; default the falling edge of the command, or the end of
        the simulation for a step. [s]

    Returns
    -------
    StepMetrics
        The metrics, as defined in the module docstring.

    Raises
    ------
    InputRangeError
        If ``desired_pressure`` is not positive, the edges are outside the
        simulated time, or the response has no step.
    """
    if not (math.isfinite(desired_pressure) and desired_pressure > 0.0):
        raise InputRangeError("desired_pressure", desired_pressure, "> 0 Pa")
    t = result.t
    duration = float(t[-1])
    d_on, d_off = _pulse_edges(result.command, duration)
    t_on = d_on if on is None else float(on)
    t_off = (d_off if d_off is not None else duration) if off is None else float(off)
    if not (t[0] <= t_on < t_off <= duration):
        raise InputRangeError(
            "off", t_off, f"{t_on:g} s < off <= {duration:g} s, after the edge"
        )
    pb = result.brake_pressure
    p0 = float(np.interp(t_on, t, pb))
    pf = float(np.interp(t_off, t, pb))
    step = pf - p0
    if not step > 0.0:
        raise InputRangeError("result", "no pressure rise", "a response that rises")
    during = (t >= t_on) & (t <= t_off)
    td, pd = t[during], pb[during]
    t10 = _crossing(td, pd, p0 + 0.1 * step, True)
    t90 = _crossing(td, pd, p0 + 0.9 * step, True)
    peak = float(pd.max())
    overshoot = max(0.0, (peak - pf) / step)
    reg5 = _last_exit(td, pd, pf, 0.05 * step) - t_on
    reg2 = _last_exit(td, pd, pf, 0.02 * step) - t_on
    fall: float | None = None
    fall090: float | None = None
    if t_off < duration and (off is not None or d_off is not None):
        after = t >= t_off
        ta, pa = t[after], pb[after]
        pend = float(pa[-1])
        drop = pf - pend
        if drop > 0.0:
            f10 = _crossing(ta, pa, pf - 0.1 * drop, False)
            f90 = _crossing(ta, pa, pf - 0.9 * drop, False)
            fall = f90 - f10
            fall090 = f90 - t_off
    xd = result.flapper_offset[during]
    return StepMetrics(
        rise_time=t90 - t10,
        rise_time_0_90=t90 - t_on,
        fall_time=fall,
        fall_time_0_90=fall090,
        overshoot=overshoot,
        steady_state_error=(desired_pressure - pf) / desired_pressure,
        regulation_time=reg5,
        regulation_time_2pct=reg2,
        final_pressure=pf,
        initial_pressure=p0,
        peak_pressure=peak,
        flapper_peak=float(xd.max()),
        flapper_steady=float(np.interp(t_off, t, result.flapper_offset)),
        desired_pressure=desired_pressure,
        clearance=result.clearance,
    )


def pulse_metrics(
    valve: ValveType,
    clearance: float | None = None,
    *,
    amplitude: float | None = None,
    width: float = 0.2,
    duration: float | None = None,
    rtol: float = 1e-4,
    atol: float = 1e-4,
) -> StepMetrics:
    """Simulate the paper's square-wave test and return its metrics (Table 2).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    clearance : float or None, optional
        Zero-position clearance; default the initial one. [m]
    amplitude : float or None, optional
        Pulse current; default the rated current (60 mA). [A]
    width : float, optional
        Pulse width (default 0.2 s). [s]
    duration : float or None, optional
        Simulated time; default twice the width (the fall is then measured);
        ``duration == width`` skips the fall. [s]
    rtol, atol : float, optional
        Integrator tolerances (:func:`engine.dynamics.simulate`).

    Returns
    -------
    StepMetrics
        The metrics.

    Raises
    ------
    InputRangeError
        On bad arguments (see :func:`engine.dynamics.simulate`), or a duration
        shorter than the width.
    """
    amp = valve.supply.rated_current if amplitude is None else amplitude
    dur = 2.0 * width if duration is None else duration
    if not (math.isfinite(dur) and dur >= width):
        raise InputRangeError("duration", duration, f"duration >= width ({width:g} s)")
    command = CurrentCommand.square_wave(amp, width)
    # 20 us output spacing resolves the flapper's first peak (~0.3 ms after the edge)
    points = round(dur / 2e-5) + 1
    res = simulate(
        valve, command, dur, clearance=clearance, rtol=rtol, atol=atol, points=points
    )
    return step_metrics(
        res, desired_pressure=valve.supply.rated_pressure, on=0.0, off=width
    )


def static_metrics(
    characteristic: StaticCharacteristic,
    *,
    desired_pressure: float,
    return_pressure: float,
) -> StaticMetrics:
    """Dead zone, hysteresis and linearity of a static characteristic.

    Parameters
    ----------
    characteristic : StaticCharacteristic
        Rising and falling branches (:func:`engine.quasi_static.static_characteristic`).
    desired_pressure : float
        :math:`P_{des}`, the reference of the percentages. [Pa]
    return_pressure : float
        :math:`P_r`, the bottom of the span. [Pa]

    Returns
    -------
    StaticMetrics
        The metrics, as defined in the module docstring.

    Raises
    ------
    InputRangeError
        If the span is not positive, or the rising branch never leaves the dead
        zone.
    """
    span = desired_pressure - return_pressure
    if not (math.isfinite(span) and span > 0.0):
        raise InputRangeError(
            "desired_pressure", desired_pressure, "> return_pressure [Pa]"
        )
    cur = characteristic.currents
    up, down = characteristic.rising, characteristic.falling
    dead = _crossing(cur, up - return_pressure, 0.01 * span, True)
    if math.isnan(dead):
        raise InputRangeError(
            "characteristic", "no output", "a characteristic leaving its dead zone"
        )
    hyst = float(np.max(np.abs(up - down))) / desired_pressure
    mean = 0.5 * (up + down)
    frac = (mean - return_pressure) / span
    sel = (frac >= 0.05) & (frac <= 0.95)
    if sel.sum() >= 3:
        coef = np.polyfit(cur[sel], mean[sel], 1)
        lin = float(np.max(np.abs(mean[sel] - np.polyval(coef, cur[sel]))))
        lin /= desired_pressure
    else:
        lin = math.nan
    return StaticMetrics(
        dead_zone=dead,
        hysteresis=hyst,
        linearity=lin,
        clearance=characteristic.clearance,
    )


def valve_static_metrics(
    valve: ValveType,
    clearance: float | None = None,
    *,
    points: int = 1201,
) -> StaticMetrics:
    """Static metrics of a valve over the 0 -> rated -> 0 mA sweep.

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    clearance : float or None, optional
        Zero-position clearance; default the initial one. [m]
    points : int, optional
        Currents in the sweep (default 1201: 0.05 mA steps to 60 mA), >= 11.

    Returns
    -------
    StaticMetrics
        Dead zone, hysteresis and linearity.

    Raises
    ------
    InputRangeError
        On a bad clearance or ``points``.
    """
    if isinstance(points, bool) or not isinstance(points, int) or points < 11:
        raise InputRangeError("points", points, "an integer >= 11")
    currents = np.linspace(0.0, valve.supply.rated_current, points)
    sc = static_characteristic(valve, currents, clearance=clearance)
    return static_metrics(
        sc,
        desired_pressure=valve.supply.rated_pressure,
        return_pressure=valve.supply.return_pressure,
    )
