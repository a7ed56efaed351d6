"""Concurrent writers: a 2-worker server, 4 client processes, overlapping valves.

220 batches of 50 samples from 4 processes at once (plus re-sends of their own
earlier batches and of batches another client may be posting at that moment), on
SQLite and on PostgreSQL. Every post must succeed (no "database is locked"), and
what is stored must be exactly what was acknowledged: no sample lost, none stored
twice, the sum of ``created`` equal to the row count. Meanwhile threads move one
valve's counter up and down and a reader checks it never goes backwards. Then
16 writers at once on the same ids (``races.py``).
"""

from __future__ import annotations

import itertools
import multiprocessing
import random
import threading
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import httpx
import pytest
from sqlalchemy import create_engine, text

from tests.reliability.clients import plan_batches, run_client
from tests.reliability.conftest import AUTH
from tests.reliability.races import check_simultaneous_writers

CLIENTS = 4
BATCHES = 55  # per client: 220 batches in all
SIZE = 50
VALVES = [f"CW-{i}" for i in range(8)]

pytestmark = pytest.mark.timeout(240)


def _stress_counter(base: str, stop: threading.Event, out: dict[str, Any]) -> None:
    """Writers PATCH random counters; a reader polls. Record what happened."""
    rng = random.Random(11)
    seen: list[int] = []
    accepted: list[int] = []
    bad: list[str] = []

    def writer(seed: int) -> None:
        r = random.Random(seed)
        with httpx.Client(base_url=base, headers=AUTH, timeout=60) as http:
            while not stop.is_set():
                value = r.randint(0, 100_000)
                resp = http.patch("/valves/COUNTER", json={"flight_cycles": value})
                if resp.status_code == 200:
                    accepted.append(value)
                elif resp.status_code != 409:
                    bad.append(f"{resp.status_code}: {resp.text[:300]}")
                stop.wait(0.02)

    def reader() -> None:
        with httpx.Client(base_url=base, timeout=60) as http:
            while not stop.is_set():
                resp = http.get("/valves/COUNTER")
                if resp.status_code != 200:
                    bad.append(f"read {resp.status_code}: {resp.text[:300]}")
                    continue
                seen.append(resp.json()["flight_cycles"])
                stop.wait(0.01)

    threads = [threading.Thread(target=writer, args=(rng.random(),)) for _ in range(2)]
    threads.append(threading.Thread(target=reader))
    for t in threads:
        t.start()
    out["threads"] = threads
    out["seen"] = seen
    out["accepted"] = accepted
    out["bad"] = bad


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_concurrent_batches_lose_and_duplicate_nothing(
    backend: str, fresh_db: Any, live_server: Any, figures: Any
) -> None:
    url = fresh_db(backend)
    # A correctness test, not an overload one: on a loaded 2-core machine four
    # clients may wait longer than the default 5 s for the SQLite write lock or a
    # writer slot (then the answer is a 503, correctly); give them the time.
    server = live_server(
        url,
        workers=2,
        env={
            "VALVE_LIFE_SQLITE_BUSY_TIMEOUT_MS": "30000",
            "VALVE_LIFE_WRITE_WAIT_S": "60",
        },
    )
    base = server.url
    with httpx.Client(base_url=base, headers=AUTH, timeout=60) as http:
        for v in [*VALVES, "COUNTER"]:
            r = http.post("/valves", json={"valve_id": v, "valve_type": "nfpsv-paper"})
            assert r.status_code == 201, r.text

    plan = plan_batches(2026, CLIENTS, BATCHES, SIZE, VALVES)
    planned_valve = {s["sample_id"]: s["valve_id"] for c in plan for b in c for s in b}
    stop = threading.Event()
    counter: dict[str, Any] = {}
    _stress_counter(base, stop, counter)
    started = time.monotonic()
    try:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(CLIENTS, mp_context=ctx) as pool:
            futures = [
                pool.submit(run_client, base, AUTH, c, plan, 8) for c in range(CLIENTS)
            ]
            results = [f.result(timeout=200) for f in futures]
    finally:
        stop.set()
        for t in counter["threads"]:
            t.join(timeout=60)

    elapsed = time.monotonic() - started
    failures = [f for r in results for f in r["failures"]]
    assert failures == [], failures[:10]
    posts = sum(r["posts"] for r in results)
    assert posts >= CLIENTS * BATCHES
    acked = {sid for r in results for sid in r["acked"]}
    assert len(acked) == CLIENTS * BATCHES * SIZE
    created = sum(r["created"] for r in results)

    # What the API lists: every acknowledged sample once, on its own valve.
    stored: list[str] = []
    with httpx.Client(base_url=base, timeout=60) as http:
        for v in VALVES:
            r = http.get(f"/valves/{v}/oil-samples", params={"limit": 50_000})
            assert r.status_code == 200, r.text
            body = r.json()
            assert body["count"] == len(body["data"])
            for s in body["data"]:
                assert planned_valve[s["sample_id"]] == v
                stored.append(s["sample_id"])
    dupes = [sid for sid, n in Counter(stored).items() if n > 1]
    assert dupes == []
    assert set(stored) == acked
    assert created == len(stored), "sum of 'created' differs from the rows stored"

    # What the database holds, read directly.
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            rows, distinct = conn.execute(
                text("SELECT count(*), count(DISTINCT sample_id) FROM oil_samples")
            ).one()
    finally:
        engine.dispose()
    assert rows == distinct == len(acked)

    # The counter under concurrent PATCHes never went backwards.
    assert counter["bad"] == []
    seen = counter["seen"]
    assert seen, "the reader saw nothing"
    assert all(a <= b for a, b in itertools.pairwise(seen)), seen
    if counter["accepted"]:
        final = httpx.get(f"{base}/valves/COUNTER").json()["flight_cycles"]
        assert final == max(counter["accepted"])

    # Then many writers at the same instant on the same ids (races.py).
    check_simultaneous_writers(base)

    log = server.log_text()
    assert "database is locked" not in log
    assert "Traceback" not in log
    figures(
        f"concurrent writers [{backend}]: {posts} batch posts "
        f"({CLIENTS * BATCHES} distinct, "
        f"{sum(r['resends'] for r in results)} re-sends), {len(acked)} samples "
        f"acknowledged = {rows} rows; counter: {len(counter['accepted'])} PATCHes "
        f"accepted, {len(seen)} reads monotone; posting took {elapsed:.1f} s"
    )
