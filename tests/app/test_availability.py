"""In process: cross-site writes refused, caches bounded in bytes, one
computation per key, a new sample checked against its neighbours by index, the
clearance curve of a long ledger, concurrent ``db upgrade``."""

from __future__ import annotations

import multiprocessing
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from tests.app.factories import assert_envelope, create_valve, sample, valve

BROWSER_SIMPLE = [
    None,  # fetch(url, {method: "POST", mode: "no-cors", body}) with no type
    "text/plain",
    "text/plain;charset=UTF-8",
    "application/x-www-form-urlencoded",
    "multipart/form-data; boundary=x",
]


@pytest.mark.parametrize("backend", ["sqlite"])
def test_open_mode_refuses_writes_a_browser_sends_cross_site(client: Any) -> None:
    body = b'{"valve_id": "XS-1"}'
    for content_type in BROWSER_SIMPLE:
        headers = {} if content_type is None else {"Content-Type": content_type}
        r = client.post("/valves", content=body, headers=headers)
        assert_envelope(r, 415, "UnsupportedMediaType")
        batch = b'{"samples": []}'
        r = client.post("/oil-samples/batch", content=batch, headers=headers)
        assert_envelope(r, 415, "UnsupportedMediaType")
    assert client.get("/valves/XS-1").status_code == 404
    r = client.post("/valves", json=valve("XS-1"))
    assert r.status_code == 201, r.text
    # The calculators are reads (no key): they are not refused for their type.
    r = client.post(
        "/service-life",
        json={"valve_type": "nfpsv-paper", "contamination_class": "6"},
    )
    assert r.status_code != 415


@pytest.mark.parametrize("backend", ["sqlite"])
def test_the_key_is_checked_before_the_body_is_read(make_client: Any) -> None:
    client = make_client(api_keys=("k-1",))

    def never_sent() -> Any:
        raise AssertionError("the server read the body of a keyless write")
        yield b""  # pragma: no cover

    r = client.post(
        "/oil-samples/batch",
        content=never_sent(),
        headers={"Content-Type": "application/json"},
    )
    assert_envelope(r, 401, "Unauthorized")
    assert r.headers["www-authenticate"] == "Bearer"


def test_answer_cache_is_bounded_in_bytes() -> None:
    from app.records.state import LRU, approximate_bytes

    cache = LRU(10_000, max_bytes=1_000_000)
    for i in range(1000):
        cache.put(("k", i), b"x" * 10_000)
    assert cache.bytes <= 1_000_000
    assert cache.get(("k", 999)) is not None
    assert cache.get(("k", 0)) is None
    assert len(cache._data) == cache.bytes // approximate_bytes(b"x" * 10_000)
    cache.put("huge", b"x" * 600_000)  # over a quarter of the budget: not kept
    assert cache.get("huge") is None
    answer = {"ledger": [{"a": float(i), "b": float(i)} for i in range(1000)]}
    assert approximate_bytes(answer) > 1000 * 2 * 24
    # a series of floats (a simulated response) counts each float, as item by item
    series = [i / 7 for i in range(401)]
    each = sys.getsizeof(series) + sum(sys.getsizeof(v) for v in series)
    assert approximate_bytes(series) == each


def test_single_flight_runs_one_computation_per_key() -> None:
    from app.records.state import SingleFlight

    flights = SingleFlight()
    calls = []
    results = []

    def compute() -> int:
        calls.append(1)
        time.sleep(0.2)
        return 42

    threads = [
        threading.Thread(target=lambda: results.append(flights.run("k", compute)))
        for _ in range(8)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [42] * 8
    assert len(calls) == 1
    assert flights.run("k", lambda: 7) == 7  # finished: the next call computes


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_new_sample_checked_against_its_neighbours(client: Any) -> None:
    create_valve(client, "NB-1")
    history = [sample(f"H{i}", 100 * i, 6, day=1 + 10 * i) for i in range(30)]
    r = client.post(
        "/oil-samples/batch",
        json={"samples": [s | {"valve_id": "NB-1"} for s in history]},
    )
    assert r.status_code == 201, r.text
    # Between H10 (day 101) and H11 (day 111): days 101 to 111 fit.
    ok = client.post("/valves/NB-1/oil-samples", json=sample("IN", 1050, 6, day=105))
    assert ok.status_code == 201, ok.text
    early = client.post(
        "/valves/NB-1/oil-samples", json=sample("EARLY", 1060, 6, day=100)
    )
    env = assert_envelope(early, 409, "SampleConflict")
    assert "'IN'" in env["detail"]  # the latest-dated sample at fewer cycles
    late = client.post(
        "/valves/NB-1/oil-samples", json=sample("LATE", 1070, 6, day=112)
    )
    env = assert_envelope(late, 409, "SampleConflict")
    assert "'H11'" in env["detail"]  # the earliest-dated sample at more cycles
    level = client.post("/valves/NB-1/oil-samples", json=sample("LVL", 1100, 8))
    env = assert_envelope(level, 409, "SampleConflict")
    assert "'H11'" in env["detail"]
    assert "different contamination levels" in env["detail"]
    count = client.get("/valves/NB-1/oil-samples").json()["count"]
    assert count == 31


def test_clearance_curve_of_a_long_ledger_is_exact_at_every_entry() -> None:
    import numpy as np

    from app.pages.curves import MAX_CURVE_INTERVALS, clearance_curve

    n = MAX_CURVE_INTERVALS + 100
    ledger = [
        {
            "from_flight_cycles": 10.0 * i,
            "to_flight_cycles": 10.0 * (i + 1),
            "level_start": 6.0,
            "level_end": 7.0,
            "erosion_um": 0.001 * (i % 7),
        }
        for i in range(n)
    ]
    xs, ys = clearance_curve(50.0, ledger)
    assert xs == [10.0 * i for i in range(n + 1)]
    expected = 50.0 + np.concatenate(
        ([0.0], np.cumsum([0.001 * (i % 7) for i in range(n)]))
    )
    np.testing.assert_allclose(ys, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_concurrent_db_upgrades_are_safe(
    backend: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    import os

    from app.core import migrations

    if backend == "sqlite":
        url = f"sqlite:///{tmp_path / 'fresh.db'}"
    else:
        server = request.getfixturevalue("postgres_server")
        name = f"up_{os.getpid()}_{int(time.time() * 1000) % 10_000_000}"
        server.admin(f"CREATE DATABASE {name}")
        url = server.url(name)
    # Forked from this process (no start-up imports): three at once.
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=migrations.upgrade, args=(url,)) for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    status = migrations.schema_status(url)
    assert status.relation == "current"
    if backend == "postgresql":
        server.admin(f"DROP DATABASE {name} WITH (FORCE)")


@pytest.mark.parametrize("backend", ["sqlite"])
def test_health_answers_while_every_pooled_connection_is_held(db_url: str) -> None:
    from sqlalchemy.exc import TimeoutError as PoolTimeout

    from app.core.db import Database, make_engine
    from app.records import health

    db = Database(make_engine(db_url, pool_size=1))
    db.engine.pool._timeout = 0.2  # type: ignore[attr-defined]
    held = [db.engine.connect() for _ in range(2)]  # pool_size + max_overflow
    try:
        with pytest.raises(PoolTimeout):
            db.engine.connect()  # a pooled read would wait here
        assert health.problem(db) is None  # the probe's own connection
        assert health.problem(db) is None  # and again, reused
    finally:
        for c in held:
            c.close()
        db.dispose()
