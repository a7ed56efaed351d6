"""Integrators of the valve model: ODEPACK's LSODA and a Rosenbrock pair.

Both integrate one linear piece of the current command at a time, stepping exactly
onto each breakpoint, with the analytic Jacobian (:mod:`engine.jacobian`):

- :func:`_integrate_odepack`: ODEPACK's LSODA [1]_ through
  :func:`scipy.integrate.odeint` (implicit BDF formulas with Newton iteration
  while the problem is stiff, Adams otherwise).
- :func:`_integrate`: a pure-Python Rosenbrock method, Shampine's L-stable ode23s
  pair [2]_, on scaled states, with cubic Hermite output (:func:`_hermite`); the
  reference of the compiled pair.
- :func:`_integrate_compiled`: the same pair compiled (:mod:`engine.compiled`),
  its dense output taken inside the step loop; the default.

A failed integration raises :class:`~engine.exceptions.IntegrationError`. The
public entry point is :func:`engine.dynamics.simulate`.

References
----------
.. [1] L. R. Petzold, "Automatic selection of methods for solving stiff and nonstiff
   systems of ordinary differential equations," *SIAM J. Sci. Stat. Comput.*,
   vol. 4, no. 1, pp. 136-148, 1983, :doi:`10.1137/0904010`.
.. [2] L. F. Shampine and M. W. Reichelt, "The MATLAB ODE suite," *SIAM J. Sci.
   Comput.*, vol. 18, no. 1, pp. 1-22, 1997, :doi:`10.1137/S1064827594276424`.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.integrate import odeint

from engine import compiled
from engine.commands import CurrentCommand
from engine.exceptions import IntegrationError
from engine.jacobian import _compile_jac, _jac_array
from engine.model import _Coefficients, _compile_rhs

__all__: list[str] = []

FloatArray = npt.NDArray[np.float64]

_SCALE = np.array([1e-3, 1.0, 1e6, 1e6, 1e-4, 1e-2, 1e6])
"""Scale of each state for the integrator (a typical magnitude)."""

_LOCAL_FACTOR = 2.5
"""Factor :math:`c` of the Rosenbrock pair's local tolerance c tol^1.5."""

_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)


def _local_tolerance(tol: float) -> float:
    """Local error tolerance of the Rosenbrock pair for a requested ``tol``.

    The pair is of order 2, so its global error grows about as
    :math:`\\mathrm{tol}^{2/3}` where LSODA's grows about as :math:`\\mathrm{tol}`;
    its local test runs at :math:`\\min(\\mathrm{tol}, c\\,\\mathrm{tol}^{3/2})`,
    :math:`c` = :data:`_LOCAL_FACTOR`, so that at a given ``tol`` its global error
    is no larger than LSODA's (the paper's pulse at 1e-3 and 1e-4:
    ``bench/dynamics.py``, ``tests/engine/test_compiled.py``).
    """
    return min(tol, _LOCAL_FACTOR * float(tol**1.5))


def _sampled_current(command: CurrentCommand, t: FloatArray) -> FloatArray:
    """Coil current on the increasing grid ``t`` (compiled, as ``command.current``)."""
    out = np.empty(len(t))
    compiled.current(
        np.asarray(command.times, dtype=float),
        np.asarray(command.currents, dtype=float),
        t,
        out,
    )
    return out


class _Trajectory(NamedTuple):
    t: FloatArray
    y: FloatArray
    f: FloatArray
    steps: int
    rejected: int


def _integrate(
    m: _Coefficients,
    command: CurrentCommand,
    y0: list[float],
    duration: float,
    rtol: float,
    atol: float,
    max_steps: int,
) -> _Trajectory:
    scale = _SCALE
    inv_scale = 1.0 / scale
    # scaled Jacobian: Jz = D^-1 J D
    jscale = np.outer(inv_scale, scale)
    eye = np.eye(7)
    ts: list[float] = []
    ys: list[FloatArray] = []
    fs: list[FloatArray] = []
    steps = 0
    rejected = 0
    z = np.array(y0) * inv_scale
    h = 1e-6
    fun = _compile_rhs(m)
    for a, b, ia, slope in command.segments(0.0, duration):
        t = a
        fz = np.array(fun(z * scale, a, ia, slope, a)) * inv_scale
        # a knot at each segment start; at a breakpoint it repeats the time of the
        # previous segment's last knot with the right-limit derivative
        ts.append(t)
        ys.append(z)
        fs.append(fz)
        tdz = np.zeros(7)
        tdz[1] = m.torque_constant * slope / m.inertia * inv_scale[1]
        h = min(max(h, 1e-7), b - a)
        while t < b:
            if steps + rejected > max_steps:
                raise IntegrationError(
                    f"integration did not finish: more than {max_steps} steps at "
                    f"t = {t:.6g} s of {duration:g} s (clearance {m.clearance:.4g} m)"
                )
            last = False
            if t + h >= b - 1e-12 * max(1.0, abs(b)):
                h = b - t
                last = True
            i_t = ia + slope * (t - a)
            jz = _jac_array(z * scale, i_t, m) * jscale
            w = eye - (h * _D) * jz
            try:
                winv = np.linalg.inv(w)
            except np.linalg.LinAlgError as exc:
                raise IntegrationError(
                    f"singular iteration matrix at t = {t:.6g} s"
                ) from exc
            k1 = winv @ (fz + (h * _D) * tdz)
            f1 = np.array(fun((z + 0.5 * h * k1) * scale, t + 0.5 * h, ia, slope, a))
            f1 *= inv_scale
            k2 = winv @ (f1 - k1) + k1
            znew = z + h * k2
            f2 = np.array(fun(znew * scale, t + h, ia, slope, a)) * inv_scale
            k3 = winv @ (f2 - _E32 * (k2 - f1) - 2.0 * (k1 - fz) + (h * _D) * tdz)
            err_vec = (h / 6.0) * (k1 - 2.0 * k2 + k3)
            tol = atol + rtol * np.maximum(np.abs(z), np.abs(znew))
            err = float(np.sqrt(np.mean((err_vec / tol) ** 2)))
            if not math.isfinite(err):
                err = 1e10
            if err <= 1.0:
                t = b if last else t + h
                z = znew
                fz = f2
                ts.append(t)
                ys.append(z)
                fs.append(fz)
                steps += 1
                fac = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** (-1.0 / 3.0))
                h = h * max(fac, 0.2)
            else:
                rejected += 1
                h = h * max(0.2, 0.9 * err ** (-1.0 / 3.0))
                if h < 1e-14 * max(1.0, abs(t)):
                    raise IntegrationError(
                        f"step size underflow at t = {t:.6g} s "
                        f"(clearance {m.clearance:.4g} m)"
                    )
    ta = np.array(ts)
    ya = np.array(ys) * scale
    fa = np.array(fs) * scale
    if not np.all(np.isfinite(ya)):
        raise IntegrationError("integration produced non-finite states")
    return _Trajectory(ta, ya, fa, steps, rejected)


_FAILURES = {
    compiled.TOO_MANY_STEPS: "integration did not finish: more than {max_steps} steps",
    compiled.STEP_UNDERFLOW: "step size underflow",
    compiled.SINGULAR: "singular iteration matrix",
    compiled.NOT_FINITE: "integration produced non-finite states",
}


def _compiled_failure(
    status: int, reached: float, duration: float, clearance: float, max_steps: int
) -> IntegrationError:
    what = _FAILURES[status].format(max_steps=max_steps)
    return IntegrationError(
        f"{what} at t = {reached:.6g} s of {duration:g} s (clearance {clearance:.4g} m)"
    )


def _integrate_compiled(
    m: _Coefficients,
    command: CurrentCommand,
    y0: list[float],
    t_out: FloatArray,
    rtol: float,
    atol: float,
    max_steps: int,
) -> tuple[FloatArray, int, int, int]:
    """Integrate with the compiled Rosenbrock pair (:func:`engine.compiled.integrate`).

    The scheme of :func:`_integrate` with its dense output taken on ``t_out``
    inside the compiled step loop; returns the states on ``t_out``, accepted
    steps, right-hand-side and Jacobian evaluations.
    """
    duration = float(t_out[-1])
    seg = compiled.segments_array(command.segments(0.0, duration))
    out = np.empty((len(t_out), 7))
    counts = np.zeros(5, dtype=np.int64)
    reached = compiled.integrate(
        compiled.pack(m),
        seg,
        np.asarray(y0, dtype=float),
        _SCALE,
        rtol,
        atol,
        max_steps,
        t_out,
        out,
        counts,
    )
    if counts[4] != compiled.OK:
        raise _compiled_failure(
            int(counts[4]), float(reached), duration, m.clearance, max_steps
        )
    return out, int(counts[0]), int(counts[2]), int(counts[3])


def _integrate_odepack(
    m: _Coefficients,
    command: CurrentCommand,
    y0: list[float],
    t_out: FloatArray,
    rtol: float,
    atol: float,
    max_steps: int,
) -> tuple[FloatArray, int, int, int]:
    """Integrate with ODEPACK's LSODA (analytic Jacobian), piece by piece."""
    out = np.empty((len(t_out), 7))
    y = np.array(y0)
    atol_vec = atol * _SCALE
    steps = nfe = nje = 0
    duration = float(t_out[-1])
    filled = 0
    fun = _compile_rhs(m)
    jac = _compile_jac(m)  # fills one array in place; odeint copies it

    for a, b, ia, slope in command.segments(0.0, duration):
        last = b >= duration
        inside = t_out[filled:]
        inside = inside[inside <= b] if last else inside[inside < b]
        times = np.concatenate(([a], inside, [b]))
        with warnings.catch_warnings():
            # a failure is reported through infodict and raised below
            warnings.simplefilter("ignore")
            sol, info = odeint(
                fun,
                y,
                times,
                args=(ia, slope, a),
                Dfun=jac,
                rtol=rtol,
                atol=atol_vec,
                full_output=True,
                mxstep=max_steps,
                tcrit=np.array([b]),
                h0=1e-7,
            )
        message = str(info["message"])
        if message != "Integration successful." or not np.all(np.isfinite(sol)):
            reached = float(info["tcur"][-1]) if len(info["tcur"]) else a
            raise IntegrationError(
                f"integration failed at t = {reached:.6g} s (clearance "
                f"{m.clearance:.4g} m, step budget {max_steps} steps per piece): "
                f"{message}"
            )
        k = len(inside)
        out[filled : filled + k] = sol[1 : 1 + k]
        filled += k
        y = sol[-1]
        steps += int(info["nst"][-1])
        nfe += int(info["nfe"][-1])
        nje += int(info["nje"][-1])
    if filled != len(t_out):  # pragma: no cover - guarded by construction
        raise IntegrationError("output grid not covered by the integration")
    return out, steps, nfe, nje


def _hermite(traj: _Trajectory, t_out: FloatArray) -> FloatArray:
    """Cubic Hermite interpolation of the accepted steps at ``t_out``."""
    t, y, f = traj.t, traj.y, traj.f
    k = np.searchsorted(t, t_out, side="right") - 1
    k = np.clip(k, 0, len(t) - 2)
    # at a breakpoint two knots share a time: skip zero-length intervals
    h = t[k + 1] - t[k]
    zero = h <= 0.0
    k = np.where(zero & (k + 2 < len(t)), k + 1, k)
    h = t[k + 1] - t[k]
    hs = np.where(h > 0.0, h, 1.0)
    s = ((t_out - t[k]) / hs)[:, None]
    hh = hs[:, None]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    out = h00 * y[k] + h10 * hh * f[k] + h01 * y[k + 1] + h11 * hh * f[k + 1]
    return np.asarray(out, dtype=float)
