"""Benchmark of the valve dynamics (issue 2): prints figures, asserts nothing.

1. Median wall time of one 0.4 s simulation of the paper's square wave (60 mA,
   0.2 s) at 50 um with valve-life's integrator (Rosenbrock, analytic Jacobian).
2. The same problem with scipy's LSODA on the same right-hand side (the same
   scalar function the Rosenbrock integrator calls, current evaluated inline),
   with LSODA's own finite-difference Jacobian, at the same rtol and atol, each
   pulse edge integrated as its own segment as ours does.
3. The ratio, and both errors against a tight reference solution.
4. The cold eq 24 threshold search (fresh process state: cache cleared).

Run:  .venv/bin/python bench/dynamics.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from engine import dynamics as d
from engine.parameters import PAPER_VALVE
from engine.threshold import failure_threshold

REPEATS = 21


def ours(rtol: float, atol: float) -> d.SimulationResult:
    return d.simulate(
        PAPER_VALVE, d.CurrentCommand.square_wave(), 0.4, rtol=rtol, atol=atol
    )


def lsoda(rtol: float, atol: float, t_out: np.ndarray) -> np.ndarray:
    m = d._coefficients(PAPER_VALVE, PAPER_VALVE.pilot.initial_clearance, "nonlinear")
    rhs = d._compile_rhs(m)  # the very function our integrators call
    y = d._initial(m)
    out = []
    for a, b, current in ((0.0, 0.2, 0.06), (0.2, 0.4, 0.0)):
        sol = solve_ivp(
            lambda t, yy, c=current: rhs(yy, t, c, 0.0, 0.0),
            (a, b),
            y,
            method="LSODA",
            rtol=rtol,
            atol=atol * d._SCALE,
            dense_output=True,
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        sel = (t_out >= a) & ((t_out < b) if b < 0.4 else (t_out <= b))
        out.append(sol.sol(t_out[sel]).T)
        y = sol.y[:, -1]
    return np.vstack(out)


def paired_times(fa, fb, repeats: int = REPEATS) -> tuple[float, float, float]:
    """Median times of ``fa`` and ``fb`` and the median of their per-pair ratio.

    The two are timed alternately, so that a load from other processes on this
    shared machine falls on both alike.
    """
    ta, tb = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fa()
        t1 = time.perf_counter()
        fb()
        t2 = time.perf_counter()
        ta.append(t1 - t0)
        tb.append(t2 - t1)
    ratios = [b / a for a, b in zip(ta, tb, strict=True)]
    return statistics.median(ta), statistics.median(tb), statistics.median(ratios)


def main() -> None:
    t_out = np.linspace(0.0, 0.4, 4001)
    ref = d.simulate(
        PAPER_VALVE, d.CurrentCommand.square_wave(), 0.4, rtol=1e-7, atol=1e-7
    ).states
    print(
        "one 0.4 s square-wave simulation (60 mA, 0.2 s pulse, 50 um); medians of",
        REPEATS,
        "alternating runs",
    )
    for tol in (1e-3, 1e-4):
        ours(tol, tol)
        lsoda(tol, tol, t_out)
        t_ours, t_ls, ratio = paired_times(
            lambda tol=tol: ours(tol, tol), lambda tol=tol: lsoda(tol, tol, t_out)
        )
        r = ours(tol, tol)
        e_ours = np.abs(r.brake_pressure - ref[:, 6]).max() / 1e6
        e_ls = np.abs(lsoda(tol, tol, t_out)[:, 6] - ref[:, 6]).max() / 1e6
        print(
            f"  rtol=atol={tol:g}: valve-life {t_ours * 1e3:6.1f} ms ({r.steps} steps, "
            f"{r.function_evaluations} f, {r.jacobian_evaluations} J), "
            f"max |dPb| {e_ours:.4f} MPa"
        )
        print(
            f"  {'':14s} LSODA+FD  {t_ls * 1e3:6.1f} ms, max |dPb| {e_ls:.4f} MPa;"
            f" LSODA/valve-life: {t_ls / t_ours:.2f}x (median of pair ratios "
            f"{ratio:.2f}x)"
        )
    t0 = time.perf_counter()
    thr = failure_threshold(PAPER_VALVE)
    cold = time.perf_counter() - t0
    print(
        f"cold eq 24 threshold search: {cold:.3f} s -> {thr.clearance * 1e6:.2f} um "
        f"({thr.governing_criterion})"
    )


if __name__ == "__main__":
    main()
