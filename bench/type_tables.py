"""A valve type's tables from scratch, timed: prints figures, asserts nothing.

What the service computes for a new type (``POST /valve-types``, then the
start-up warm-up), each part timed on its own, in one fresh process:

- the eq 24 threshold (``life._compute_threshold``) and the level-6 rate;
- the threshold distribution (``engine.threshold_distribution``, 64 x 16 = 1024
  draws in 2 worker processes) and the measurement tables (20 units): the
  service's ``life.type_tables``;
- the erosion-rate table, the duty table and the frequency-response table.

Target: the whole at most 10 s wall on 2 free cores; the machine's load average
is printed before and after (on a shared machine the wall time grows with it;
the CPU time of this process and its workers is printed too).

Run:  .venv/bin/python bench/type_tables.py [--type nfpsv-paper]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from collections.abc import Callable
from typing import Any

from app.services import frequency, life
from engine import compiled
from engine.parameters import get_preset


def _cpu() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--type", default="nfpsv-paper")
    args = ap.parse_args()
    vt = get_preset(args.type)
    print(f"type {args.type}; load average {os.getloadavg()[0]:.1f} on 2 cores")
    print(f"compiled code loaded in {compiled.warm_up():.2f} s (not counted)")
    parts: list[tuple[str, Callable[[], Any]]] = [
        ("threshold + rate6", lambda: life.evaluate_new_type(vt)),
        ("distribution + measurement", lambda: life.type_tables(vt)),
        ("rate table", lambda: life._compute_rate_table(vt)),
        ("duty table", lambda: life._compute_duty_table(vt)),
        ("frequency table", lambda: frequency._compute_table(vt)),
    ]
    wall0, cpu0 = time.perf_counter(), _cpu()
    for name, run in parts:
        w, c = time.perf_counter(), _cpu()
        run()
        print(
            f"  {name:28s} {time.perf_counter() - w:6.1f} s wall "
            f"{_cpu() - c:6.1f} s CPU (workers included)",
            flush=True,
        )
    wall, cpu = time.perf_counter() - wall0, _cpu() - cpu0
    print(
        f"type tables: {wall:.1f} s wall, {cpu:.1f} s CPU (target <= 10 s wall on 2 "
        f"free cores); load average {os.getloadavg()[0]:.1f} after"
    )


if __name__ == "__main__":
    main()
