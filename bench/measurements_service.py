"""Cost of the posterior in the service's answers, in process.

The README valve (levels 6, 7, 8 at 0, 2000, 4000 cycles; counter 5000) on a
throwaway SQLite database; uncached answers (a fresh ``at_flight_cycles`` on every
call, so no memoised answer is hit) of ``remaining_life`` and ``clearance``,
oil only (``use_measurements=False``) and with a teardown clearance plus a
six-reading bench test, alternated; then 20 measurements. Prints medians.

Run: ``.venv/bin/python bench/measurements_service.py [--calls 40]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from typing import Any

from fastapi.testclient import TestClient

from app.core import migrations
from app.core.config import Settings
from app.main import create_app
from app.prognosis import answers, life

T = "2026-08-05T10:00:00Z"


def _m(mid: str, kind: str, value: float, cycles: int, **cond: float) -> dict[str, Any]:
    body: dict[str, Any] = {
        "measurement_id": mid,
        "valve_id": "BV-0042",
        "kind": kind,
        "value": value,
        "flight_cycles": cycles,
        "measured_at": T,
        "source": "bench" if kind != "clearance_um" else "inspection",
    }
    if cond:
        body["conditions"] = cond
    return body


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=40)
    args = parser.parse_args()
    url = f"sqlite:///{tempfile.mkdtemp()}/bench.db"
    migrations.upgrade(url)
    with TestClient(create_app(Settings(database_url=url))) as client:
        state = client.app.state.service
        client.post(
            "/valves",
            json={"valve_id": "BV-0042", "flight_cycles": 5000},
        ).raise_for_status()
        samples = [
            {
                "valve_id": "BV-0042",
                "sample_id": f"S{i}",
                "sampled_at": f"2026-0{i + 1}-01T00:00:00Z",
                "flight_cycles": c,
                "contamination_standard": "GJB420B",
                "contamination_class": str(lv),
            }
            for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
        ]
        client.post("/oil-samples/batch", json={"samples": samples}).raise_for_status()
        bench = [
            _m("TD", "clearance_um", 53.5, 4000),
            _m("DZ", "dead_zone_ma", 3.5, 4000),
            _m("P60", "brake_pressure_mpa", 21.0, 4000, current_ma=60.0),
            _m("P30", "brake_pressure_mpa", 9.6, 4000, current_ma=30.0),
            _m("Q", "quiescent_flow_lpm", 0.555, 4000),
            _m("RT", "rise_time_ms", 44.0, 4000),
            _m("FT", "fall_time_ms", 45.0, 4000),
        ]
        r = client.post("/measurements/batch", json={"measurements": bench})
        assert r.status_code == 201, r.text
        at = iter(range(4000, 4000 + 100 * args.calls))

        def timed(fn: Any, **kw: Any) -> float:
            t0 = time.perf_counter()
            fn(state, None, "BV-0042", at_flight_cycles=next(at), **kw)
            return (time.perf_counter() - t0) * 1e3

        rows: dict[str, list[float]] = {}
        for _ in range(args.calls):
            for name, fn, use in (
                ("remaining life, oil only", life.remaining_life, False),
                ("remaining life, 7 readings", life.remaining_life, True),
                ("clearance, oil only", answers.clearance, False),
                ("clearance, 7 readings", answers.clearance, True),
            ):
                rows.setdefault(name, []).append(timed(fn, use_measurements=use))
        more = [
            _m(f"X{i}", "brake_pressure_mpa", 9.6, 4000 + 50 * i, current_ma=30.0)
            for i in range(13)
        ]
        client.patch("/valves/BV-0042", json={"flight_cycles": 9000})
        client.post(
            "/measurements/batch", json={"measurements": more}
        ).raise_for_status()
        at = iter(range(5000, 5000 + 100 * args.calls))
        for _ in range(args.calls):
            rows.setdefault("remaining life, 20 readings", []).append(
                timed(life.remaining_life, use_measurements=True)
            )
        used = life.remaining_life(state, None, "BV-0042")["basis"]["measurements"]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"readings used by the last answer: {used}")
    for name, values in rows.items():
        print(
            f"{name:32s} median {statistics.median(values):7.1f} ms "
            f"(min {min(values):6.1f}, {len(values)} calls)"
        )


if __name__ == "__main__":
    main()
