"""Simulation of the nozzle-flapper pressure servo valve (eqs 1-10; model.md section 2).

The front door: :func:`simulate` integrates the model from its rest state under a
coil-current command and samples the result on a uniform grid. The pieces, one
module a concept:

- :mod:`engine.commands`: the coil current :math:`i(t)` (:class:`CurrentCommand`);
- :mod:`engine.model`: the equations (eqs 1-10, 21-23), their coefficients, the
  right-hand side and the rest state;
- :mod:`engine.contact`: the flapper-nozzle contact and stroke-stop penalties;
- :mod:`engine.jacobian`: the analytic Jacobian;
- :mod:`engine.integrators`: ODEPACK's LSODA and the Rosenbrock pair (pure Python
  and compiled, :mod:`engine.compiled`);
- :mod:`engine.quasi_static`: the static characteristic and settled states.

Integration: by default Shampine's L-stable Rosenbrock pair ode23s [1]_ with the
analytic Jacobian on scaled states and cubic Hermite output, compiled
(:mod:`engine.compiled`); or the same pair in pure Python
(``method="rosenbrock"``, the reference), or ODEPACK's LSODA [2]_ through
:func:`scipy.integrate.odeint` (``method="bdf"``) with the analytic Jacobian
(:func:`engine.jacobian.jacobian`), which runs implicit BDF formulas with Newton
iteration while the problem is stiff.
Both step exactly onto the breakpoints of the piecewise-linear current. A failed
integration raises :class:`~engine.exceptions.IntegrationError`; nothing is
returned.

References
----------
.. [1] L. F. Shampine and M. W. Reichelt, "The MATLAB ODE suite," *SIAM J. Sci.
   Comput.*, vol. 18, no. 1, pp. 1-22, 1997, :doi:`10.1137/S1064827594276424`.
.. [2] L. R. Petzold, "Automatic selection of methods for solving stiff and nonstiff
   systems of ordinary differential equations," *SIAM J. Sci. Stat. Comput.*,
   vol. 4, no. 1, pp. 136-148, 1983, :doi:`10.1137/0904010`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from engine import compiled
from engine.commands import CurrentCommand, _finite
from engine.exceptions import InputRangeError, IntegrationError
from engine.integrators import (
    _SCALE,
    _compiled_failure,
    _hermite,
    _integrate,
    _integrate_compiled,
    _integrate_odepack,
    _local_tolerance,
    _sampled_current,
)
from engine.model import (
    Gaps,
    ModelName,
    _check_model,
    _check_state,
    _Coefficients,
    _coefficients,
    _initial,
    check_gaps,
)
from engine.parameters import ValveType

__all__ = ["SimulationResult", "held_state", "simulate", "simulate_batch"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class SimulationResult:
    """Result of :func:`simulate`, sampled on a uniform time grid (SI).

    Attributes
    ----------
    t : ndarray
        Sample times, from 0 to the duration. [s]
    current : ndarray
        Coil current :math:`i`. [A]
    brake_pressure : ndarray
        Brake pressure :math:`P_b`. [Pa]
    flapper_offset : ndarray
        Flapper offset :math:`x_d = r\\theta`; positive closes nozzle 1, so the
        approached nozzle distance is ``clearance - flapper_offset``. [m]
    spool_position : ndarray
        Spool displacement :math:`x_v`. [m]
    nozzle_pressure_1, nozzle_pressure_2 : ndarray
        Nozzle back pressures :math:`P_1, P_2`. [Pa]
    clearance : float
        Zero-position clearance :math:`x_{d0}` simulated (the mean of the two
        nozzle gaps). [m]
    model : str
        ``"nonlinear"`` or ``"linearised"``.
    command : CurrentCommand
        The coil current command.
    states : ndarray, shape (n, 7)
        Every state at every sample (columns :data:`STATE_NAMES`).
    method : str
        Integrator used (``"compiled"``, ``"bdf"`` or ``"rosenbrock"``).
    steps : int
        Accepted integrator steps.
    function_evaluations : int
        Right-hand-side evaluations.
    jacobian_evaluations : int
        Analytic Jacobian evaluations.
    clearance_by_nozzle : tuple of float
        Gaps of nozzle 1 and nozzle 2 simulated (equal unless eroded
        one-sidedly). [m]
    """

    t: FloatArray
    current: FloatArray
    brake_pressure: FloatArray
    flapper_offset: FloatArray
    spool_position: FloatArray
    nozzle_pressure_1: FloatArray
    nozzle_pressure_2: FloatArray
    clearance: float
    model: str
    command: CurrentCommand
    states: FloatArray
    method: str
    steps: int
    function_evaluations: int
    jacobian_evaluations: int
    clearance_by_nozzle: tuple[float, float] = (math.nan, math.nan)


def simulate(
    valve: ValveType,
    command: CurrentCommand,
    duration: float,
    *,
    clearance: float | tuple[float, float] | None = None,
    model: ModelName = "nonlinear",
    points: int | None = None,
    rtol: float = 1e-4,
    atol: float = 1e-4,
    method: Literal["bdf", "rosenbrock", "compiled"] = "compiled",
    max_steps: int = 100_000,
    initial_state: npt.ArrayLike | None = None,
) -> SimulationResult:
    """Simulate the valve's response to a coil-current command (eqs 1-10).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    command : CurrentCommand
        Coil current :math:`i(t)`.
    duration : float
        Simulated time from the rest state at t = 0, ``1e-9 <= duration <= 1e4``.
        [s]
    clearance : float, pair of float, or None, optional
        Zero-position clearance :math:`x_{d0}`, or the gaps of nozzle 1 and
        nozzle 2 after one-sided erosion (:func:`engine.model.check_gaps`);
        default the valve's initial one, allowed ``0 < gap <= 2 * initial``. [m]
    model : {"nonlinear", "linearised"}, optional
        Model variant (default ``"nonlinear"``).
    points : int or None, optional
        Number of uniformly spaced output samples including both ends, >= 2;
        default one per 0.1 ms (at least 201, at most 20001).
    rtol : float, optional
        Relative tolerance of the local error, ``1e-8 <= rtol <= 1e-1``.
    atol : float, optional
        Absolute tolerance on the scaled states (1 mrad, 1 rad/s, 1 MPa, 0.1 mm,
        1 cm/s, 1 MPa per unit), ``1e-10 <= atol <= 1e-1``.
    method : {"compiled", "bdf", "rosenbrock"}, optional
        ``"compiled"`` (default): the L-stable Rosenbrock pair ode23s [1]_ with
        the analytic Jacobian, its step loop, dense output and breakpoints in
        compiled code (:mod:`engine.compiled`), its local test at
        :func:`engine.integrators._local_tolerance` of ``rtol`` and ``atol``
        (tighter, so that its global error is about LSODA's at the same
        tolerances). ``"bdf"``: ODEPACK's LSODA through
        :func:`scipy.integrate.odeint` with the analytic Jacobian (compiled per
        coefficient set, filled in place), which runs the implicit BDF formulas
        (Newton iteration on :func:`jacobian`) while the problem is stiff and
        Adams formulas where it is not. ``"rosenbrock"``: the same pair as
        ``"compiled"`` in pure Python, the reference the compiled one is tested
        against (slower).
    max_steps : int, optional
        Step budget between two output times (``"compiled"``, ``"bdf"``: as
        ODEPACK's ``mxstep``) or over the run (``"rosenbrock"``); exceeding it
        raises :class:`IntegrationError`.
    initial_state : array_like, shape (7,), optional
        State at t = 0, ordered as :data:`engine.model.STATE_NAMES`; default the
        rest state (:func:`engine.model.initial_state`). :func:`held_state` gives
        the state settled at a held current. [SI]

    Returns
    -------
    SimulationResult
        Time histories of current, brake pressure, flapper offset, spool position
        and both nozzle pressures.

    Raises
    ------
    InputRangeError
        On a bad clearance, duration, points, tolerance or model name.
    IntegrationError
        If the integration fails (step budget exceeded, step-size underflow,
        non-finite states); no partial result is returned.

    Notes
    -----
    Integrates eqs 1-10 (:func:`rhs`; model.md section 2) from
    :func:`initial_state`. Both integrators step exactly onto each breakpoint of
    ``command`` (each linear piece is integrated on its own, the next one
    restarting from the state reached), and both use the analytic Jacobian
    (:func:`jacobian`). The local error test is, per component,

    .. math:: |e_k| \\le \\mathrm{rtol}\\,|y_k| + \\mathrm{atol}\\,s_k

    with the state scales :math:`s = (10^{-3}, 1, 10^6, 10^6, 10^{-4}, 10^{-2},
    10^6)` in SI; at the default ``rtol = atol = 1e-4`` the brake pressure of the
    paper's pulse is within 0.003 MPa of a converged solution (model.md
    section 3).
    """
    gaps = check_gaps(valve, clearance)
    _check_model(model)
    dur, n, rt, at = _check_run(duration, points, rtol, atol, max_steps)
    if method not in ("bdf", "rosenbrock", "compiled"):
        raise InputRangeError("method", method, "'bdf', 'rosenbrock' or 'compiled'")
    m = _coefficients(valve, gaps, model)
    y0 = _initial(m) if initial_state is None else _check_state(initial_state)
    t_out = np.linspace(0.0, dur, n)
    if method == "bdf":
        ys, steps, nfe, nje = _integrate_odepack(
            m, command, y0, t_out, rt, at, max_steps
        )
    elif method == "compiled":
        ys, steps, nfe, nje = _integrate_compiled(
            m,
            command,
            y0,
            t_out,
            _local_tolerance(rt),
            _local_tolerance(at),
            max_steps,
        )
    else:
        traj = _integrate(
            m,
            command,
            y0,
            dur,
            _local_tolerance(rt),
            _local_tolerance(at),
            max_steps,
        )
        ys = _hermite(traj, t_out)
        steps = traj.steps
        nfe = 1 + 3 * (traj.steps + traj.rejected)
        nje = traj.steps + traj.rejected
    current = (
        _sampled_current(command, t_out)
        if method == "compiled"
        else np.asarray(command.current(t_out), dtype=float)
    )
    return _result(
        m, command, t_out, current, ys, (steps, nfe, nje), gaps, model, method
    )


def simulate_batch(
    problems: Sequence[tuple[ValveType, float | Gaps | None]],
    command: CurrentCommand,
    duration: float,
    *,
    model: ModelName = "nonlinear",
    points: int | None = None,
    rtol: float = 1e-4,
    atol: float = 1e-4,
    max_steps: int = 100_000,
) -> list[SimulationResult]:
    """Simulate many valves or clearances under one command in one compiled call.

    Parameters
    ----------
    problems : sequence of (ValveType, clearance)
        Each a valve and its clearance, pair of nozzle gaps or None (as
        :func:`simulate`'s ``valve`` and ``clearance``); at least one. [-, m]
    command : CurrentCommand
        Coil current :math:`i(t)`, shared.
    duration : float
        Simulated time, shared (as :func:`simulate`). [s]
    model : {"nonlinear", "linearised"}, optional
        Model variant.
    points : int or None, optional
        Output samples, shared (as :func:`simulate`).
    rtol, atol : float, optional
        Tolerances (as :func:`simulate`).
    max_steps : int, optional
        Step budget of each problem between two output times.

    Returns
    -------
    list of SimulationResult
        One per problem, in order, each equal to ``simulate(valve, command,
        duration, clearance=..., method="compiled", ...)``'s.

    Raises
    ------
    InputRangeError
        On a bad argument of any problem (nothing is simulated).
    IntegrationError
        If any simulation fails (no partial result).

    Notes
    -----
    The problems are independent and spread over the cores
    (:func:`engine.compiled.integrate_batch`, numba's ``prange``); each is
    integrated by the same sequential code as :func:`simulate`, so the results
    do not depend on the number of threads.
    """
    if len(problems) < 1:
        raise InputRangeError("problems", problems, "at least one (valve, clearance)")
    _check_model(model)
    dur, n, rt, at = _check_run(duration, points, rtol, atol, max_steps)
    gaps = [check_gaps(v, c) for v, c in problems]
    ms = [_coefficients(v, g, model) for (v, _), g in zip(problems, gaps, strict=True)]
    t_out = np.linspace(0.0, dur, n)
    seg = compiled.segments_array(command.segments(0.0, dur))
    out = np.empty((len(ms), n, 7))
    counts = np.zeros((len(ms), 5), dtype=np.int64)
    reached = np.empty(len(ms))
    compiled.integrate_batch(
        np.array([compiled.pack(m) for m in ms]),
        seg,
        np.array([_initial(m) for m in ms]),
        _SCALE,
        _local_tolerance(rt),
        _local_tolerance(at),
        max_steps,
        t_out,
        out,
        counts,
        reached,
    )
    for k, m in enumerate(ms):
        if counts[k, 4] != compiled.OK:
            raise _compiled_failure(
                int(counts[k, 4]), float(reached[k]), dur, m.clearance, max_steps
            )
    current = _sampled_current(command, t_out)
    return [
        _result(
            m,
            command,
            t_out,
            current,
            out[k],
            (int(counts[k, 0]), int(counts[k, 2]), int(counts[k, 3])),
            g,
            model,
            "compiled",
        )
        for k, (m, g) in enumerate(zip(ms, gaps, strict=True))
    ]


def _check_run(
    duration: float,
    points: int | None,
    rtol: float,
    atol: float,
    max_steps: int,
) -> tuple[float, int, float, float]:
    """Validated duration, output points and tolerances of :func:`simulate`."""
    dur = _finite("duration", duration, "1e-9 s <= duration <= 1e4 s")
    if not 1e-9 <= dur <= 1e4:
        raise InputRangeError("duration", duration, "1e-9 s <= duration <= 1e4 s")
    if points is None:
        n = int(min(20001, max(201, round(dur / 1e-4) + 1)))
    else:
        if isinstance(points, bool) or not isinstance(points, int | np.integer):
            raise InputRangeError("points", points, "an integer >= 2")
        n = int(points)
        if n < 2 or n > 10_000_000:
            raise InputRangeError("points", points, "an integer 2 <= points <= 1e7")
    rt = _finite("rtol", rtol, "1e-8 <= rtol <= 1e-1")
    if not 1e-8 <= rt <= 1e-1:
        raise InputRangeError("rtol", rtol, "1e-8 <= rtol <= 1e-1")
    at = _finite("atol", atol, "1e-10 <= atol <= 1e-1")
    if not 1e-10 <= at <= 1e-1:
        raise InputRangeError("atol", atol, "1e-10 <= atol <= 1e-1")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise InputRangeError("max_steps", max_steps, "an integer >= 1")
    return dur, n, rt, at


def _result(
    m: _Coefficients,
    command: CurrentCommand,
    t_out: FloatArray,
    current: FloatArray,
    ys: FloatArray,
    counts: tuple[int, int, int],
    gaps: Gaps,
    model: str,
    method: str,
) -> SimulationResult:
    steps, nfe, nje = counts
    return SimulationResult(
        t=t_out,
        current=current,
        brake_pressure=ys[:, 6].copy(),
        flapper_offset=ys[:, 0] * m.flapper_length,
        spool_position=ys[:, 4].copy(),
        nozzle_pressure_1=ys[:, 2].copy(),
        nozzle_pressure_2=ys[:, 3].copy(),
        clearance=0.5 * (gaps[0] + gaps[1]),
        model=model,
        command=command,
        states=ys,
        method=method,
        steps=steps,
        function_evaluations=nfe,
        jacobian_evaluations=nje,
        clearance_by_nozzle=gaps,
    )


HOLD_PIECE = 0.5
"""Length of each piece of a hold in :func:`held_state`. [s]"""

HOLD_LIMIT = 5.0
"""Longest hold :func:`held_state` simulates before it gives up. [s]"""


@functools.lru_cache(maxsize=256)
def _held(
    valve: ValveType, gaps: tuple[float, float], current: float, model: ModelName
) -> tuple[float, ...]:
    y = np.array(_initial(_coefficients(valve, gaps, model)))
    hold = CurrentCommand((0.0, 0.0), (current, current))
    scale = np.array([1e-3, 1.0, 1e6, 1e6, 1e-4, 1e-2, 1e6])
    elapsed = 0.0
    while elapsed < HOLD_LIMIT:
        r = simulate(
            valve,
            hold,
            HOLD_PIECE,
            clearance=gaps,
            model=model,
            points=11,
            initial_state=y,
        )
        elapsed += HOLD_PIECE
        moved = np.abs(r.states[-1] - r.states[-6]) / scale
        y = r.states[-1]
        # settled: the last quarter second moved the brake pressure by < 1 kPa
        # and the other states by < 1e-3 of their scales
        if abs(r.brake_pressure[-1] - r.brake_pressure[-6]) < 1e3 and np.all(
            moved[:6] < 1e-3
        ):
            return tuple(float(v) for v in y)
    raise IntegrationError(
        f"the valve did not settle within {HOLD_LIMIT:g} s at {current:g} A"
    )


def held_state(
    valve: ValveType,
    current: float,
    *,
    clearance: float | tuple[float, float] | None = None,
    model: ModelName = "nonlinear",
) -> FloatArray:
    """The state reached by holding ``current`` from rest until it settles.

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    current : float
        Held coil current, ``|current| <= 10 x rated``. [A]
    clearance : float, pair of float, or None, optional
        Clearance or the two nozzle gaps; default the initial one. [m]
    model : {"nonlinear", "linearised"}, optional
        Model variant.

    Returns
    -------
    ndarray, shape (7,)
        The settled state (the start of a step from a held current), ordered as
        :data:`engine.model.STATE_NAMES`. [SI]

    Raises
    ------
    InputRangeError
        On a bad current, clearance or model name.
    IntegrationError
        If the valve has not settled after :data:`HOLD_LIMIT` s (the last
        quarter second moving the brake pressure by 1 kPa or more).

    Notes
    -----
    The step from rest is simulated in pieces of :data:`HOLD_PIECE` s until a
    quarter second changes the brake pressure by less than 1 kPa (the cavity
    held between the metering edges, eq 10). A slow sweep would end on a
    quasi-static branch instead (:func:`engine.quasi_static.settled_state`);
    this is the state a held step leaves.
    """
    rated = valve.supply.rated_current
    c = _finite("current", current, f"|current| <= {10 * rated:g} A")
    if not abs(c) <= 10 * rated:
        raise InputRangeError("current", current, f"|current| <= {10 * rated:g} A")
    gaps = check_gaps(valve, clearance)
    y = np.array(_held(valve, gaps, c, _check_model(model)))
    return y
