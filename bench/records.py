"""Benchmark of the records' intake with the counter checks: prints figures.

Posting 10,000 counter readings (one import, 1,000 a day-apart reading on each
of 10 aircraft, then 200 single ``PATCH /aircraft`` readings) and 10,000
aircraft oil samples (one batch, each between two readings, then 200 single
``POST /aircraft/{registration}/oil-samples``), in process through the HTTP
stack on a fresh SQLite database each run.

Run ``bench/records.py --base DIR`` to time the code in DIR (a checkout of
main, say) and this tree back to back, alternated, ``--repeats`` times each, in
child processes (``OMP_NUM_THREADS=1``); it prints each run, the medians, the
ratio of this tree to DIR, and the load average. The figures are CPU seconds
of the run's process (the client, the service and SQLite in it).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
AIRCRAFT = 10
PER_AIRCRAFT = 1000
SINGLES = 200
START = datetime(2023, 1, 1, tzinfo=UTC)


def _day(k: int, hours: int = 0) -> str:
    return (START + timedelta(days=k, hours=hours)).isoformat()


def one_run() -> dict[str, float]:
    """CPU seconds of this process (every thread: the client, the app and
    SQLite) of each phase on a fresh database (the code on ``sys.path``): on a
    busy machine the wall time is mostly waiting for a core."""
    from fastapi.testclient import TestClient

    from app.core import migrations
    from app.core.config import Settings
    from app.main import create_app

    tmp = Path(tempfile.mkdtemp(prefix="valve-life-bench-records-"))
    url = f"sqlite:///{tmp / 'r.db'}"
    migrations.upgrade(url)
    # no warm-up of the type tables in the background: only the intake is timed
    client = TestClient(create_app(Settings(database_url=url, warm_up=False)))
    client.__enter__()
    try:
        for i in range(AIRCRAFT):
            r = client.post(
                "/aircraft",
                json={"registration": f"AC-{i}", "flight_cycles": 0},
            )
            assert r.status_code == 201, r.text
            r = client.post(
                "/valves",
                json={"valve_id": f"V-{i}", "aircraft_registration": f"AC-{i}"},
            )
            assert r.status_code == 201, r.text
        out: dict[str, float] = {}
        readings = [
            {
                "registration": f"AC-{i}",
                "flight_cycles": 10 * (k + 1),
                "read_at": _day(k),
            }
            for i in range(AIRCRAFT)
            for k in range(PER_AIRCRAFT)
        ]
        t0 = time.process_time()
        r = client.post("/aircraft-counters", json={"readings": readings})
        out["import 10,000 readings"] = time.process_time() - t0
        assert r.status_code == 200, r.text
        t0 = time.process_time()
        for k in range(SINGLES):
            i, step = k % AIRCRAFT, PER_AIRCRAFT + k // AIRCRAFT
            r = client.patch(
                f"/aircraft/AC-{i}",
                json={"flight_cycles": 10 * (step + 1), "read_at": _day(step)},
            )
            assert r.status_code == 200, r.text
        out[f"{SINGLES} PATCH readings"] = time.process_time() - t0
        samples = [
            {
                "sample_id": f"S-{i}-{k}",
                "aircraft_registration": f"AC-{i}",
                "aircraft_flight_cycles": 10 * (k + 1) + 5,
                "sampled_at": _day(k, 12),
                "contamination_standard": "GJB420B",
                "contamination_class": "7",
            }
            for i in range(AIRCRAFT)
            for k in range(PER_AIRCRAFT)
        ]
        t0 = time.process_time()
        r = client.post("/oil-samples/batch", json={"samples": samples})
        out["batch 10,000 aircraft samples"] = time.process_time() - t0
        assert r.status_code == 201, r.text
        t0 = time.process_time()
        for k in range(SINGLES):
            i, step = k % AIRCRAFT, PER_AIRCRAFT + k // AIRCRAFT
            r = client.post(
                f"/aircraft/AC-{i}/oil-samples",
                json={
                    "sample_id": f"P-{i}-{k}",
                    "aircraft_flight_cycles": 10 * (step + 1) + 5,
                    "sampled_at": _day(step, 12),
                    "contamination_standard": "GJB420B",
                    "contamination_class": "7",
                },
            )
            assert r.status_code == 201, r.text
        out[f"{SINGLES} single aircraft samples"] = time.process_time() - t0
        return out
    finally:
        client.__exit__(None, None, None)


def _child(tree: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--one"],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def main() -> None:
    """Time DIR and this tree back to back and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--one", action="store_true", help="one run, JSON out")
    parser.add_argument("--base", type=Path, help="the tree to compare with")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one_run()))
        return
    trees = {"this tree": ROOT}
    if args.base is not None:
        trees = {"base": args.base.resolve(), "this tree": ROOT}
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
    for r in range(args.repeats):
        order = list(trees) if r % 2 == 0 else list(reversed(trees))
        for name in order:
            got = _child(trees[name])
            runs[name].append(got)
            print(
                f"{name} run {r + 1}: "
                + ", ".join(f"{k} {v:.2f} s" for k, v in got.items())
            )
    medians = {
        name: {k: statistics.median(x[k] for x in rs) for k in rs[0]}
        for name, rs in runs.items()
    }
    for name, m in medians.items():
        print(f"median {name}: " + ", ".join(f"{k} {v:.2f} s" for k, v in m.items()))
    if "base" in medians:
        base, new = medians["base"], medians["this tree"]
        for k in base:
            print(f"ratio this tree / base, {k}: {new[k] / base[k]:.2f}")
        print(f"ratio of totals: {sum(new.values()) / sum(base.values()):.2f}")
    print("load average (1, 5, 15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
