"""The due list in process (prints figures): ``GET /fleet/due`` through the
TestClient on a fresh SQLite file, N valves on N/5 aircraft with three samples
each: cold (every valve's own remaining-life answer), memoised, another query on
the memoised answers, the CSV, a ``before`` query (the fleet Monte Carlo for the
oil-only probabilities), and after one more sample (that valve's answer anew, the
rest carried over).

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python -u bench/due_list.py 10000
"""

import sys
import tempfile
import time

from fastapi.testclient import TestClient

from app.core import migrations
from app.core.config import Settings
from app.main import create_app
from engine import compiled

N = int(sys.argv[1])
A = N // 5
d = tempfile.mkdtemp()
url = f"sqlite:///{d}/x.db"
migrations.upgrade(url, "head")
c = TestClient(create_app(Settings(database_url=url, result_cache_size=4096)))
c.__enter__()
t = time.perf_counter()
for i in range(N):
    r = c.post(
        "/valves",
        json={
            "valve_id": f"FV-{i:05d}",
            "aircraft_registration": f"B-{i % A:04d}",
            "position": ("left main gear", "right main gear", "nose gear")[i % 3],
            "flight_cycles_at_install": 0,
        },
    )
    assert r.status_code == 201, r.text
samples = []
for i in range(N):
    a = i % A
    for j, cc in enumerate((0, 1500 + a % 500, 3000 + a % 900)):
        samples.append(
            {
                "valve_id": f"FV-{i:05d}",
                "sample_id": f"FS-{i:05d}-{j}",
                "sampled_at": f"2026-{1 + j * 4:02d}-{1 + a % 27:02d}T00:00:00Z",
                "flight_cycles": cc,
                "contamination_standard": "GJB420B",
                "contamination_class": str(6 + (i + j) % 4),
            }
        )
for s in range(0, len(samples), 10000):
    r = c.post("/oil-samples/batch", json={"samples": samples[s : s + 10000]})
    assert r.status_code == 201, r.text[:300]
print(
    f"seeded {N} valves, {len(samples)} samples in {time.perf_counter() - t:.0f} s",
    flush=True,
)
# as ``valve-life serve`` does at start: the compiled kernels loaded from
# numba's disk cache, so no request loads them
print(f"compiled kernels loaded in {compiled.warm_up():.2f} s", flush=True)


def timed(label, **params):
    t = time.perf_counter()
    r = c.get("/fleet/due", params=params)
    dt = time.perf_counter() - t
    assert r.status_code == 200, r.text[:300]
    print(f"{label}: {dt:.2f} s ({len(r.content) / 1e6:.1f} MB)", flush=True)
    return r


timed("GET /fleet/due cold", basis="p05")
timed("GET /fleet/due memoised", basis="p05")
timed(
    "GET /fleet/due within_flight_cycles=2000 (memoised answers)",
    within_flight_cycles=2000,
)
timed("GET /fleet/due format=csv", format="csv")
timed(
    "GET /fleet/due before=2027-03-31 (fleet Monte Carlo for the probabilities)",
    before="2027-03-31",
)
r = c.post(
    "/valves/FV-00007/oil-samples",
    json={
        "sample_id": "X-1",
        "sampled_at": "2026-12-01T00:00:00Z",
        "flight_cycles": 4500,
        "contamination_standard": "GJB420B",
        "contamination_class": "9",
    },
)
assert r.status_code == 201, r.text
timed("GET /fleet/due after one more sample (one answer anew)", basis="p05")
