"""A new valve type's tables from scratch, timed: prints figures, asserts nothing.

What the service computes for a type created by ``POST /valve-types`` before it
is ``ready``, each part timed on its own, in one fresh process:

- at creation (``thresholds.evaluate_new_type``): the eq 24 threshold, the level-6
  rate and, for a type on the duty model, the duty table;
- in the background (``thresholds.type_tables`` with the settings' default draws):
  the threshold distribution (64 x 16 draws in 2 worker processes) and the
  measurement tables (20 units);
- on first use (the start-up warm-up builds it for the presets): the 6 mA
  frequency-response table.

Targets: at most 60 s wall on 2 free cores, 120 s with spool
friction (``--friction 3``: a 3 N Coulomb force on the spool). The load average
is printed before and after: on a shared machine the wall time grows with it.

Run:  .venv/bin/python bench/type_tables.py [--type nfpsv-paper] [--friction 3]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from collections.abc import Callable
from typing import Any

from app.core.config import Settings
from app.prognosis import frequency, thresholds
from engine import compiled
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
    if args.friction:
        vt = with_overrides(vt, {"spool.friction_force": args.friction})
    s = Settings()
    print(
        f"type {args.type}, spool friction {args.friction:g} N; load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(f"compiled code loaded in {compiled.warm_up():.2f} s (not counted)")
    parts: list[tuple[str, Callable[[], Any]]] = [
        ("at creation", lambda: thresholds.evaluate_new_type(vt)),
        (
            "background tables",
            lambda: thresholds.type_tables(
                vt,
                n_calibration=s.type_calibration_draws,
                n_unit=s.type_unit_draws,
                n_measurement_units=s.type_measurement_units,
            ),
        ),
        (
            "6 mA frequency table",
            lambda: frequency._compute_table(vt, DEFAULT_AMPLITUDE),
        ),
    ]
    wall0, cpu0 = time.perf_counter(), _cpu()
    for name, run in parts:
        w, c = time.perf_counter(), _cpu()
        run()
        print(
            f"  {name:22s} {time.perf_counter() - w:6.1f} s wall "
            f"{_cpu() - c:6.1f} s CPU (workers included)",
            flush=True,
        )
    wall, cpu = time.perf_counter() - wall0, _cpu() - cpu0
    target = 120 if args.friction else 60
    print(
        f"type tables: {wall:.1f} s wall, {cpu:.1f} s CPU (target <= {target} s wall "
        f"on 2 free cores); load average {os.getloadavg()[0]:.1f} after"
    )


if __name__ == "__main__":
    main()
