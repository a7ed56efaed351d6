"""Benchmark of the valve-life service over HTTP on 127.0.0.1 (prints figures).

Starts ``valve-life serve`` (one worker, a capped thread pool) on a fresh SQLite
database, seeds a valve with a 20-sample history, then loads it with ``wrk`` at 32
connections, alternating the arms in rounds within one run:

- ``GET /health/live`` (no I/O: the ceiling of the stack),
- ``GET /valves/{valve_id}`` (one primary-key read),
- ``GET /valves/{valve_id}/remaining-life`` (the memoised answer: one
  primary-key read, the answer cached per valve revision),
- ``GET /valves/{valve_id}/remaining-life?at_flight_cycles=<varying>`` (uncached:
  the history read plus the 4096-draw Monte Carlo on every request; reported for
  honesty, not a target).

- ``GET /valves/{valve_id}/remaining-life`` of a valve with a full record (5
  installations on 5 aircraft, 2 overhauls, 1000 samples).

Then a 10,000-sample JSON batch POST and its identical re-send (timed with a
plain HTTP client), a counter import of 1,000 aircraft (each with a valve
installed; JSON, then CSV), the audit trail's cost on a 10,000-sample batch
(in process: ``samples.ingest`` with and without the audit row), and the
server's peak RSS over the whole run.

Then the due list: 10,000 valves on 2,000 aircraft (3 samples each,
posted over HTTP; the fleet of ``bench/due_list.py``, which times the same list
in process), ``GET /fleet/due`` at p05 cold (every valve's own remaining-life
answer), the same again (memoised), another query on the memoised answers, the
CSV and a ``before`` query (its oil-only probabilities from the fleet Monte
Carlo). Every row is the valve's own remaining-life answer (each valve's
posterior or oil-only Monte Carlo, memoised per valve revision and shared with
its own GET). Targets: <= 1 s memoised, <= 10 s cold. ``--due-only`` runs this
part alone; ``--due-measured 300 --due-readings 3-7`` then gives 300 of the
valves 3 to 7 clearance readings each (one batch) and times the list again, cold
(every measured valve's own posterior answer) and memoised.

Targets: remaining-life >= 0.8x GET valve >= 0.2x /health/live
throughput; p99 <= 5x p50; batch <= 2 s; re-send no slower; RSS <= 300 MB.
With records: remaining-life of the recorded valve >= 0.8x GET valve; a counter
import of 1,000 aircraft <= 1 s; the audit trail costs a 10,000-sample batch at
most 20 % more time.

Usage::

    .venv/bin/python bench/service.py [--duration 5] [--rounds 3] [--threads 4]
    .venv/bin/python -u bench/service.py --due-only --due-measured 300 \\
        --due-readings 3-7

``--step-only N``: only ``POST /simulations/step-response``, N requests each with
a new clearance (never memoised), alternated with the engine's simulation of the
same inputs in this process; target: at most 2x the engine's time.

Needs ``wrk`` (Debian package ``wrk``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from datetime import UTC, datetime, timedelta
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
VENV_BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def request(
    method: str, url: str, body: object | None = None, content: bytes | None = None
) -> tuple[int, object]:
    data = (
        content
        if content is not None
        else (None if body is None else json.dumps(body).encode())
    )
    req = urllib.request.Request(url, data=data, method=method)
    req.add_header("content-type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


EPOCH = datetime(2020, 1, 1, tzinfo=UTC)


def sample(
    sid: str, valve: str, cycles: int, level: int, hour: int
) -> dict[str, object]:
    return {
        "sample_id": sid,
        "valve_id": valve,
        "sampled_at": (EPOCH + timedelta(hours=hour)).isoformat(),
        "flight_cycles": cycles,
        "contamination_standard": "GJB420B",
        "contamination_class": str(level),
    }


_UNIT = {"us": 1e-3, "ms": 1.0, "s": 1e3}


def _ms(text: str) -> float:
    m = re.match(r"([\d.]+)(us|ms|s)", text)
    assert m, text
    return float(m.group(1)) * _UNIT[m.group(2)]


_OFFSET = [5200]
DRAIN_S = 1.5


def run_wrk(url: str, duration: float, connections: int, script: str | None) -> dict:
    cmd = [
        "wrk",
        "-t1",
        f"-c{connections}",
        f"-d{max(1, round(duration))}s",
        "--latency",
        "--timeout",
        "10s",
    ]
    tail: list[str] = []
    if script:
        # A fresh range of as-of counts per run: every request is a cache miss.
        cmd += ["-s", script]
        tail = ["--", str(_OFFSET[0])]
        _OFFSET[0] += 100_000
    out = subprocess.run(
        [*cmd, url, *tail], capture_output=True, text=True, check=True
    ).stdout
    # wrk stops with requests still queued in the server (up to one per
    # connection); let them drain so they do not land in the next arm's latencies.
    time.sleep(DRAIN_S)
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))
    p50 = _ms(re.search(r"\s50%\s+(\S+)", out).group(1))
    p99 = _ms(re.search(r"\s99%\s+(\S+)", out).group(1))
    non2xx = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    errors = re.search(r"Socket errors:.*", out)
    return {
        "rps": rps,
        "p50_ms": p50,
        "p99_ms": p99,
        "non2xx": int(non2xx.group(1)) if non2xx else 0,
        "socket_errors": errors.group(0) if errors else "",
    }


class RssWatcher(threading.Thread):
    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.proc = psutil.Process(pid)
        self.peak = 0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                procs = [self.proc, *self.proc.children(recursive=True)]
                rss = sum(p.memory_info().rss for p in procs)
            except psutil.Error:
                return
            self.peak = max(self.peak, rss)
            time.sleep(0.1)


def seed_records_valve(base: str) -> None:
    """BV-REC: 5 installations on 5 aircraft, 2 overhauls, 1000 samples."""
    status, body = request(
        "POST", f"{base}/valves", {"valve_id": "BV-REC", "aircraft_registration": "R-1"}
    )
    assert status == 201, body
    n = 0
    for k in range(5):
        reg = f"R-{k + 1}"
        start = 2000 * k  # the valve's count at this installation
        at_install = 10_000 * k  # the aircraft's
        if k > 0:
            status, body = request(
                "POST",
                f"{base}/aircraft",
                {"registration": reg, "flight_cycles": at_install},
            )
            assert status == 201, body
            status, body = request(
                "POST",
                f"{base}/valves/BV-REC/installations",
                {
                    "aircraft_registration": reg,
                    "aircraft_flight_cycles": at_install,
                    "installed_at": (EPOCH + timedelta(hours=n + 1)).isoformat(),
                },
            )
            assert status == 201, body
        items = []
        for i in range(200):
            items.append(sample(f"R-{n}", "BV-REC", start + 10 * i, 6 + i % 3, n))
            n += 1
        status, body = request("POST", f"{base}/oil-samples/batch", {"samples": items})
        assert status == 201, body
        if k < 4:
            status, body = request(
                "POST",
                f"{base}/valves/BV-REC/removals",
                {
                    "aircraft_flight_cycles": at_install + 2000,
                    "removed_at": (EPOCH + timedelta(hours=n)).isoformat(),
                },
            )
            assert status == 201, body
        if k in (1, 3):
            status, body = request(
                "POST",
                f"{base}/valves/BV-REC/shop-visits",
                {
                    "visit_id": f"SV-{k}",
                    "performed_at": (EPOCH + timedelta(hours=n)).isoformat(),
                    "work": "overhaul",
                    "clearance_after_um": 50.0,
                },
            )
            assert status == 201, body
    status, body = request("GET", f"{base}/valves/BV-REC/remaining-life")
    assert status == 200, body


def counter_import(base: str) -> dict[str, float]:
    """1,000 aircraft with a valve each; time a counter import of all of them."""
    for i in range(1000):
        status, body = request(
            "POST",
            f"{base}/valves",
            {"valve_id": f"IMP-{i}", "aircraft_registration": f"IMP-AC-{i}"},
        )
        assert status == 201, body
    out: dict[str, float] = {}
    readings = [
        {"registration": f"IMP-AC-{i}", "flight_cycles": 500} for i in range(1000)
    ]
    payload = json.dumps({"readings": readings}).encode()
    t0 = time.perf_counter()
    status, body = request("POST", f"{base}/aircraft-counters", content=payload)
    out["JSON"] = time.perf_counter() - t0
    assert status == 200, body
    csv_text = "registration,flight_cycles\n" + "".join(
        f"IMP-AC-{i},900\n" for i in range(1000)
    )
    req = urllib.request.Request(
        f"{base}/aircraft-counters", data=csv_text.encode(), method="POST"
    )
    req.add_header("content-type", "text/csv")
    t0 = time.perf_counter()
    with urllib.request.urlopen(req, timeout=120) as r:
        csv_body = json.loads(r.read())
    out["CSV"] = time.perf_counter() - t0
    print(
        f"\ncounter import of 1000 aircraft (a valve on each): JSON "
        f"{out['JSON']:.2f} s {body}; CSV {out['CSV']:.2f} s {csv_body}"
    )
    status, valve = request("GET", f"{base}/valves/IMP-999")
    assert valve["flight_cycles"] == 900, valve  # type: ignore[index]
    return out


def audit_cost(n: int, repeats: int = 3) -> tuple[float, float]:
    """Seconds to ingest an n-sample batch without and with the audit row (median
    of ``repeats``, alternated, each on a fresh SQLite database)."""
    sys.path.insert(0, str(ROOT))
    from app.core import migrations
    from app.core.db import Database, make_engine
    from app.records import audit, samples
    from app.schemas.oil_sample import OilSampleBatch

    original = audit.record
    times: dict[bool, list[float]] = {False: [], True: []}
    for r in range(repeats):
        for with_audit in (False, True) if r % 2 == 0 else (True, False):
            tmp = Path(tempfile.mkdtemp(prefix="valve-life-audit-"))
            url = f"sqlite:///{tmp / 'a.db'}"
            migrations.upgrade(url)
            db = Database(make_engine(url))
            try:
                with db.write() as session, session.begin():
                    from app.models import Valve

                    session.add(
                        Valve(
                            valve_id="A-1",
                            valve_type="nfpsv-paper",
                            flight_cycles_at_install=0,
                            initial_clearance_um=50.0,
                            flight_cycles=0,
                            revision=0,
                        )
                    )
                batch = OilSampleBatch.model_validate(
                    {
                        "samples": [
                            sample(f"A-{i}", "A-1", 3 * i, 6, i) for i in range(n)
                        ]
                    }
                )
                items = [
                    samples.prepare(s, s.valve_id, i)
                    for i, s in enumerate(batch.samples)
                ]
                audit.record = original if with_audit else (lambda *a, **k: None)  # type: ignore[assignment]
                samples.audit.record = audit.record  # type: ignore[attr-defined]
                t0 = time.perf_counter()
                samples.ingest(db, items)
                times[with_audit].append(time.perf_counter() - t0)
            finally:
                audit.record = original  # type: ignore[assignment]
                db.dispose()
                shutil.rmtree(tmp, ignore_errors=True)
    return statistics.median(times[False]), statistics.median(times[True])


def fetch(url: str, accept: str = "application/json") -> tuple[int, bytes, float]:
    req = urllib.request.Request(url, headers={"Accept": accept})
    t0 = time.perf_counter()
    with urllib.request.urlopen(req, timeout=600) as r:
        body = r.read()
        return r.status, body, time.perf_counter() - t0


def parse_readings(text: str) -> tuple[int, int]:
    """``"3-7"`` -> (3, 7); ``"1"`` -> (1, 1): readings per measured valve."""
    lo, _, hi = text.partition("-")
    out = (int(lo), int(hi or lo))
    if not 1 <= out[0] <= out[1]:
        raise argparse.ArgumentTypeError(f"{text!r}: give N or LO-HI, 1 <= LO <= HI")
    return out


def measurement_items(
    chosen: list[int], n_aircraft: int, readings: tuple[int, int]
) -> list[dict[str, object]]:
    """Clearance readings of the measured valves: valve ``i`` gets
    ``lo + i % (hi - lo + 1)`` of them, spread up to its last sample's count,
    near what its oil history gives (about 2 µm of wear by then)."""
    lo, hi = readings
    items: list[dict[str, object]] = []
    for i in chosen:
        last = 3000 + (i % n_aircraft) % 900
        n = lo + i % (hi - lo + 1)
        for r in range(n):
            c = last if n == 1 else 1000 + (last - 1000) * r // (n - 1)
            items.append(
                {
                    "measurement_id": f"FM-{i:05d}-{r}",
                    "valve_id": f"FV-{i:05d}",
                    "kind": "clearance_um",
                    "value": round(50.0 + (2.0 + 0.01 * (i % 200)) * c / last, 3),
                    "flight_cycles": c,
                    "measured_at": "2026-08-05T10:00:00Z",
                    "source": "inspection",
                }
            )
    return items


def pair_times(base: str, valve_ids: list[str]) -> dict[str, float]:
    """Median seconds of GET clearance, then GET remaining-life, of each valve
    at an as-of count of its own not asked before (nothing memoised for it but
    what the first answer leaves: the posterior both need)."""
    times: dict[str, list[float]] = {"clearance": [], "remaining-life": []}
    for k, vid in enumerate(valve_ids):
        at = 2500 + k  # between its samples, before its last readings
        for name in times:
            status, _, t = fetch(f"{base}/valves/{vid}/{name}?at_flight_cycles={at}")
            assert status == 200, (vid, name)
            times[name].append(t)
    out = {name: statistics.median(t) for name, t in times.items()}
    return {**out, "valves": len(valve_ids)}


def due_list_bench(
    base: str,
    n_valves: int,
    n_aircraft: int,
    n_measured: int = 0,
    readings: tuple[int, int] = (1, 1),
) -> list:
    """Seed the fleet over HTTP, then time GET /fleet/due cold and memoised;
    with ``n_measured``, again once that many valves have clearance readings
    (``readings``: how many per valve, lo-hi; their rows are then their own
    posteriors)."""
    from concurrent.futures import ThreadPoolExecutor

    t0 = time.perf_counter()

    def create(i: int) -> None:
        status, body = request(
            "POST",
            f"{base}/valves",
            {
                "valve_id": f"FV-{i:05d}",
                "aircraft_registration": f"B-{i % n_aircraft:04d}",
                "position": ("left main gear", "right main gear", "nose gear")[i % 3],
                "flight_cycles_at_install": 0,
            },
        )
        assert status == 201, body

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(create, range(n_valves)))
    samples = []
    for i in range(n_valves):
        a = i % n_aircraft
        for j, c in enumerate((0, 1500 + a % 500, 3000 + a % 900)):
            item = sample(f"FS-{i:05d}-{j}", f"FV-{i:05d}", c, 6 + (i + j) % 4, 0)
            # dated as bench/due_list.py dates them (the same fleet)
            item["sampled_at"] = f"2026-{1 + j * 4:02d}-{1 + a % 27:02d}T00:00:00Z"
            samples.append(item)
    for start in range(0, len(samples), 10_000):
        status, body = request(
            "POST",
            f"{base}/oil-samples/batch",
            {"samples": samples[start : start + 10_000]},
        )
        assert status == 201, body
    seeded = time.perf_counter() - t0
    print(
        f"\ndue list: {n_valves} valves on {n_aircraft} aircraft, "
        f"{len(samples)} samples, seeded over HTTP in {seeded:.1f} s"
    )
    url = f"{base}/fleet/due?basis=p05"
    status, body, cold = fetch(url)
    assert status == 200, body[:500]
    rows = json.loads(body)["count"]
    status, _, warm = fetch(url)
    within = f"{base}/fleet/due?basis=p05&within_flight_cycles=2000"
    status, body2, other = fetch(within)
    due_rows = json.loads(body2)["count"]
    status, csv_body, csv_first = fetch(f"{base}/fleet/due?format=csv")
    status, _, csv_warm = fetch(url, accept="text/csv")
    status, _, before = fetch(f"{base}/fleet/due?before=2027-03-31")
    assert status == 200
    print(
        f"  GET /fleet/due (p05, all {rows} rows, {len(body) / 1e6:.1f} MB JSON): "
        f"cold {cold:.2f} s (every valve's own answer), memoised "
        f"{warm * 1e3:.0f} ms\n"
        f"  within_flight_cycles=2000 ({due_rows} rows) on the memoised answers: "
        f"{other * 1e3:.0f} ms\n"
        f"  CSV ({len(csv_body) / 1e6:.1f} MB): first {csv_first * 1e3:.0f} ms, "
        f"memoised {csv_warm * 1e3:.0f} ms\n"
        f"  before=2027-03-31 (the fleet Monte Carlo for the oil-only "
        f"probabilities): {before:.2f} s"
    )
    checks = [
        (f"due list cold {cold:.2f} s <= 10 s", cold <= 10.0),
        (f"due list memoised {warm:.2f} s <= 1 s", warm <= 1.0),
        (f"due list CSV memoised {csv_warm:.2f} s <= 1 s", csv_warm <= 1.0),
    ]
    if n_measured:
        step = max(n_valves // n_measured, 1)
        chosen = list(range(0, n_valves, step))[:n_measured]
        batch = measurement_items(chosen, n_aircraft, readings)
        t0 = time.perf_counter()
        status, body = request(
            "POST", f"{base}/measurements/batch", {"measurements": batch}
        )
        assert status == 201, body
        posted = time.perf_counter() - t0
        status, body, m_cold = fetch(url)
        assert status == 200, body[:500]
        n_rows = json.loads(body)["count"]
        status, _, m_warm = fetch(url)
        # one more reading refits the type: every measured valve's posterior anew
        one = dict(batch[0], measurement_id="FM-extra", value=batch[0]["value"] + 0.5)
        status, body = request(
            "POST", f"{base}/measurements/batch", {"measurements": [one]}
        )
        assert status == 201, body
        status, body, m_again = fetch(url)
        assert status == 200, body[:500]
        n = len(chosen)
        print(
            f"  {n} valves measured ({readings[0]}-{readings[1]} clearance readings "
            f"each, {len(batch)} in all, batch posted in {posted:.1f} s): "
            f"GET /fleet/due ({n_rows} rows) cold {m_cold:.2f} s, "
            f"memoised {m_warm * 1e3:.0f} ms; after one more reading (the type "
            f"refitted) {m_again:.2f} s"
        )
        pair = pair_times(base, [f"FV-{i:05d}" for i in chosen[:40]])
        print(
            "  a measured valve's clearance, then its remaining life, at an as-of "
            f"count not asked before (median of {pair['valves']} valves): clearance "
            f"{pair['clearance'] * 1e3:.1f} ms, remaining life "
            f"{pair['remaining-life'] * 1e3:.1f} ms"
        )
        checks += [
            (
                f"due list with {n} measured, cold {m_cold:.2f} s <= 10 s",
                m_cold <= 10.0,
            ),
            (
                f"due list with {n} measured, memoised {m_warm:.2f} s <= 1 s",
                m_warm <= 1.0,
            ),
        ]
    return checks


def step_response_bench(port: int, pid: int, n: int) -> list[tuple[str, bool]]:
    """``POST /simulations/step-response`` (0.4 s, 401 points, a new clearance
    each request: never the memo) against the engine's simulation of the same
    inputs in this process, alternated request by request; medians of wall
    time, and CPU time per request (the server process's, all threads) against
    per simulation (this process's): on a loaded machine the wall time of a
    request also holds the waits for a core at each hand-over between the
    server's event loop and its thread pool."""
    import http.client

    from engine import commands, dynamics
    from engine.parameters import PAPER_VALVE

    server = psutil.Process(pid)
    # the start-up warm-up (the presets' tables, in a background thread) done:
    # the server idle for a second
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and server.cpu_percent(interval=1.0) > 5.0:
        pass
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    command = commands.CurrentCommand.square_wave(0.06, 0.2)

    def post(k: int) -> None:
        body = json.dumps({"clearance_um": 50.0 + k * 1e-4}).encode()
        conn.request(
            "POST",
            "/simulations/step-response",
            body,
            {"content-type": "application/json"},
        )
        r = conn.getresponse()
        r.read()
        assert r.status == 200, r.status

    def engine(k: int) -> None:
        dynamics.simulate(
            PAPER_VALVE, command, 0.4, clearance=(50.0 + k * 1e-4) * 1e-6, points=401
        )

    for k in range(5):  # warm both
        post(-1 - k)
        engine(-1 - k)
    http_s: list[float] = []
    engine_s: list[float] = []
    cpu_server = cpu_engine = 0.0
    for k in range(n):
        c0 = server.cpu_times()
        t0 = time.perf_counter()
        post(k)
        http_s.append(time.perf_counter() - t0)
        c1 = server.cpu_times()
        cpu_server += (c1.user + c1.system) - (c0.user + c0.system)
        p0 = time.process_time()
        t0 = time.perf_counter()
        engine(k)
        engine_s.append(time.perf_counter() - t0)
        cpu_engine += time.process_time() - p0
    conn.close()
    h = statistics.median(http_s) * 1e3
    e = statistics.median(engine_s) * 1e3
    hc = cpu_server / n * 1e3
    ec = cpu_engine / n * 1e3
    print(
        f"POST /simulations/step-response (0.4 s, 401 points, {n} requests, new "
        f"clearance each, keep-alive), load {os.getloadavg()[0]:.1f}:\n"
        f"  wall: median {h:.2f} ms; engine simulate of the same inputs "
        f"{e:.2f} ms; ratio {h / e:.2f}x\n"
        f"  CPU: server {hc:.2f} ms per request; engine {ec:.2f} ms per "
        f"simulation; ratio {hc / ec:.2f}x"
    )
    return [
        (f"step-response wall {h / e:.2f}x the engine's simulation <= 2x", h <= 2 * e),
        (f"step-response CPU {hc / ec:.2f}x the engine's <= 2x", hc <= 2 * ec),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=int, default=5, help="Seconds per arm.")
    parser.add_argument("--rounds", type=int, default=3, help="Rounds of all arms.")
    parser.add_argument("--connections", type=int, default=32)
    parser.add_argument("--threads", type=int, default=4, help="Server thread pool.")
    parser.add_argument(
        "--batch", type=int, default=10_000, help="Samples in the batch."
    )
    parser.add_argument("--due-valves", type=int, default=10_000)
    parser.add_argument("--due-aircraft", type=int, default=2_000)
    parser.add_argument(
        "--due-measured",
        type=int,
        default=0,
        help="Then give this many valves a teardown clearance and time again.",
    )
    parser.add_argument(
        "--due-readings",
        type=parse_readings,
        default=(1, 1),
        help="Clearance readings per measured valve: N or LO-HI (e.g. 3-7).",
    )
    parser.add_argument(
        "--due-only", action="store_true", help="Only the due-list part."
    )
    parser.add_argument(
        "--step-only",
        type=int,
        default=0,
        metavar="N",
        help="Only POST /simulations/step-response, N requests, against the engine.",
    )
    args = parser.parse_args()
    if not (args.due_only or args.step_only) and shutil.which("wrk") is None:
        print("wrk not found: apt-get install wrk", file=sys.stderr)
        return 2

    tmp = Path(tempfile.mkdtemp(prefix="valve-life-bench-"))
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    env = {
        **os.environ,
        "VALVE_LIFE_DATABASE_URL": f"sqlite:///{tmp / 'bench.db'}",
        "VALVE_LIFE_API_KEYS": "",
    }
    cmd = [
        str(VENV_BIN / "valve-life"),
        "serve",
        "--create",
        "--port",
        str(port),
        "--workers",
        "1",
        "--threads",
        str(args.threads),
    ]
    server = subprocess.Popen(
        cmd, cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    watcher = RssWatcher(server.pid)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if request("GET", f"{base}/health/live")[0] == 200:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                print(
                    server.stderr.read().decode() if server.stderr else "",
                    file=sys.stderr,
                )
                raise SystemExit("server did not start")
            time.sleep(0.2)
        watcher.start()
        if args.step_only:
            checks = step_response_bench(port, server.pid, args.step_only)
            for text, ok in checks:
                print(f"  [{'ok' if ok else 'MISS'}] {text}")
            return 0
        if args.due_only:
            checks = due_list_bench(
                base,
                args.due_valves,
                args.due_aircraft,
                args.due_measured,
                args.due_readings,
            )
            print("\ntargets:")
            for text, ok in checks:
                print(f"  [{'ok' if ok else 'MISS'}] {text}")
            return 0

        status, _ = request("POST", f"{base}/valves", {"valve_id": "BV-BENCH"})
        assert status == 201, status
        history = [
            sample(f"H-{i}", "BV-BENCH", 250 * i, 6 + (i * 3) // 20, i)
            for i in range(20)
        ]
        status, body = request(
            "POST", f"{base}/oil-samples/batch", {"samples": history}
        )
        assert status == 201, body
        request("PATCH", f"{base}/valves/BV-BENCH", {"flight_cycles": 5200})
        t0 = time.perf_counter()
        status, body = request("GET", f"{base}/valves/BV-BENCH/remaining-life")
        cold = time.perf_counter() - t0
        assert status == 200, body
        print(f"first remaining-life of the seeded valve (cold): {cold * 1e3:.0f} ms")

        seed_records_valve(base)
        lua = tmp / "vary.lua"
        lua.write_text(
            "counter = 0\n"
            "init = function(args) counter = tonumber(args[1]) end\n"
            "request = function()\n"
            "  counter = counter + 1\n"
            '  return wrk.format("GET", '
            '"/valves/BV-BENCH/remaining-life?at_flight_cycles=" .. counter)\n'
            "end\n"
        )
        arms = [
            ("health/live", f"{base}/health/live", None),
            ("GET valve", f"{base}/valves/BV-BENCH", None),
            ("remaining-life", f"{base}/valves/BV-BENCH/remaining-life", None),
            ("remaining-life uncached", f"{base}/", str(lua)),
            (
                "remaining-life records",
                f"{base}/valves/BV-REC/remaining-life",
                None,
            ),
        ]
        for _, url, script in arms:  # warm-up
            run_wrk(url, 1, args.connections, script)
        results: dict[str, list[dict]] = {name: [] for name, _, _ in arms}
        for r in range(args.rounds):
            order = arms if r % 2 == 0 else list(reversed(arms))
            for name, url, script in order:
                results[name].append(
                    run_wrk(url, args.duration, args.connections, script)
                )

        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
        print(f"\nmachine load average after the arms (1, 5, 15 min): {load}")
        print(
            f"wrk -t1 -c{args.connections} -d{args.duration:g}s, {args.rounds} "
            f"rounds alternated, one worker, {args.threads} threads (median of rounds):"
        )
        summary = {}
        for name, runs in results.items():
            rps = statistics.median(x["rps"] for x in runs)
            p50 = statistics.median(x["p50_ms"] for x in runs)
            p99 = statistics.median(x["p99_ms"] for x in runs)
            bad = sum(x["non2xx"] for x in runs)
            summary[name] = (rps, p50, p99)
            errors = runs[0]["socket_errors"]
            print(
                f"  {name:<24} {rps:9.0f} req/s   p50 {p50:7.2f} ms   p99 {p99:7.2f} ms"
                f"   p99/p50 {p99 / p50:4.1f}   non-2xx {bad}"
                + (f"   {errors}" if errors else "")
            )
            for x in runs:
                print(
                    f"      round: {x['rps']:9.0f} req/s  p50 {x['p50_ms']:.2f}"
                    f"  p99 {x['p99_ms']:.2f}"
                )

        # A 10,000-sample batch and its identical re-send.
        request("POST", f"{base}/valves", {"valve_id": "BV-BATCH"})
        batch = [
            sample(f"B-{i}", "BV-BATCH", i * 3, 6 + (i * 4) // args.batch, i)
            for i in range(args.batch)
        ]
        payload = json.dumps({"samples": batch}).encode()
        t0 = time.perf_counter()
        status, body = request("POST", f"{base}/oil-samples/batch", content=payload)
        first = time.perf_counter() - t0
        assert status == 201, body
        t0 = time.perf_counter()
        status, body2 = request("POST", f"{base}/oil-samples/batch", content=payload)
        again = time.perf_counter() - t0
        assert status == 201, body2
        print(
            f"\n{args.batch}-sample JSON batch ({len(payload) / 1e6:.2f} MB): "
            f"{first:.2f} s {body}; re-send {again:.2f} s {body2}"
        )
        t0 = time.perf_counter()
        status, body = request("GET", f"{base}/valves/BV-BATCH/remaining-life")
        print(
            f"remaining-life of the {args.batch}-sample valve: "
            f"{(time.perf_counter() - t0) * 1e3:.1f} ms (status {status})"
        )
        uncached = []
        for i in range(21):  # a new as-of count each time: nothing memoised
            t0 = time.perf_counter()
            status, body = request(
                "GET",
                f"{base}/valves/BV-REC/remaining-life?at_flight_cycles={9000 + i}",
            )
            uncached.append(time.perf_counter() - t0)
            assert status == 200, body
        print(
            "remaining-life of BV-REC uncached (5 installations, 2 overhauls, "
            f"1000 samples; median of 21 sequential): "
            f"{statistics.median(uncached) * 1e3:.1f} ms"
        )
        imports = counter_import(base)
        due_checks = due_list_bench(base, args.due_valves, args.due_aircraft)
        watcher.stop.set()
        watcher.join()
        peak = watcher.peak / 2**20
        audit_off, audit_on = audit_cost(args.batch)
        print(
            f"audit trail, in process, {args.batch}-sample batch on SQLite: "
            f"without {audit_off:.2f} s, with {audit_on:.2f} s "
            f"({(audit_on / audit_off - 1) * 100:+.0f} %)"
        )
        print(f"server peak RSS over the run: {peak:.0f} MB")

        rl, gv, hl = (
            summary[k][0] for k in ("remaining-life", "GET valve", "health/live")
        )
        rr = summary["remaining-life records"][0]
        checks = [
            (f"remaining-life / GET valve = {rl / gv:.2f} >= 0.8", rl >= 0.8 * gv),
            (
                f"remaining-life records / GET valve = {rr / gv:.2f} >= 0.8",
                rr >= 0.8 * gv,
            ),
            *(
                (f"counter import of 1000 aircraft ({k}) {t:.2f} s <= 1 s", t <= 1.0)
                for k, t in imports.items()
            ),
            (
                f"audit {(audit_on / audit_off - 1) * 100:+.0f} % <= +20 %",
                audit_on <= 1.2 * audit_off,
            ),
            (f"GET valve / health/live = {gv / hl:.2f} >= 0.2", gv >= 0.2 * hl),
            *(
                (f"{k}: p99/p50 = {v[2] / v[1]:.1f} <= 5", v[2] <= 5 * v[1])
                for k, v in summary.items()
                if k != "remaining-life uncached"
            ),
            (f"batch {first:.2f} s <= 2 s", first <= 2.0),
            (f"re-send {again:.2f} s <= first {first:.2f} s", again <= first),
            (f"RSS {peak:.0f} MB <= 300 MB", peak <= 300),
            *due_checks,
        ]
        print("\ntargets:")
        for text, ok in checks:
            print(f"  [{'ok' if ok else 'MISS'}] {text}")
        return 0
    finally:
        watcher.stop.set()
        server.send_signal(signal.SIGINT)
        try:
            server.wait(20)
        except subprocess.TimeoutExpired:
            server.kill()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
