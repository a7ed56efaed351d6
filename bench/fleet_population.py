"""Benchmark of the service's fleet refit (target <= 1 s for 10,000 valves).

A SQLite database (migrated to head) gets 10,000 valves of ``nfpsv-paper`` with
stored factor evidence (each the likelihood of 3 teardown-like measurements, a
Gaussian of random mean and sd on the engine's grid, as the write path stores
it), then :func:`app.records.population.refit` (read the type's evidence rows,
fit, store the population; what every measurement write does in its
transaction) is timed, and the read of the answer memo's revision.

Prints wall and CPU time per refit (median of 5) and its parts (read, fit),
with the machine's load average.

Run: ``.venv/bin/python bench/fleet_population.py [valves] [--postgres URL]``
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime

import numpy as np
from sqlalchemy import insert

from app.core import migrations
from app.core.config import Settings
from app.core.db import Database, make_engine
from app.models import FactorEvidenceRow, Valve
from app.records import population
from engine.assimilation import FactorEvidence


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    n = int(args[0]) if args else 10_000
    url = None
    if "--postgres" in sys.argv:
        url = sys.argv[sys.argv.index("--postgres") + 1]
    tmp = tempfile.mkdtemp()
    url = url or f"sqlite:///{tmp}/bench.db"
    migrations.upgrade(url, "head")
    db = Database(make_engine(Settings(database_url=url).database_url))
    rng = np.random.default_rng(9)
    now = datetime.now(UTC)
    valves = [
        {
            "valve_id": f"B-{i:05d}",
            "valve_type": "nfpsv-paper",
            "flight_cycles_at_install": 0,
            "initial_clearance_um": 50.0,
            "flight_cycles": 5000,
            "revision": 1,
            "created_at": now,
            "updated_at": now,
        }
        for i in range(n)
    ]
    ev_rows = []
    for v in valves:
        ev = FactorEvidence.gaussian(
            float(rng.normal(math.log(1.6), 0.5)), float(rng.uniform(0.15, 0.6)), 3
        )
        ev_rows.append(
            {
                "valve_id": v["valve_id"],
                "valve_type": "nfpsv-paper",
                "log_likelihood": population.evidence_to_bytes(ev),
                "mean": ev.mean,
                "sd": ev.sd,
                "measurements": 3,
                "removed_for_cause": False,
                "confirmed_failure": False,
                "computed_at": now,
            }
        )
    with db.write() as s, s.begin():
        s.execute(insert(Valve.__table__), valves)
        s.execute(insert(FactorEvidenceRow.__table__), ev_rows)
    walls, cpus, reads = [], [], []
    pop = None
    for _ in range(5):
        with db.read() as s:
            t0 = time.perf_counter()
            population._load_evidence(s, "nfpsv-paper")
            reads.append(time.perf_counter() - t0)
        with db.write() as s, s.begin():
            t0, c0 = time.perf_counter(), time.process_time()
            pop = population.refit(s, "nfpsv-paper")
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    assert pop is not None
    load = os.getloadavg()[0]
    print(
        f"fleet refit, {n} valves x 3 measurements (stored evidence), "
        f"{db.engine.dialect.name}, load average {load:.1f}"
    )
    print(
        f"  refit (read + fit + store): median wall "
        f"{statistics.median(walls):.3f} s, CPU {statistics.median(cpus):.3f} s "
        f"(target <= 1 s); evidence read alone {statistics.median(reads):.3f} s"
    )
    print(
        f"  population: median {pop.median:.3f} [{pop.median_p05:.3f}, "
        f"{pop.median_p95:.3f}], log-sigma {pop.log_sigma:.3f}, valves {pop.valves}"
    )
    db.engine.dispose()


if __name__ == "__main__":
    main()
