"""The due list with measured valves, in process (prints figures).

Seeds a fleet through the real HTTP stack in process (FastAPI's TestClient on a
fresh SQLite file): ``--valves`` valves on ``--aircraft`` aircraft with 3 oil
samples each, then ``--measured`` of them get ``--readings`` clearance readings
each in one batch (``bench/service.py``'s fleet and readings). Then, alternated
``--repeats`` times, the due list (``app.planning.due.due_list``) is timed:

- cold: every answer memo dropped (the fleet Monte Carlo and every measured
  valve's own answer, its records and readings read and its posterior computed);
- measured valves cold: only the measured valves' answers and posteriors and
  the fleet forecast dropped (what a write to the measured valves costs);
- memoised: nothing dropped.

Then a measured valve's clearance and its remaining life, in that order, at as-of
counts not asked before (``answers.clearance_json``, ``answers.remaining_life_json``).

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python bench/due_measured.py \\
        [--valves 1200] [--aircraft 400] [--measured 300] [--readings 3-7]

To time other code on the same machine, put its tree first on the path
(``PYTHONPATH=/path/to/tree``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent


def _service_bench() -> Any:
    spec = importlib.util.spec_from_file_location("service_bench", ROOT / "service.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _drop(lru: Any, which: Any) -> None:
    """Drop the entries of an ``app.records.state.LRU`` whose key ``which``
    selects (with their bytes)."""
    with lru._lock:
        for key in [k for k in lru._data if which(k)]:
            del lru._data[key]
            lru.bytes -= lru._sizes.pop(key, 0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--valves", type=int, default=1200)
    parser.add_argument("--aircraft", type=int, default=400)
    parser.add_argument("--measured", type=int, default=300)
    sb = _service_bench()
    parser.add_argument("--readings", type=sb.parse_readings, default=(3, 7))
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    from fastapi.testclient import TestClient

    import app
    from app.core import migrations
    from app.core.config import Settings
    from app.main import create_app
    from app.planning import due

    tmp = Path(tempfile.mkdtemp(prefix="valve-life-due-"))
    url = f"sqlite:///{tmp / 'due.db'}"
    migrations.upgrade(url)
    client = TestClient(create_app(Settings(database_url=url, api_keys="")))
    client.__enter__()
    t0 = time.perf_counter()
    for i in range(args.valves):
        r = client.post(
            "/valves",
            json={
                "valve_id": f"FV-{i:05d}",
                "aircraft_registration": f"B-{i % args.aircraft:04d}",
                "flight_cycles_at_install": 0,
            },
        )
        assert r.status_code == 201, r.text
    samples = []
    for i in range(args.valves):
        a = i % args.aircraft
        for j, c in enumerate((0, 1500 + a % 500, 3000 + a % 900)):
            samples.append(
                sb.sample(f"FS-{i:05d}-{j}", f"FV-{i:05d}", c, 6 + (i + j) % 4, c // 4)
            )
    r = client.post("/oil-samples/batch", json={"samples": samples})
    assert r.status_code == 201, r.text
    step = max(args.valves // args.measured, 1)
    chosen = list(range(0, args.valves, step))[: args.measured]
    items = sb.measurement_items(chosen, args.aircraft, args.readings)
    r = client.post("/measurements/batch", json={"measurements": items})
    assert r.status_code == 201, r.text
    print(
        f"{app.__file__}: {args.valves} valves on {args.aircraft} aircraft, "
        f"{len(chosen)} measured ({len(items)} readings), seeded in process in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    state = client.app.state.service  # type: ignore[attr-defined]
    due.due_list(state)  # the type tables, loaded once
    own = ("remaining-life", "posterior", "fleet-forecast")
    times: dict[str, list[float]] = {"cold": [], "measured cold": [], "memoised": []}
    rows = 0
    for _ in range(args.repeats):
        for arm in times:
            if arm == "cold":
                _drop(state.answers, lambda key: True)
            elif arm == "measured cold":
                _drop(state.answers, lambda key: key[0] in own)
            t0 = time.perf_counter()
            rows = due.due_list(state)["count"]
            times[arm].append(time.perf_counter() - t0)
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"due_list ({rows} rows), median of {args.repeats} [s] (load {load}):")
    for arm, ts in times.items():
        runs = " ".join(f"{t:.3f}" for t in ts)
        print(f"  {arm:<14} {statistics.median(ts):.3f}   runs: {runs}")
    pair = _pair_times(state, [f"FV-{i:05d}" for i in chosen[:40]], args.repeats)
    print(
        "a measured valve's clearance, then its remaining life, at an as-of count "
        f"not asked before (service functions, median of {pair['calls']:.0f} "
        f"calls): clearance {pair['clearance'] * 1e3:.2f} ms, remaining life "
        f"{pair['remaining-life'] * 1e3:.2f} ms"
    )
    client.__exit__(None, None, None)
    return 0


def _pair_times(state: Any, valve_ids: list[str], repeats: int) -> dict[str, float]:
    """Median seconds of ``answers.clearance_json`` then ``answers.remaining_life_json``
    of each valve at an as-of count of its own not asked before (the second
    finds the posterior the first computed)."""
    from app.prognosis import answers

    calls = {
        "clearance": answers.clearance_json,
        "remaining-life": answers.remaining_life_json,
    }
    times: dict[str, list[float]] = {name: [] for name in calls}
    for rep in range(repeats):
        for k, vid in enumerate(valve_ids):
            at = 2500 + 50 * rep + k  # between its samples, before its last readings
            for name, call in calls.items():
                t0 = time.perf_counter()
                call(state, vid, at_flight_cycles=at)
                times[name].append(time.perf_counter() - t0)
    out = {name: statistics.median(t) for name, t in times.items()}
    return {**out, "calls": float(len(times["clearance"]))}


if __name__ == "__main__":
    raise SystemExit(main())
