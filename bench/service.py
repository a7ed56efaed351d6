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

Then a 10,000-sample JSON batch POST and its identical re-send (timed with a
plain HTTP client), and the server's peak RSS over the whole run.

Targets (issue 4): remaining-life >= 0.8x GET valve >= 0.2x /health/live
throughput; p99 <= 5x p50; batch <= 2 s; re-send no slower; RSS <= 300 MB.

Usage::

    .venv/bin/python bench/service.py [--duration 5] [--rounds 3] [--threads 4]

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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=int, default=5, help="Seconds per arm.")
    parser.add_argument("--rounds", type=int, default=3, help="Rounds of all arms.")
    parser.add_argument("--connections", type=int, default=32)
    parser.add_argument("--threads", type=int, default=4, help="Server thread pool.")
    parser.add_argument(
        "--batch", type=int, default=10_000, help="Samples in the batch."
    )
    args = parser.parse_args()
    if shutil.which("wrk") is None:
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
        watcher.stop.set()
        watcher.join()
        peak = watcher.peak / 2**20
        print(f"server peak RSS over the run: {peak:.0f} MB")

        rl, gv, hl = (
            summary[k][0] for k in ("remaining-life", "GET valve", "health/live")
        )
        checks = [
            (f"remaining-life / GET valve = {rl / gv:.2f} >= 0.8", rl >= 0.8 * gv),
            (f"GET valve / health/live = {gv / hl:.2f} >= 0.2", gv >= 0.2 * hl),
            *(
                (f"{k}: p99/p50 = {v[2] / v[1]:.1f} <= 5", v[2] <= 5 * v[1])
                for k, v in summary.items()
                if k != "remaining-life uncached"
            ),
            (f"batch {first:.2f} s <= 2 s", first <= 2.0),
            (f"re-send {again:.2f} s <= first {first:.2f} s", again <= first),
            (f"RSS {peak:.0f} MB <= 300 MB", peak <= 300),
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
