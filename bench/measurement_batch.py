"""How long a large measurement batch holds the write transaction.

``POST /measurements/batch`` with ``--measurements`` readings (default 1000: a
teardown clearance, a dead zone, pressures at 30 and 60 mA and a quiescent flow
on each of ``measurements / 5`` valves, the README valve's oil history), in
process on a throwaway SQLite database. Prints the request's wall time and the
time spent inside the write transaction (``measurements._store``, which opens,
fills and commits it), i.e. how long every other writer waits.

Run: ``.venv/bin/python bench/measurement_batch.py [--measurements 1000]``. To
measure another revision of the code, put its checkout first on the path:
``PYTHONPATH=/tmp/base .venv/bin/python bench/measurement_batch.py``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any

from fastapi.testclient import TestClient

from app.core import migrations
from app.core.config import Settings
from app.main import create_app
from app.prognosis import measurements as measurement_service

T = "2026-08-05T10:00:00Z"


def _m(vid: str, mid: str, kind: str, value: float, **cond: float) -> dict[str, Any]:
    body: dict[str, Any] = {
        "measurement_id": mid,
        "valve_id": vid,
        "kind": kind,
        "value": value,
        "flight_cycles": 4000,
        "measured_at": T,
        "source": "inspection" if kind == "clearance_um" else "bench",
    }
    if cond:
        body["conditions"] = cond
    return body


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--measurements", type=int, default=1000)
    args = parser.parse_args()
    n_valves = max(args.measurements // 5, 1)
    url = f"sqlite:///{tempfile.mkdtemp()}/bench.db"
    migrations.upgrade(url)
    held: list[float] = []
    store = measurement_service._store

    def timed_store(*a: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return store(*a, **kw)
        finally:
            held.append(time.perf_counter() - t0)

    measurement_service._store = timed_store  # type: ignore[assignment]
    with TestClient(create_app(Settings(database_url=url))) as client:
        ids = [f"MB-{i:04d}" for i in range(n_valves)]
        for vid in ids:
            client.post(
                "/valves", json={"valve_id": vid, "flight_cycles": 5000}
            ).raise_for_status()
        samples = [
            {
                "valve_id": vid,
                "sample_id": f"{vid}-S{i}",
                "sampled_at": f"2026-0{i + 1}-01T00:00:00Z",
                "flight_cycles": c,
                "contamination_standard": "GJB420B",
                "contamination_class": str(lv),
            }
            for vid in ids
            for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
        ]
        client.post("/oil-samples/batch", json={"samples": samples}).raise_for_status()
        batch = []
        for k, vid in enumerate(ids):
            batch += [
                _m(vid, f"{vid}-TD", "clearance_um", 53.0 + 0.01 * (k % 100)),
                _m(vid, f"{vid}-DZ", "dead_zone_ma", 3.45),
                _m(vid, f"{vid}-P30", "brake_pressure_mpa", 9.6, current_ma=30.0),
                _m(vid, f"{vid}-P60", "brake_pressure_mpa", 21.0, current_ma=60.0),
                _m(vid, f"{vid}-Q", "quiescent_flow_lpm", 0.555),
            ]
        batch = batch[: args.measurements]
        # the measurement tables parsed once, as on a warm server
        client.post(
            "/measurements/batch", json={"measurements": batch[:1]}
        ).raise_for_status()
        held.clear()
        t0 = time.perf_counter()
        r = client.post("/measurements/batch", json={"measurements": batch[1:]})
        wall = time.perf_counter() - t0
        assert r.status_code == 201, r.text
        created = r.json()["created"]
        ef = client.get("/valve-types/nfpsv-paper/erosion-factor").json()
    print(f"load average {os.getloadavg()} on {os.cpu_count()} cores")
    print(
        f"batch of {created} measurements on {n_valves} valves: request {wall:.2f} s, "
        f"write transaction held {sum(held):.3f} s ({len(held)} transaction(s)); "
        f"fleet fit from {ef['valves']} valves, {ef['measurements']} measurements"
    )


if __name__ == "__main__":
    main()
