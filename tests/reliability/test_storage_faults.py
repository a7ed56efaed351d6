"""Failing storage under a live ``valve-life serve``: every fault is a 503 with
``Retry-After`` (never a 500), logged in one line, and the service recovers by
itself when the fault clears.

A full disk is a small ext4 loop mount; a read-only database is its files made
immutable there (``chattr +i``: root ignores file modes, and on ext4 an immutable
file refuses writes through descriptors already open too, as a disk remounted
read-only does).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.app.factories import sample, valve
from tests.reliability.conftest import AUTH, VALVE_LIFE, sqlite_path

# The background preset warm-up only costs start-up CPU here.
NO_WARM_UP = {"VALVE_LIFE_WARM_UP": "false"}


def _assert_503(r: httpx.Response) -> None:
    assert r.status_code == 503, r.text
    assert r.headers["retry-after"].isdigit()
    assert r.json()["error"] in (
        "StorageUnavailable",
        "ServiceUnavailable",
        "DatabaseUnavailable",
    )


class Writer(threading.Thread):
    """Posts one sample after another to its own valve; records every answer as
    (time sent, time answered, status)."""

    def __init__(self, base: str, name: str) -> None:
        super().__init__(daemon=True)
        self.base = base
        self.valve = name
        self.stop = threading.Event()
        self.log: list[tuple[float, float, int]] = []

    def run(self) -> None:
        with httpx.Client(base_url=self.base, headers=AUTH, timeout=30) as http:
            i = 0
            while not self.stop.is_set():
                i += 1
                sent = time.monotonic()
                r = http.post(
                    f"/valves/{self.valve}/oil-samples",
                    json=sample(f"{self.valve}-{i}", 10 * i),
                )
                self.log.append((sent, time.monotonic(), r.status_code))


def test_database_file_deleted_under_load(
    live_server: Callable[..., Any], fresh_db: Callable[[str], str]
) -> None:
    url = fresh_db("sqlite")
    server = live_server(url, env=NO_WARM_UP)
    writers = [Writer(server.url, f"DEL-{i}") for i in range(4)]
    for w in writers:
        assert httpx.post(server.url + "/valves", json=valve(w.valve), headers=AUTH)
        w.start()
    end = time.monotonic() + 30
    while sum(s == 201 for w in writers for *_, s in w.log) < 20:
        assert time.monotonic() < end, "the writers made no progress"
        time.sleep(0.05)
    path = sqlite_path(url)
    os.unlink(path)
    deleted = time.monotonic()
    time.sleep(1.5)
    health = httpx.get(server.url + "/health", timeout=10)
    for w in writers:
        w.stop.set()
    for w in writers:
        w.join(timeout=30)
    log = [entry for w in writers for entry in w.log]
    before = [s for sent, done, s in log if done < deleted]
    after = [s for sent, done, s in log if sent > deleted]
    assert before.count(201) > 10, before
    assert after, "no writes were tried after the delete"
    assert set(after) == {503}, after  # nothing acknowledged after the delete
    assert 500 not in {s for _, _, s in log}
    assert health.status_code == 503
    assert "deleted" in health.json()["detail"]
    gone = [
        line for line in server.log_text().splitlines() if "DATABASE FILE GONE" in line
    ]
    assert len(gone) == 1, gone
    assert "Traceback" not in server.log_text()
    server.stop()
    # A restart says so in one line instead of starting on an empty file.
    env = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
    env.update(VALVE_LIFE_DATABASE_URL=url, VALVE_LIFE_API_KEYS="k")
    r = subprocess.run(
        [VALVE_LIFE, "serve", "--port", "1"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "no database file at" in r.stderr
    assert not os.path.exists(path)


@contextlib.contextmanager
def _small_disk(where: Path, megabytes: int) -> Iterator[Path]:
    """A small ext4 file system on a loop device (ext4 enforces ``chattr +i`` on
    descriptors already open; tmpfs only at open)."""
    image = where.with_suffix(".img")
    with image.open("wb") as f:
        f.truncate(megabytes * 1024 * 1024)
    where.mkdir()
    made = subprocess.run(
        ["mkfs.ext4", "-q", "-m", "0", str(image)], capture_output=True, text=True
    )
    done = made.returncode == 0 and (
        subprocess.run(
            ["mount", "-o", "loop", str(image), str(where)],
            capture_output=True,
            text=True,
        ).returncode
        == 0
    )
    if not done:
        pytest.fail("this test needs mkfs.ext4 and a loop mount (root)")
    try:
        yield where
    finally:
        # Lazy: a server still holding files (a failed test) cannot pin it.
        subprocess.run(["umount", "-l", str(where)], check=False)
        image.unlink()


def _immutable(path: Path, on: bool) -> None:
    """Make the database and its write-ahead log read-only for everyone, root and
    the descriptors already open included (``chattr +i``), or writable again.
    (Not the ``-shm`` index: SQLite maps it into memory, and a write to a mapped
    immutable page is a SIGBUS, which no read-only disk causes.)"""
    for p in (path, Path(f"{path}-wal")):
        if p.exists():
            subprocess.run(["chattr", "+i" if on else "-i", str(p)], check=True)


def test_read_only_and_full_disk_are_503_and_recover_without_restart(
    live_server: Callable[..., Any],
    fresh_db: Callable[[str], str],
    tmp_path: Path,
) -> None:
    with _small_disk(tmp_path / "mnt", 16) as mnt:
        path = mnt / "v.db"
        shutil.copyfile(sqlite_path(fresh_db("sqlite")), path)
        server = live_server(
            f"sqlite:///{path}",
            env={**NO_WARM_UP, "VALVE_LIFE_MIN_FREE_DISK_BYTES": "1048576"},
        )
        http = httpx.Client(base_url=server.url, headers=AUTH, timeout=30)
        assert http.post("/valves", json=valve("RO-1")).status_code == 201
        n = 0

        def post() -> httpx.Response:
            nonlocal n
            n += 1
            return http.post("/valves/RO-1/oil-samples", json=sample(f"S{n}", 10 * n))

        assert post().status_code == 201
        _immutable(path, True)
        try:
            for _ in range(3):
                _assert_503(post())
            _assert_503(http.get("/health"))
            assert http.get("/valves/RO-1").status_code == 200  # reads still answer
        finally:
            _immutable(path, False)
        assert post().status_code == 201, "no recovery after the fault cleared"
        assert http.get("/health").status_code == 200
        # Full: a filler takes every free byte.
        filler = mnt / "filler"
        with filler.open("wb") as f, contextlib.suppress(OSError):
            while True:
                f.write(b"\0" * 65536)
                f.flush()
        big = [sample(f"F{i}", 100_000 + i) | {"valve_id": "RO-1"} for i in range(300)]
        _assert_503(http.post("/oil-samples/batch", json={"samples": big}))
        _assert_503(http.get("/health"))
        filler.unlink()
        r = http.post("/oil-samples/batch", json={"samples": big})
        assert r.status_code == 201, r.text
        assert http.get("/health").status_code == 200
        count = http.get("/valves/RO-1/oil-samples").json()["count"]
        assert count == 302  # S1, the sample after the remount, and the batch
        log = server.log_text()
        assert "Traceback" not in log
        assert "storage fault" in log
        assert " 500" not in log
        http.close()
        server.stop()


def test_held_write_lock_gives_503_to_writers_while_reads_answer(
    live_server: Callable[..., Any], fresh_db: Callable[[str], str]
) -> None:
    url = fresh_db("sqlite")
    server = live_server(
        url,
        env={
            **NO_WARM_UP,
            "VALVE_LIFE_SQLITE_BUSY_TIMEOUT_MS": "1000",
            "VALVE_LIFE_WRITE_WAIT_S": "1",
            "VALVE_LIFE_THREADS": "8",
        },
    )
    http = httpx.Client(base_url=server.url, headers=AUTH, timeout=30)
    assert http.post("/valves", json=valve("LOCK-1")).status_code == 201
    holder = sqlite3.connect(sqlite_path(url), isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    results: list[int] = []
    # One client for the writers, made before the clock starts: each
    # httpx.Client() builds an SSL context (about 50 ms of CPU holding this
    # process's GIL), and 16 of them built during the reads below were most of
    # the 0.3-0.8 s once measured for /health.
    writers = httpx.Client(base_url=server.url, headers=AUTH, timeout=30)

    def write(i: int) -> None:
        r = writers.post("/valves/LOCK-1/oil-samples", json=sample(f"L{i}", 10 + i))
        results.append(r.status_code)
        if r.status_code != 201:
            _assert_503(r)

    try:
        threads = [threading.Thread(target=write, args=(i,)) for i in range(16)]
        for t in threads:
            t.start()
        time.sleep(0.3)
        # While 16 writers wait (more than the threads), reads and /health answer
        # at once: no waiting writer holds the thread they need. (The figure under
        # a 40 s hold is bench/hostile.py's; this bound is loose for a loaded CI
        # machine, and still far below the 1 s a waiting writer takes.)
        latencies = []
        for path in ("/health", "/valves/LOCK-1", "/health", "/valves"):
            t0 = time.monotonic()
            r = http.get(path)
            latencies.append(time.monotonic() - t0)
            assert r.status_code == 200, r.text
        assert max(latencies) < 0.3, latencies  # the busy timeout is 1 s
        for t in threads:
            t.join(timeout=30)
        time.sleep(1.0)  # held longer than the busy timeout
    finally:
        holder.execute("ROLLBACK")
        holder.close()
        writers.close()
    assert results.count(503) == 16, results
    r = http.post("/valves/LOCK-1/oil-samples", json=sample("AFTER", 5000))
    assert r.status_code == 201, r.text
    assert "Traceback" not in server.log_text()
    http.close()


@pytest.mark.parametrize("backend", ["postgresql"])
def test_postgresql_lock_timeout_and_unreachable_server_are_503(
    make_client: Callable[..., Any], db_url: str
) -> None:
    import psycopg
    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app
    from tests.conftest import _free_port

    client = make_client(pg_lock_timeout_ms=300)
    assert client.post("/valves", json=valve("PG-1")).status_code == 201
    dsn = db_url.replace("postgresql+psycopg://", "postgresql://")
    with psycopg.connect(dsn) as holder:
        holder.execute("SELECT 1 FROM valves WHERE valve_id = 'PG-1' FOR UPDATE")
        t0 = time.monotonic()
        r = client.patch("/valves/PG-1", json={"flight_cycles": 100})
        waited = time.monotonic() - t0
        _assert_503(r)
        assert "lock_timeout" in r.json()["detail"]
        assert waited < 5
    assert client.patch("/valves/PG-1", json={"flight_cycles": 100}).status_code == 200
    closed = f"postgresql+psycopg://postgres@127.0.0.1:{_free_port()}/nothing"
    with TestClient(create_app(Settings(database_url=closed))) as down:
        _assert_503(down.get("/valves"))
        _assert_503(down.get("/valves/PG-1"))
        _assert_503(down.post("/valves", json=valve("PG-2")))
        _assert_503(down.get("/health"))
