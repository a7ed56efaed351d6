"""Benchmark of the valve dynamics: prints figures, asserts nothing.

One 0.4 s simulation of the paper's square wave (60 mA, 0.2 s pulse) at 50 um,
output on the default grid (4001 points), three arms on the very same right-hand
side (``engine.model._compile_rhs``, the function our integrator calls), each
pulse edge integrated as its own piece from the state reached, all at the same
``rtol`` and the same scaled ``atol`` vector:

``valve-life``
    ``simulate`` as shipped: the Rosenbrock pair ode23s compiled
    (``engine.compiled``), analytic Jacobian, step loop and dense output in
    machine code.
``LSODA+J``
    ``simulate(method="bdf")``: ODEPACK LSODA through ``odeint`` with the analytic
    Jacobian (the default before the compiled pair).
``odeint+FD``
    The strict baseline: the same Fortran code with the same options (output
    grid, ``tcrit``, ``h0``, ``mxstep``); only the Jacobian differs, LSODA's own
    finite differences (no ``Dfun``).
``solve_ivp``
    The literal reading of "scipy's LSODA with a finite-difference Jacobian":
    ``scipy.integrate.solve_ivp(method="LSODA")`` without ``jac``, its default
    first step (faster for it than ours), dense output evaluated on the grid.

The arms are timed in rounds, the order rotated each round so that a load from
other processes on this shared 2-core machine falls on all alike; the figures are
medians over the rounds and the median of the per-round ratios. Every arm's
accuracy is printed as max |dP_b| against a tight reference (LSODA+J at
rtol = atol = 1e-8; it agrees with scipy's Radau at 1e-8 to about 1 Pa, printed).
Then the cold eq 24 threshold search (caches cleared), and last the step table
of both presets with the speed figures (``bench/step_table.py``).

Run:  .venv/bin/python bench/dynamics.py [repeats]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
import warnings
from collections.abc import Callable

import numpy as np
import step_table  # bench/step_table.py, beside this script
from scipy.integrate import odeint, solve_ivp

from engine import commands as cm
from engine import dynamics as d
from engine import integrators as ig
from engine import jacobian as ja
from engine import model as mo
from engine import threshold
from engine.parameters import PAPER_VALVE

REPEATS = 31
DURATION = 0.4
CLEARANCE = PAPER_VALVE.pilot.initial_clearance
COMMAND = cm.CurrentCommand.square_wave()
M = mo._coefficients(PAPER_VALVE, CLEARANCE, "nonlinear")
RHS = mo._compile_rhs(M)
T_OUT = np.linspace(0.0, DURATION, 4001)
PIECES = COMMAND.segments(0.0, DURATION)

Counts = tuple[int, int, int]  # steps, f evaluations, Jacobian evaluations


def ours(tol: float) -> tuple[np.ndarray, Counts]:
    r = d.simulate(PAPER_VALVE, COMMAND, DURATION, rtol=tol, atol=tol)
    return r.brake_pressure, (r.steps, r.function_evaluations, r.jacobian_evaluations)


def lsoda(tol: float) -> tuple[np.ndarray, Counts]:
    r = d.simulate(PAPER_VALVE, COMMAND, DURATION, rtol=tol, atol=tol, method="bdf")
    return r.brake_pressure, (r.steps, r.function_evaluations, r.jacobian_evaluations)


def odeint_fd(tol: float) -> tuple[np.ndarray, Counts]:
    """Same calls as ``engine.integrators._integrate_odepack``, without ``Dfun``."""
    y = np.array(mo._initial(M))
    out = []
    steps = nfe = nje = 0
    for a, b, ia, slope in PIECES:
        last = b >= DURATION
        inside = T_OUT[(T_OUT >= a) & ((T_OUT <= b) if last else (T_OUT < b))]
        times = np.concatenate(([a], inside, [b]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol, info = odeint(
                RHS,
                y,
                times,
                args=(ia, slope, a),
                rtol=tol,
                atol=tol * ig._SCALE,
                full_output=True,
                mxstep=100_000,
                tcrit=np.array([b]),
                h0=1e-7,
            )
        if info["message"] != "Integration successful.":
            raise RuntimeError(info["message"])
        out.append(sol[1 : 1 + len(inside)])
        y = sol[-1]
        steps += int(info["nst"][-1])
        nfe += int(info["nfe"][-1])
        nje += int(info["nje"][-1])
    return np.vstack(out)[:, 6], (steps, nfe, nje)


def ivp_lsoda(tol: float) -> tuple[np.ndarray, Counts]:
    y = np.array(mo._initial(M))
    out = []
    steps = nfe = nje = 0
    for a, b, ia, slope in PIECES:
        last = b >= DURATION
        inside = T_OUT[(T_OUT >= a) & ((T_OUT <= b) if last else (T_OUT < b))]
        sol = solve_ivp(
            lambda t, yy, ia=ia, slope=slope, a=a: RHS(yy, t, ia, slope, a),
            (a, b),
            y,
            method="LSODA",
            rtol=tol,
            atol=tol * ig._SCALE,
            dense_output=True,
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        out.append(sol.sol(inside).T)
        y = sol.y[:, -1]
        steps += len(sol.t) - 1
        nfe += sol.nfev
        nje += sol.njev
    return np.vstack(out)[:, 6], (steps, nfe, nje)


ARMS: dict[str, Callable[[float], tuple[np.ndarray, Counts]]] = {
    "valve-life": ours,
    "LSODA+J": lsoda,
    "odeint+FD": odeint_fd,
    "solve_ivp": ivp_lsoda,
}


def timed_rounds(
    tol: float, repeats: int
) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Wall and CPU time (this process's) of every arm, rounds rotated."""
    names = list(ARMS)
    times: dict[str, list[float]] = {n: [] for n in names}
    cpu: dict[str, list[float]] = {n: [] for n in names}
    for k in range(repeats):
        order = names[k % len(names) :] + names[: k % len(names)]
        for n in order:
            c0 = time.process_time()
            t0 = time.perf_counter()
            ARMS[n](tol)
            times[n].append(time.perf_counter() - t0)
            cpu[n].append(time.process_time() - c0)
    return times, cpu


def radau_reference(tol: float) -> np.ndarray:
    y = np.array(mo._initial(M))
    out = []
    for a, b, ia, slope in PIECES:
        last = b >= DURATION
        inside = T_OUT[(T_OUT >= a) & ((T_OUT <= b) if last else (T_OUT < b))]
        sol = solve_ivp(
            lambda t, yy, ia=ia, slope=slope, a=a: RHS(yy, t, ia, slope, a),
            (a, b),
            y,
            method="Radau",
            jac=lambda t, yy, ia=ia, slope=slope, a=a: ja._jac_t(
                yy, t, ia, slope, a, M
            ),
            rtol=tol,
            atol=tol * ig._SCALE,
            dense_output=True,
        )
        out.append(sol.sol(inside).T)
        y = sol.y[:, -1]
    return np.vstack(out)[:, 6]


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else REPEATS
    ref, _ = lsoda(1e-8)
    radau = radau_reference(1e-8)
    print(
        f"one {DURATION:g} s square-wave simulation (60 mA, 0.2 s pulse, "
        f"{CLEARANCE * 1e6:g} um, 4001 output points); medians of {repeats} rounds, "
        f"arm order rotated; load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} cores"
    )
    print(
        "reference: LSODA+J at rtol=atol=1e-8; vs scipy Radau at 1e-8: "
        f"max |dPb| {np.abs(ref - radau).max():.2f} Pa"
    )
    for tol in (1e-3, 1e-4):
        results = {n: f(tol) for n, f in ARMS.items()}  # warm-up and accuracy
        times, cpu = timed_rounds(tol, repeats)
        med = {n: statistics.median(v) for n, v in times.items()}
        med_cpu = {n: statistics.median(v) for n, v in cpu.items()}
        print(f"rtol = atol = {tol:g}")
        for n, (pb, (st, nf, nj)) in results.items():
            err = np.abs(pb - ref).max() / 1e6
            line = (
                f"  {n:11s} {med[n] * 1e3:6.2f} ms  ({st:4d} steps, {nf:5d} f, "
                f"{nj:3d} J)  max |dPb| {err:.4f} MPa"
            )
            if n != "valve-life":
                pair = statistics.median(
                    b / a for a, b in zip(times["valve-life"], times[n], strict=True)
                )
                line += (
                    f"  {n}/valve-life {med[n] / med['valve-life']:.2f}x "
                    f"(median of round ratios {pair:.2f}x; CPU time "
                    f"{med_cpu[n] / med_cpu['valve-life']:.2f}x)"
                )
            print(line)
        nf_ours = results["valve-life"][1][1]
        nf_fd = results["odeint+FD"][1][1]
        print(
            f"  bound on odeint+FD/valve-life with the same LSODA: {nf_fd}/{nf_ours} "
            f"f = {nf_fd / nf_ours:.2f}x (if our Jacobian and all overhead were free)"
        )
    print(f"load average after the rounds {os.getloadavg()[0]:.1f}")
    mo._compile_rhs.cache_clear()
    ja._compile_jac.cache_clear()
    for name in dir(threshold):
        cached = getattr(threshold, name)
        if hasattr(cached, "cache_clear"):
            cached.cache_clear()
    t0 = time.perf_counter()
    thr = threshold.failure_threshold(PAPER_VALVE)
    cold = time.perf_counter() - t0
    print(
        f"cold eq 24 threshold search: {cold:.3f} s -> {thr.clearance * 1e6:.2f} um "
        f"({thr.governing_criterion})"
    )
    code = (
        "import time; t0 = time.perf_counter(); "
        "from engine.parameters import PAPER_VALVE; "
        "from engine.threshold import failure_threshold; "
        "t1 = time.perf_counter(); r = failure_threshold(PAPER_VALVE); "
        "t2 = time.perf_counter(); "
        "print(f'{t1 - t0:.3f} {t2 - t1:.3f} {r.clearance * 1e6:.2f}')"
    )
    imp, search, um = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    print(f"fresh process: imports {imp} s + threshold search {search} s -> {um} um")
    step_table.main()


if __name__ == "__main__":
    main()
