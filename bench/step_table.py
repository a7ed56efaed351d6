"""Step table of both presets, new and worn: prints figures, asserts nothing.

Up and down steps of 5 and 10 mA from a current held at 10, 25 and 40 mA (the
valve settled there first, :func:`engine.dynamics.held_state`), and the rated
0 -> 60 mA step, at 50 um (new) and 58 um (worn), for ``nfpsv-paper`` (eqs 1-10
alone) and ``nfpsv-steel`` (with the spool feedback spring): 10-90 % rise (a down
step: its 90-10 % fall), overshoot (undershoot) as a fraction of the pressure
change, and the settling time into a 2 % band of the change. Then the speed
figures: one 0.4 s simulation of the paper's pulse per preset, and a valve's
frequency response read from the type tables (all four amplitudes, now and new),
and the frequency table read at an off-grid clearance against a direct
computation there.

Run:  OMP_NUM_THREADS=1 .venv/bin/python bench/step_table.py [repeats]
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
import time

import numpy as np

from engine import commands as cm
from engine import dynamics as d
from engine import frequency
from engine.metrics import step_metrics
from engine.parameters import PAPER_VALVE, STEEL_VALVE, ValveType
from engine.units import MICROMETRE, MILLIAMPERE

STEPS = [(a, a + s) for a in (10.0, 25.0, 40.0) for s in (5.0, 10.0, -5.0, -10.0)]
STEPS.append((0.0, 60.0))
HOLD = 0.25  # s simulated after the step


def step_row(valve: ValveType, i0: float, i1: float, clearance: float) -> str:
    """One line of the table: rise, overshoot, 2 % settling of one step."""
    start = d.held_state(valve, i0 * MILLIAMPERE, clearance=clearance)
    cmd = cm.CurrentCommand((0.0, 0.0), (i0 * MILLIAMPERE, i1 * MILLIAMPERE))
    r = d.simulate(valve, cmd, HOLD, clearance=clearance, initial_state=start)
    down = i1 < i0
    m = step_metrics(
        dataclasses.replace(r, brake_pressure=-r.brake_pressure) if down else r,
        desired_pressure=valve.supply.rated_pressure,
        on=0.0,
        off=HOLD,
    )
    p0, pf = r.brake_pressure[0] / 1e6, r.brake_pressure[-1] / 1e6
    return (
        f"  {i0:4.0f} -> {i1:4.0f} mA  {p0:6.2f} -> {pf:6.2f} MPa  "
        f"rise {m.rise_time * 1e3:6.1f} ms  overshoot {m.overshoot * 100:5.1f} %  "
        f"settling(2 %) {m.regulation_time_2pct * 1e3:6.1f} ms"
    )


def median_time(fun, repeats: int) -> float:
    """Median wall time of ``fun()`` over ``repeats`` calls, after one warm-up."""
    fun()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fun()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 21
    print(
        f"step table; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    for valve in (PAPER_VALVE, STEEL_VALVE):
        for um in (50.0, 58.0):
            kw = valve.torque_motor.spool_feedback_stiffness
            print(f"{valve.name} at {um:g} um (K_w = {kw:g} N m/m)")
            for i0, i1 in STEPS:
                print(step_row(valve, i0, i1, um * MICROMETRE))
    square = cm.CurrentCommand.square_wave()
    for valve in (PAPER_VALVE, STEEL_VALVE):
        t = median_time(lambda v=valve: d.simulate(v, square, 0.4), repeats)
        print(f"0.4 s simulation of the 60 mA pulse, {valve.name}: {t * 1e3:.2f} ms")
    tables = [
        frequency.frequency_table(STEEL_VALVE, a)
        for a in frequency.TABULATED_AMPLITUDES
    ]

    def read() -> None:
        for tb in tables:
            tb.at(50.0 * MICROMETRE)
            tb.at(55.3 * MICROMETRE)

    t = median_time(read, repeats)
    print(
        f"a valve's frequency response (four amplitudes, now and new, from the "
        f"type tables): {t * 1e3:.3f} ms"
    )
    off = 53.0 * MICROMETRE
    for tb in tables:
        at = tb.at(off)
        direct = frequency.frequency_response(
            STEEL_VALVE, at["clearance_by_nozzle"], amplitude=tb.amplitude
        )
        k = tb.clearances.index(STEEL_VALVE.pilot.initial_clearance)
        new = frequency.frequency_response(STEEL_VALVE, amplitude=tb.amplitude)
        db = 20 * np.log10(direct.gain / new.gain[0])
        print(
            f"  {tb.amplitude / MILLIAMPERE:4g} mA at {off / MICROMETRE:g} um: table "
            f"vs direct max |d gain| {np.abs(at['gain_db'] - db).max():.3f} dB, "
            f"max |d phase| {np.abs(at['phase_deg'] - direct.phase_deg).max():.2f} "
            "deg; "
            f"-3 dB {at['bandwidth']:.1f} / {direct.bandwidth:.1f} Hz, "
            f"-90 deg {at['phase_90']:.1f} / {direct.phase_90:.1f} Hz "
            f"(new: {tb.bandwidth[k]:.1f}, {tb.phase_90[k]:.1f} Hz)"
        )


if __name__ == "__main__":
    main()
