"""Crash safety: SIGKILL the server at random (seeded) moments during batch posts.

Ten times: start ``valve-life serve`` on one SQLite file, re-send the batches
whose fate the last crash left unknown, post new batches (50 or 1000 samples)
back to back, and kill the whole process group at a random moment. After every
kill, with the server dead, the file is opened directly: ``PRAGMA
integrity_check`` is ``ok``, every batch is stored completely or not at all, and
every acknowledged batch is complete. Re-sending completes each batch exactly
once: at the end every batch has all of its rows, and the ``created`` counts of
all posts add up to the rows.
"""

from __future__ import annotations

import random
import sqlite3
import threading
import time
from typing import Any

import httpx
import pytest

from tests.reliability.clients import sample
from tests.reliability.conftest import AUTH, sqlite_path

KILLS = 10
SIZES = (50, 50, 50, 1000)
VALVES = [f"K-{i}" for i in range(5)]

pytestmark = pytest.mark.timeout(240)


class Poster:
    """Posts new batches back to back until the server dies."""

    def __init__(self, base: str, rng: random.Random, first_ordinal: int) -> None:
        self.base = base
        self.rng = rng
        self.ordinal = first_ordinal
        self.batches: dict[str, list[dict[str, Any]]] = {}
        self.acked: set[str] = set()
        self.unknown: set[str] = set()
        self.created = 0
        self.errors: list[str] = []

    def new_batch(self) -> tuple[str, list[dict[str, Any]]]:
        bid = f"B{len(self.batches)}"
        # Mostly 50 samples; some of 1000, whose longer transaction a kill is
        # likelier to land in.
        size = self.rng.choice(SIZES)
        items = [
            sample(
                self.rng.choice(VALVES),
                f"{bid}-S{i}",
                self.ordinal + i,
                self.rng.randint(3, 9),
            )
            for i in range(size)
        ]
        self.ordinal += size
        self.batches[bid] = items
        return bid, items

    def run(self, stop: threading.Event) -> None:
        with httpx.Client(base_url=self.base, headers=AUTH, timeout=30) as http:
            while not stop.is_set():
                bid, items = self.new_batch()
                try:
                    r = http.post("/oil-samples/batch", json={"samples": items})
                except httpx.TransportError:
                    self.unknown.add(bid)  # in flight when the server died
                    return
                if r.status_code != 201:
                    self.errors.append(f"{bid}: {r.status_code} {r.text[:300]}")
                    return
                self.created += r.json()["created"]
                self.acked.add(bid)


def _stored(path: str) -> tuple[str, set[str]]:
    conn = sqlite3.connect(path)
    try:
        check = ";".join(r[0] for r in conn.execute("PRAGMA integrity_check"))
        ids = {r[0] for r in conn.execute("SELECT sample_id FROM oil_samples")}
    finally:
        conn.close()
    return check, ids


def _rows_of(batch: list[dict[str, Any]], ids: set[str]) -> int:
    return sum(1 for s in batch if s["sample_id"] in ids)


@pytest.mark.slow
def test_kill_9_during_batch_posts(fresh_db: Any, live_server: Any, figures: Any):
    url = fresh_db("sqlite")
    path = sqlite_path(url)
    rng = random.Random(20261213)
    server = live_server(url)
    with httpx.Client(base_url=server.url, headers=AUTH, timeout=30) as http:
        for v in VALVES:
            r = http.post("/valves", json={"valve_id": v})
            assert r.status_code == 201, r.text
    poster = Poster(server.url, rng, 0)
    resent = committed_unacked = committed_rows = 0
    started = time.monotonic()
    for round_ in range(KILLS + 1):
        if round_:
            server.start()
            poster.base = server.url
        # Re-send what the last crash left unknown: stored exactly once.
        with httpx.Client(base_url=server.url, headers=AUTH, timeout=30) as http:
            for bid in sorted(poster.unknown):
                body = {"samples": poster.batches[bid]}
                r = http.post("/oil-samples/batch", json=body)
                assert r.status_code == 201, r.text
                body = r.json()
                size = len(poster.batches[bid])
                assert body["created"] + body["unchanged"] == size
                assert body["created"] in (0, size), body  # all or nothing
                poster.created += body["created"]
                poster.acked.add(bid)
                resent += 1
        poster.unknown.clear()
        if round_ == KILLS:
            break
        stop = threading.Event()
        thread = threading.Thread(target=poster.run, args=(stop,))
        thread.start()
        time.sleep(rng.uniform(0.05, 0.9))
        server.kill()
        stop.set()
        thread.join(timeout=60)
        assert poster.errors == []

        check, ids = _stored(path)
        assert check == "ok", f"integrity check after kill {round_ + 1}: {check}"
        for bid, batch in poster.batches.items():
            n = _rows_of(batch, ids)
            size = len(batch)
            assert n in (0, size), f"batch {bid} half stored: {n} of {size} rows"
            if bid in poster.acked:
                assert n == size, f"acknowledged batch {bid} lost rows: {n}"
        for bid in poster.unknown:
            batch = poster.batches[bid]
            if _rows_of(batch, ids) == len(batch):
                committed_unacked += 1
                committed_rows += len(batch)
    server.stop()
    # The kills cut batch posts in flight (not only idle moments between them).
    assert resent >= KILLS // 2, resent

    check, ids = _stored(path)
    assert check == "ok"
    assert len(ids) == sum(len(b) for b in poster.batches.values())
    for bid, batch in poster.batches.items():
        assert _rows_of(batch, ids) == len(batch), bid
    # Rows = what acknowledged posts created + what died unacknowledged after
    # committing (their re-send said "unchanged"): each batch created once.
    assert poster.created + committed_rows == len(ids)
    figures(
        f"crash safety [sqlite]: {KILLS} kill -9 survived, {len(poster.batches)} "
        f"batches of 50 or 1000 posted, {len(poster.acked) - resent} acknowledged "
        f"before a kill, {resent} re-sent after a restart "
        f"({committed_unacked} had committed unacknowledged), "
        f"{len(ids)} rows, integrity ok, {time.monotonic() - started:.1f} s"
    )
