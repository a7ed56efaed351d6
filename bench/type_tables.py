"""A valve type's tables from scratch, timed: prints figures, asserts nothing.

What the service computes for a new type (``POST /valve-types``, then the
background tables and the start-up warm-up), each part timed on its own, in one
fresh process:

- the eq 24 threshold (``life._compute_threshold``) and the level-6 rate (with
  the duty table of a type with its own duty);
- the background tables (``life.type_tables``): the threshold distribution
  (``engine.threshold_distribution``, 64 x 16 = 1024 draws in 2 worker
  processes, with its acceptance screening) and the measurement tables (20
  units), timed apart;
- the erosion-rate table, the duty table and the 6 mA frequency-response table.

Targets on 2 free cores: a type's tables at most 60 s wall (120 s with spool
friction, issue 24) and at most 10 s (issue 25). The machine's load average is
printed before and after (on a shared machine the wall time grows with it; the
CPU time of this process and its workers is printed too).

Run:  OMP_NUM_THREADS=1 .venv/bin/python bench/type_tables.py
      [--type nfpsv-steel] [--friction 3]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from collections.abc import Callable
from typing import Any

from app.services import frequency, life
from app.services import measurements as measurement_service
from engine import compiled
from engine import threshold_distribution as engine_td
from engine.frequency import DEFAULT_AMPLITUDE
from engine.parameters import get_preset, with_overrides


def _cpu() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--type", default="nfpsv-paper")
    ap.add_argument(
        "--friction", type=float, default=0.0, help="spool friction force [N]"
    )
    args = ap.parse_args()
    vt = get_preset(args.type)
    label = args.type
    if args.friction:
        vt = with_overrides(vt, {"spool.friction_force": args.friction})
        label += f" with {args.friction:g} N spool friction"
    print(f"type {label}; load average {os.getloadavg()[0]:.1f} on 2 cores")
    print(f"compiled code loaded in {compiled.warm_up():.2f} s (not counted)")
    found: dict[str, Any] = {}

    def distribution() -> None:
        found["d"] = engine_td.threshold_distribution(
            vt,
            n_calibration=engine_td.DEFAULT_N_CALIBRATION,
            n_unit=engine_td.DEFAULT_N_UNIT,
        )

    parts: list[tuple[str, Callable[[], Any]]] = [
        ("threshold + rate6", lambda: life.evaluate_new_type(vt)),
        ("threshold distribution", distribution),
        (
            "measurement tables",
            lambda: measurement_service.compute_table(
                vt, measurement_service.TABLE_UNITS
            ),
        ),
        ("rate table", lambda: life._compute_rate_table(vt)),
        ("duty table", lambda: life._compute_duty_table(vt)),
        ("frequency table", lambda: frequency._compute_table(vt, DEFAULT_AMPLITUDE)),
    ]
    wall0, cpu0 = time.perf_counter(), _cpu()
    background = [0.0, 0.0]
    for name, run in parts:
        w, c = time.perf_counter(), _cpu()
        run()
        dw, dc = time.perf_counter() - w, _cpu() - c
        if name in ("threshold distribution", "measurement tables"):
            background[0] += dw
            background[1] += dc
        print(
            f"  {name:28s} {dw:6.1f} s wall {dc:6.1f} s CPU (workers included)",
            flush=True,
        )
    wall, cpu = time.perf_counter() - wall0, _cpu() - cpu0
    d = found["d"]
    print(
        f"  (distribution: {d.draws.size} draws, acceptance yield "
        f"{d.acceptance_yield}, {d.screened} screened, {d.rows_dropped} rows "
        f"dropped; p05 {d.quantile(0.05) * 1e6:.2f} um, median "
        f"{d.quantile(0.5) * 1e6:.2f} um)"
    )
    print(
        f"background tables (type_tables): {background[0]:.1f} s wall, "
        f"{background[1]:.1f} s CPU"
    )
    print(
        f"type tables: {wall:.1f} s wall, {cpu:.1f} s CPU (targets on 2 free cores: "
        f"<= 60 s, 120 s with spool friction; <= 10 s); load average "
        f"{os.getloadavg()[0]:.1f} after"
    )


if __name__ == "__main__":
    main()
