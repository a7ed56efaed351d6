"""The red team's hostile-client and failing-storage figures, before and after.

Starts ``valve-life serve`` (one worker) on fresh SQLite databases and repeats the
red team's probes, printing one table: the figure the red team measured
("before", from its report) and the figure measured now ("after").

- one connection sending endless request headers (server RSS);
- connections that send nothing (are they closed?);
- 40 keyless unfinished 16 MB uploads and 40 clients that never read a large
  clearance answer (RSS);
- keyless reads of one valve at distinct ``at_flight_cycles`` (RSS);
- the clearance picture at 500, 5,000 and 50,000 samples; eight concurrent
  requests for it, and ``GET /valves/{id}`` meanwhile;
- one sample added to a 50,000-sample valve;
- the database file deleted under write load (writes acknowledged after it);
- an external ``BEGIN IMMEDIATE`` held (writers' status, ``/health`` latency);
- read-only and full disk (on an ext4 loop mount: needs root);
- a database newer than the code (lines printed, exit status).

The production probes (``keyless``, ``lab``, ``wal``): 64 keyless 1-byte bodies while
reads and keyed writes run (their status and p99), 60 keyless 16 MiB bodies and 4
parallel 16 MiB lab files, of ``a,b`` rows and with a valid header and rows past
the row limit (RSS idle, peak and after), a 200k-row lab file, the ``-wal``
deleted under write load then kill -9 (acknowledged writes lost, per run), and the
``--create`` restart on a deleted file.

Usage::

    .venv/bin/python bench/hostile.py [--reads 1000] [--lock-hold 6] [--wal-runs 4]
        [--only keyless,lab,wal]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
VALVE_LIFE = str(Path(sys.executable).with_name("valve-life"))
KEY = "bench-key"
AUTH = {"Authorization": f"Bearer {KEY}"}
MB = 1024 * 1024
ROWS: list[tuple[str, str, str]] = []


def row(what: str, before: str, after: str) -> None:
    ROWS.append((what, before, after))
    print(f"  {what}: {after}", flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sample(sid: str, cycles: int, day: int, level: int = 6) -> dict[str, Any]:
    return {
        "sample_id": sid,
        "sampled_at": _day(day),
        "flight_cycles": cycles,
        "contamination_standard": "GJB420B",
        "contamination_class": str(level),
    }


def _day(day: int) -> str:
    from datetime import UTC, datetime, timedelta

    # In the past (future-dated samples are refused) and after the seeded
    # histories (tests.reliability.clients.seed_history: 2024, a minute apart).
    return (datetime(2025, 1, 1, tzinfo=UTC) + timedelta(hours=day)).isoformat()


class Server:
    def __init__(self, db: Path, env: dict[str, str] | None = None) -> None:
        self.db = db
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        full = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
        full.update(
            VALVE_LIFE_DATABASE_URL=f"sqlite:///{db}",
            VALVE_LIFE_API_KEYS=KEY,
            VALVE_LIFE_WARM_UP="false",
        )
        full.update(env or {})
        self.log = db.with_suffix(".log")
        self.proc = subprocess.Popen(
            [VALVE_LIFE, "serve", "--port", str(self.port)],
            env=full,
            stdout=self.log.open("wb"),
            stderr=subprocess.STDOUT,
        )
        end = time.monotonic() + 90
        while time.monotonic() < end:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + "/health/live").status_code == 200:
                    return
            if self.proc.poll() is not None:
                raise SystemExit(self.log.read_text())
            time.sleep(0.1)
        raise SystemExit("server did not start")

    def rss(self) -> float:
        return float(psutil.Process(self.proc.pid).memory_info().rss) / MB

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def fresh_db(tmp: Path, name: str) -> Path:
    db = tmp / f"{name}.db"
    env = {**os.environ, "VALVE_LIFE_DATABASE_URL": f"sqlite:///{db}"}
    subprocess.run(
        [VALVE_LIFE, "db", "upgrade"], env=env, check=True, capture_output=True
    )
    return db


def seeded(tmp: Path, name: str, n: int) -> Path:
    from tests.reliability.clients import seed_history

    db = fresh_db(tmp, name)
    seed_history(f"sqlite:///{db}", "BIG", n)
    return db


def read_all(s: socket.socket) -> bytes:
    out = b""
    while True:
        try:
            chunk = s.recv(65536)
        except OSError:
            return out
        if not chunk:
            return out
        out += chunk


def probe_clients(tmp: Path, reads: int) -> None:
    server = Server(seeded(tmp, "clients", 50_000))
    try:
        idle = server.rss()
        s = socket.create_connection(("127.0.0.1", server.port))
        s.sendall(b"GET /valves HTTP/1.1\r\nHost: x\r\n")
        sent = 0
        t0 = time.monotonic()
        with contextlib.suppress(OSError):
            while sent < 3000 * MB and time.monotonic() - t0 < 8:
                s.sendall(b"X-Pad: " + b"a" * 8000 + b"\r\n")
                sent += 8009
        s.settimeout(5)
        status = read_all(s)[:12].decode(errors="replace")
        s.close()
        row(
            "endless headers, one connection",
            "150 MB -> 3.0 GB in 8 s, 2.6 GB kept",
            f"{status.strip()} after {sent / 1024:.0f} KiB; RSS {idle:.0f} -> "
            f"{server.rss():.0f} MB",
        )
        idle_conns = [
            socket.create_connection(("127.0.0.1", server.port)) for _ in range(20)
        ]
        time.sleep(11)  # header timeout 10 s
        closed = 0
        for c in idle_conns:
            c.settimeout(1)
            with contextlib.suppress(OSError):
                if c.recv(1) == b"":
                    closed += 1
            c.close()
        row(
            "20 connections that send nothing",
            "open forever (descriptor limit, resets)",
            f"{closed}/20 closed after the 10 s header timeout",
        )
        r = httpx.get(server.url + "/valves/BIG/clearance", timeout=300)
        size = len(r.content) / MB
        idle = server.rss()
        uploads = []
        for _ in range(40):
            u = socket.create_connection(("127.0.0.1", server.port))
            u.sendall(
                b"POST /oil-samples/batch HTTP/1.1\r\nHost: x\r\nContent-Type: "
                b"application/json\r\nContent-Length: 16777216\r\n\r\n" + b" " * 65536
            )
            uploads.append(u)
        time.sleep(2)
        after_up = server.rss()
        codes = {read_all(u)[:12] for u in uploads}
        row(
            "40 keyless unfinished 16 MB uploads",
            "RSS 420 -> 1,080 MB",
            f"answers {sorted(c.decode() for c in codes)}; RSS {idle:.0f} -> "
            f"{after_up:.0f} MB",
        )
        readers = []
        for _ in range(40):
            c = socket.socket()
            c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            c.connect(("127.0.0.1", server.port))
            c.sendall(b"GET /valves/BIG/clearance HTTP/1.1\r\nHost: x\r\n\r\n")
            readers.append(c)
        time.sleep(3)
        row(
            f"40 clients not reading a {size:.1f} MB clearance answer",
            "+460 MB",
            f"RSS {idle:.0f} -> {server.rss():.0f} MB",
        )
        for c in readers + uploads:
            c.close()
        small = "SMALL"
        httpx.post(server.url + "/valves", json={"valve_id": small}, headers=AUTH)
        batch = [sample(f"SM-{i}", 250 * i, i) | {"valve_id": small} for i in range(20)]
        httpx.post(
            server.url + "/oil-samples/batch", json={"samples": batch}, headers=AUTH
        )
        before = server.rss()
        with httpx.Client(base_url=server.url, timeout=60) as http:
            for i in range(reads):
                http.get(f"/valves/{small}/remaining-life?at_flight_cycles={5000 + i}")
        row(
            f"{reads} keyless reads at distinct at_flight_cycles",
            "4,201 reads: RSS 246 -> 898 MB, kept",
            f"RSS {before:.0f} -> {server.rss():.0f} MB (cache bounded at 64 MiB)",
        )
    finally:
        server.stop()


def probe_plots(tmp: Path) -> None:
    for n, before in ((500, "0.18 s"), (5_000, "1.9 s"), (50_000, "97 s")):
        server = Server(seeded(tmp, f"plot{n}", n))
        try:
            # Once per process: the type's threshold and erosion rate (the
            # warm-up's work, off here) and matplotlib's import. Then a new
            # revision (one sample more) and its picture, timed.
            httpx.get(server.url + "/valves/BIG/plots/clearance", timeout=600)
            r = httpx.post(
                server.url + "/valves/BIG/oil-samples",
                json=sample("ONE-R", 2 * n + 1, -1),
                headers=AUTH,
            )
            assert r.status_code == 201, r.text
            t0 = time.perf_counter()
            r = httpx.get(server.url + "/valves/BIG/plots/clearance", timeout=600)
            took = time.perf_counter() - t0
            assert r.status_code == 200, r.text
            row(
                f"clearance picture, {n} samples (new revision)",
                before,
                f"{took:.2f} s",
            )
            if n != 50_000:
                continue
            # A new revision, then 8 concurrent requests for its picture.
            r = httpx.post(
                server.url + "/valves/BIG/oil-samples",
                json=sample("ONE-0", 100_002, 1),
                headers=AUTH,
            )
            assert r.status_code == 201, r.text
            times: list[float] = []

            def get(url: str = server.url, out: list[float] = times) -> None:
                t = time.perf_counter()
                httpx.get(url + "/valves/BIG/plots/clearance", timeout=600)
                out.append(time.perf_counter() - t)

            threads = [threading.Thread(target=get) for _ in range(8)]
            for t in threads:
                t.start()
            time.sleep(0.2)
            t = time.perf_counter()
            httpx.get(server.url + "/valves/BIG", timeout=60)
            valve_wait = time.perf_counter() - t
            for t in threads:
                t.join()
            row(
                "8 concurrent requests for one new picture",
                "8 renders of 14 s; GET valve stalled 13 s",
                f"all answered in {max(times):.2f} s (one render); GET valve "
                f"{valve_wait * 1e3:.0f} ms meanwhile",
            )
            posts = []
            with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
                for i in range(1, 21):
                    t = time.perf_counter()
                    r = http.post(
                        "/valves/BIG/oil-samples",
                        json=sample(f"ONE-{i}", 100_002 + i, 10 + i),
                    )
                    posts.append(time.perf_counter() - t)
                    assert r.status_code == 201, r.text
            row(
                "one sample added to a 50,000-sample valve",
                "0.3-0.5 s under the write lock",
                f"median {statistics.median(posts) * 1e3:.0f} ms over 20 posts",
            )
        finally:
            server.stop()


def probe_delete(tmp: Path) -> None:
    db = fresh_db(tmp, "delete")
    server = Server(db)
    log: list[tuple[float, int]] = []
    stop = threading.Event()

    def writer(k: int) -> None:
        with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
            http.post("/valves", json={"valve_id": f"D{k}"})
            i = 0
            while not stop.is_set():
                i += 1
                t = time.monotonic()
                r = http.post(
                    f"/valves/D{k}/oil-samples", json=sample(f"D{k}-{i}", i, i)
                )
                log.append((t, r.status_code))

    try:
        threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        time.sleep(3)
        os.unlink(db)
        gone = time.monotonic()
        time.sleep(3)
        health = httpx.get(server.url + "/health").status_code
        stop.set()
        for t in threads:
            t.join()
        acked = sum(1 for t, s in log if t > gone and s in (200, 201))
        refused = sum(1 for t, s in log if t > gone and s == 503)
        errors = sum(1 for _, s in log if s >= 500 and s != 503)
        row(
            "database file deleted under write load",
            "writes acknowledged 31 s; /health 200; restart migrated an empty file: "
            "856/856 batches lost",
            f"{acked} acknowledged after it, {refused} refused (503), {errors} 500s; "
            f"/health {health}",
        )
    finally:
        server.stop()
    env = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
    env.update(VALVE_LIFE_DATABASE_URL=f"sqlite:///{db}", VALVE_LIFE_API_KEYS=KEY)
    r = subprocess.run(
        [VALVE_LIFE, "serve", "--port", "1"], env=env, capture_output=True, text=True
    )
    row(
        "restart on the vanished file",
        "started on a new empty file",
        f"exit {r.returncode}, {len(r.stderr.strip().splitlines())} line; file "
        f"{'created' if db.exists() else 'not created'}",
    )


def probe_lock(tmp: Path, hold: float) -> None:
    db = fresh_db(tmp, "lock")
    server = Server(db)
    try:
        httpx.post(server.url + "/valves", json={"valve_id": "L"}, headers=AUTH)
        holder = sqlite3.connect(db, isolation_level=None)
        holder.execute("BEGIN IMMEDIATE")
        statuses: list[int] = []
        # One client for all writers, made before the clock starts (each new
        # httpx client builds an SSL context: 50 ms of CPU under this process's
        # GIL, which the reads timed below would wait for).
        writers = httpx.Client(base_url=server.url, headers=AUTH, timeout=120)

        def write(i: int) -> None:
            r = writers.post("/valves/L/oil-samples", json=sample(f"L{i}", i, i))
            statuses.append(r.status_code)

        threads = [threading.Thread(target=write, args=(i,)) for i in range(32)]
        for t in threads:
            t.start()
        time.sleep(0.5)
        lat: dict[str, list[float]] = {"/health": [], "/valves/L": []}
        end = time.monotonic() + max(1.0, hold - 1.0)
        with httpx.Client(base_url=server.url, timeout=60) as http:
            while time.monotonic() < end:  # through the whole hold
                for path, times in lat.items():
                    t = time.perf_counter()
                    r = http.get(path)
                    times.append(time.perf_counter() - t)
                    assert r.status_code == 200, r.text
                time.sleep(0.05)
        time.sleep(max(0.0, end + 1.0 - time.monotonic()))
        holder.execute("ROLLBACK")
        holder.close()
        for t in threads:
            t.join()
        writers.close()
        codes = {s: statuses.count(s) for s in sorted(set(statuses))}
        figures = "; ".join(
            f"{path} median {statistics.median(v) * 1e3:.0f} ms, max "
            f"{max(v) * 1e3:.0f} ms ({len(v)} reads)"
            for path, v in lat.items()
        )
        row(
            f"external BEGIN IMMEDIATE held {hold:g} s, 32 writers",
            "500 after the busy timeout; /health stalled 26-35 s",
            f"writers {codes}; {figures}; load {os.getloadavg()[0]:.1f}",
        )
    finally:
        server.stop()


@contextlib.contextmanager
def loop_disk(where: Path, megabytes: int) -> Iterator[Path | None]:
    image = where.with_suffix(".img")
    with image.open("wb") as f:
        f.truncate(megabytes * MB)
    where.mkdir()
    ok = (
        subprocess.run(
            ["mkfs.ext4", "-q", "-m", "0", str(image)], capture_output=True
        ).returncode
        == 0
        and subprocess.run(
            ["mount", "-o", "loop", str(image), str(where)], capture_output=True
        ).returncode
        == 0
    )
    try:
        yield where if ok else None
    finally:
        if ok:
            subprocess.run(["umount", "-l", str(where)], check=False)
        image.unlink()


def probe_disk(tmp: Path) -> None:
    with loop_disk(tmp / "mnt", 16) as mnt:
        if mnt is None:
            row("read-only and full disk", "500s; tracebacks", "not run (needs root)")
            return
        db = mnt / "v.db"
        shutil.copyfile(fresh_db(tmp, "disk"), db)
        server = Server(db, {"VALVE_LIFE_MIN_FREE_DISK_BYTES": str(MB)})
        http = httpx.Client(base_url=server.url, headers=AUTH, timeout=60)
        try:
            http.post("/valves", json={"valve_id": "R"})
            n = [0]

            def post() -> int:
                n[0] += 1
                r = http.post(
                    "/valves/R/oil-samples", json=sample(f"R{n[0]}", n[0], n[0])
                )
                return r.status_code

            post()
            files = [str(db), f"{db}-wal"]
            subprocess.run(["chattr", "+i", *files], check=True)
            during = [post() for _ in range(10)]
            subprocess.run(["chattr", "-i", *files], check=True)
            after = [post() for _ in range(10)]
            row(
                "read-only database (chattr +i), 10 writes during and after",
                "500 during; 262 writes still 500 after it was lifted",
                f"during {sorted(set(during))}, after {sorted(set(after))}",
            )
            filler = mnt / "filler"
            with filler.open("wb") as f, contextlib.suppress(OSError):
                while True:
                    f.write(b"\0" * 65536)
                    f.flush()
            batch = [
                sample(f"F{i}", 10_000 + i, 10_000 + i) | {"valve_id": "R"}
                for i in range(300)
            ]
            full = http.post("/oil-samples/batch", json={"samples": batch}).status_code
            filler.unlink()
            freed = http.post("/oil-samples/batch", json={"samples": batch}).status_code
            tracebacks = server.log.read_text().count("Traceback")
            row(
                "disk full, a 300-sample batch",
                "500, a full traceback logged twice",
                f"{full} while full, {freed} once space is freed; "
                f"{tracebacks} tracebacks",
            )
        finally:
            http.close()
            server.stop()


def _p99(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]


def probe_keyless(tmp: Path) -> None:
    db = fresh_db(tmp, "keyless")
    server = Server(db)
    try:
        with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
            http.post("/valves", json={"valve_id": "K1"})
        slow = []
        for _ in range(64):
            c = socket.create_connection(("127.0.0.1", server.port))
            c.sendall(
                b"POST /service-life HTTP/1.1\r\nHost: x\r\nContent-Type: "
                b"application/json\r\nContent-Length: 1000\r\n\r\n{"
            )
            slow.append(c)
        time.sleep(0.5)
        statuses: list[int] = []
        times: list[float] = []
        with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
            for _ in range(20):
                t = time.perf_counter()
                statuses.append(http.get("/valves/K1").status_code)
                times.append(time.perf_counter() - t)
            for i in range(5):
                t = time.perf_counter()
                r = http.patch("/valves/K1", json={"flight_cycles": 10 * (i + 1)})
                statuses.append(r.status_code)
                times.append(time.perf_counter() - t)
        for c in slow:
            c.close()
        ok = sum(1 for s in statuses if 200 <= s < 300)
        row(
            "64 keyless 1-byte bodies; 20 reads + 5 keyed writes meanwhile",
            "20/20 reads and 5/5 writes 503 for 30 s; /health 200",
            f"{ok}/25 2xx, p99 {_p99(times) * 1000:.0f} ms",
        )
        idle = server.rss()
        peak = idle
        uploads = []
        for _ in range(60):
            u = socket.create_connection(("127.0.0.1", server.port))
            u.sendall(
                b"POST /simulations/step-response HTTP/1.1\r\nHost: x\r\n"
                b"Content-Type: application/json\r\nTransfer-Encoding: chunked"
                b"\r\n\r\n"
            )
            uploads.append(u)
        chunk = b"%x\r\n" % (1024 * 1024) + b" " * (1024 * 1024) + b"\r\n"
        for _ in range(16):
            for u in uploads:
                with contextlib.suppress(OSError):
                    u.sendall(chunk)
            peak = max(peak, server.rss())
        for u in uploads:
            u.close()
        time.sleep(1)
        row(
            "60 keyless 16 MiB bodies (chunked)",
            "RSS 263 -> 1,267 MB, 1.0-1.2 GB kept",
            f"RSS {idle:.0f} -> peak {peak:.0f} -> {server.rss():.0f} MB (413 at "
            "64 KiB)",
        )
    finally:
        server.stop()


def probe_lab(tmp: Path) -> None:
    db = fresh_db(tmp, "lab")
    server = Server(db)
    header = (
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        "contamination_class\n"
    )
    try:
        with httpx.Client(base_url=server.url, headers=AUTH, timeout=300) as http:
            http.post("/valves", json={"valve_id": "L1"})
        ab = b"a,b\n" + b"1,2\n" * (4 * 1024 * 1024 - 1)
        idle = server.rss()
        peak = idle
        results: list[tuple[int | str, float]] = []

        def post(body: bytes) -> None:
            t = time.perf_counter()
            try:
                r = httpx.post(
                    server.url + "/oil-samples/batch",
                    content=body,
                    headers={**AUTH, "Content-Type": "text/csv"},
                    timeout=300,
                )
                status: int | str = r.status_code
            except httpx.HTTPError as exc:  # answered and closed while sending
                status = type(exc).__name__
            results.append((status, time.perf_counter() - t))

        def parallel(body: bytes, n: int) -> tuple[float, float, float]:
            """RSS idle, peak while ``n`` clients post ``body``, and after. [MB]"""
            results.clear()
            idle = peak = server.rss()
            threads = [threading.Thread(target=post, args=(body,)) for _ in range(n)]
            for t in threads:
                t.start()
            while any(t.is_alive() for t in threads):
                peak = max(peak, server.rss())
                time.sleep(0.05)
            time.sleep(1)
            return idle, peak, server.rss()

        def answers() -> str:
            took = max(d for _, d in results)
            return f"{[s for s, _ in results]} in <= {took:.1f} s"

        idle, peak, after = parallel(ab, 4)
        row(
            "4 parallel 16 MiB lab files of a,b rows",
            "RSS 573 -> 5,032 MB (2,382 kept); /health 4.7 s",
            f"{answers()}; RSS {idle:.0f} -> peak {peak:.0f} -> {after:.0f} MB",
        )
        # a valid header, then rows past the row limit: refused while streaming
        line = "L1,L-{0},2025-01-01T00:00:00Z,{0},GJB420B,6\n"
        valid = bytearray(header.encode())
        i = 0
        while len(valid) < 16 * MB:
            valid += line.format(i).encode()
            i += 1
        idle, peak, after = parallel(bytes(valid[: 16 * MB]), 4)
        row(
            f"4 parallel 16 MiB lab files, valid header ({i:,} rows)",
            "(not probed; one 200k-row file: 413 after 4.2 s, +98 MB)",
            f"{answers()}; RSS {idle:.0f} -> peak {peak:.0f} -> {after:.0f} MB",
        )
        rows = "".join(line.format(i) for i in range(200_000))
        idle, peak, after = parallel((header + rows).encode(), 1)
        row(
            "a 200k-row lab file",
            "413 after 4.2 s, +98 MB",
            f"{results[0][0]} after {results[0][1]:.1f} s, RSS {idle:.0f} -> peak "
            f"{peak:.0f} -> {after:.0f} MB",
        )
    finally:
        server.stop()


def probe_wal(tmp: Path, runs: int) -> None:
    lost_runs: list[str] = []
    after_runs: list[int] = []
    for run in range(runs):
        db = fresh_db(tmp, f"wal{run}")
        server = Server(db)
        acked: list[str] = []
        stop = threading.Event()

        def writer(
            k: int,
            server: Server = server,
            acked: list[str] = acked,
            stop: threading.Event = stop,
        ) -> None:
            with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
                http.post("/valves", json={"valve_id": f"W{k}"})
                i = 0
                while not stop.is_set():
                    i += 1
                    sid = f"W{k}-{i}"
                    with contextlib.suppress(httpx.HTTPError):
                        r = http.post(
                            f"/valves/W{k}/oil-samples", json=sample(sid, i, i)
                        )
                        if r.status_code in (200, 201):
                            acked.append(sid)

        threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        time.sleep(2)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(str(db) + "-wal")
        at_delete = len(acked)
        time.sleep(2)
        after_runs.append(len(acked) - at_delete)
        server.proc.kill()  # kill -9
        server.proc.wait()
        stop.set()
        for t in threads:
            t.join()
        with sqlite3.connect(db) as conn:
            stored = {
                sid for (sid,) in conn.execute("SELECT sample_id FROM oil_samples")
            }
        lost = [sid for sid in acked if sid not in stored]
        lost_runs.append(f"{len(lost)}/{len(acked)}")
    row(
        f"-wal deleted under write load, then kill -9 ({runs} runs)",
        "130 acknowledged after it; lost 1/140, 0/82, 45/91, 30/30",
        f"acknowledged after it: {after_runs}; lost: {', '.join(lost_runs)}",
    )
    db = fresh_db(tmp, "gone")
    env = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
    env.update(VALVE_LIFE_DATABASE_URL=f"sqlite:///{db}", VALVE_LIFE_API_KEYS=KEY)
    os.unlink(db)
    r = subprocess.run(
        [VALVE_LIFE, "serve", "--port", "1", "--create"],
        env=env,
        capture_output=True,
        text=True,
    )
    row(
        "restart with --create (Dockerfile, scripts/serve) on a deleted file",
        "came up empty (34/34 batches gone), stray 2.7 MB -wal truncated",
        f"exit {r.returncode}; file {'created' if db.exists() else 'not created'}",
    )


def probe_newer(tmp: Path) -> None:
    db = fresh_db(tmp, "newer")
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE alembic_version SET version_num = '0099_future'")
    env = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
    env.update(VALVE_LIFE_DATABASE_URL=f"sqlite:///{db}", VALVE_LIFE_API_KEYS=KEY)
    r = subprocess.run(
        [VALVE_LIFE, "serve", "--port", "1"], env=env, capture_output=True, text=True
    )
    row(
        "database newer than the code",
        "277-line traceback",
        f"exit {r.returncode}, {len(r.stderr.strip().splitlines())} line",
    )


def _load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reads", type=int, default=1000)
    parser.add_argument("--lock-hold", type=float, default=6.0)
    parser.add_argument("--wal-runs", type=int, default=4)
    parser.add_argument(
        "--only",
        default="keyless,lab,wal,clients,plots,delete,lock,disk,newer",
        help="Comma-separated probes to run.",
    )
    args = parser.parse_args()
    only = set(args.only.split(","))
    print(f"load at start {_load()}", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="valve-life-hostile-"))
    try:
        if "keyless" in only:
            probe_keyless(tmp)
        if "lab" in only:
            probe_lab(tmp)
        if "wal" in only:
            probe_wal(tmp, args.wal_runs)
        if "clients" in only:
            probe_clients(tmp, args.reads)
        if "plots" in only:
            probe_plots(tmp)
        if "delete" in only:
            probe_delete(tmp)
        if "lock" in only:
            probe_lock(tmp, args.lock_hold)
        if "disk" in only:
            probe_disk(tmp)
        if "newer" in only:
            probe_newer(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    width = max(len(w) for w, _, _ in ROWS)
    print()
    print(f"$ {' '.join(sys.argv)}  (load {_load()})")
    print(f"{'probe':<{width}} | before (red team) | after (now)")
    for what, before, after in ROWS:
        print(f"{what:<{width}} | {before} | {after}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
