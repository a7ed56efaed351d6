"""Benchmark of the clearance picture at 500, 5,000 and 50,000 samples (prints figures).

The target: ``GET /valves/{id}/plots/clearance`` linear in the samples and
at most 0.5 s for 50,000. Two parts:

- **over HTTP**: ``valve-life serve`` (one worker) on a fresh SQLite database
  seeded with ``n`` samples; after one warm-up picture (matplotlib's import, the
  type's threshold), each repeat posts one sample (a new revision, so no cached
  picture) and times the picture: client wall time and the server process's
  CPU time for it (``psutil``), SVG and PNG;
- **in process, by phase** (``--phases``): the records read, the clearance
  answer (engine and Monte Carlo), the curve and markers, and the chart's
  rendering, each as wall and CPU time.

The machine is shared: the 1-minute load average is printed beside each figure
(with 2 cores and load 6, wall time is about three times CPU time).

Usage::

    .venv/bin/python bench/plots.py [--sizes 500,5000,50000] [--repeats 5] [--phases]
"""

from __future__ import annotations

import argparse
import gc
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx
import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.hostile import AUTH, Server, sample, seeded  # noqa: E402


def load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def idle(proc: psutil.Process, limit_s: float = 300.0) -> None:
    """Wait until the process is idle (under 5 % of a core over half a second)."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        c0 = sum(proc.cpu_times()[:2])
        time.sleep(0.5)
        if sum(proc.cpu_times()[:2]) - c0 < 0.025:
            return


def over_http(tmp: Path, n: int, repeats: int) -> None:
    # As served: the warm-up on, so the process's start-up objects are frozen
    # out of the cyclic GC's scans (app.main) before any picture is asked for.
    server = Server(seeded(tmp, f"http{n}", n), {"VALVE_LIFE_WARM_UP": "true"})
    proc = psutil.Process(server.proc.pid)
    idle(proc)  # the warm-up's CPU is not the pictures'
    try:
        url = server.url + "/valves/BIG/plots/clearance"
        assert httpx.get(url, timeout=600).status_code == 200
        for fmt in ("svg", "png"):
            walls, cpus = [], []
            for i in range(repeats):
                r = httpx.post(
                    server.url + "/valves/BIG/oil-samples",
                    json=sample(f"NEW-{fmt}-{i}", 2 * n + 2 * i + 2, -1),
                    headers=AUTH,
                )
                assert r.status_code == 201, r.text
                c0 = sum(proc.cpu_times()[:2])
                t0 = time.perf_counter()
                r = httpx.get(url, params={"format": fmt}, timeout=600)
                walls.append(time.perf_counter() - t0)
                cpus.append(sum(proc.cpu_times()[:2]) - c0)
                assert r.status_code == 200, r.text
            wall = statistics.median(walls)
            print(
                f"  HTTP {fmt} {n:>6} samples: wall median {wall:.3f}"
                f" s (min {min(walls):.3f}), server CPU median "
                f"{statistics.median(cpus):.3f} s (min {min(cpus):.3f}); "
                f"{len(r.content) / 1024:.0f} KiB; {load()}",
                flush=True,
            )
    finally:
        server.stop()


def phases(tmp: Path, n: int, repeats: int) -> None:
    from sqlalchemy import update

    from app import plots as charts
    from app.core.config import Settings
    from app.main import create_app
    from app.models import Valve
    from app.pages import valve_plots as service
    from app.prognosis import answers

    db = seeded(tmp, f"phases{n}", n)
    app = create_app(Settings(database_url=f"sqlite:///{db}", warm_up=False))
    state = app.state.service
    with state.db.read() as session:
        service.clearance_image(state, session, "BIG", "svg")  # warm-up
    # As a served process after its warm-up (app.main): what exists so far is
    # kept out of the cyclic GC's scans.
    gc.collect()
    gc.freeze()
    table = Valve.__table__
    figures: dict[str, list[tuple[float, float]]] = {}

    def timed(name: str, fn, *args, **kw):  # type: ignore[no-untyped-def]
        c, t = time.process_time(), time.perf_counter()
        out = fn(*args, **kw)
        figures.setdefault(name, []).append(
            (time.perf_counter() - t, time.process_time() - c)
        )
        return out

    for _ in range(repeats):
        with state.db.engine.begin() as conn:  # a new revision: nothing memoised
            conn.execute(update(table).values(revision=table.c.revision + 1))
        with state.db.read() as session:
            records = timed("records read", service._read_records, session, "BIG")
            answer = timed(
                "clearance answer",
                answers.clearance,
                state,
                session,
                "BIG",
                records=records,
                ledger_arrays=True,
            )
        x0 = float(answer["initial_clearance_um"])
        xs, ys = timed("curve", service._curve_arrays, x0, answer["ledger"])
        marks = timed("markers", service._sample_series, records, xs, ys)
        from app.plots.data import ClearancePlot

        data = ClearancePlot(
            "valve BIG",
            xs,
            ys,
            marks,
            float(answer["threshold_clearance_um"]),
            x0,
            float(answer["as_of_flight_cycles"]),
            float(answer["clearance_p05_um"]),
            float(answer["clearance_p95_um"]),
        )
        timed("render svg", charts.clearance, data, "svg")
        timed("render png", charts.clearance, data, "png")
        with state.db.engine.begin() as conn:
            conn.execute(update(table).values(revision=table.c.revision + 1))
        with state.db.read() as session:
            timed("whole (svg)", service.clearance_image, state, session, "BIG", "svg")
    for name, runs in figures.items():
        wall = statistics.median(w for w, _ in runs)
        cpu = statistics.median(c for _, c in runs)
        print(
            f"  phase {n:>6} samples {name:<16}: wall {wall * 1e3:7.1f} ms, "
            f"CPU {cpu * 1e3:7.1f} ms; {load()}",
            flush=True,
        )
    state.db.dispose()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="500,5000,50000")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--phases", action="store_true")
    parser.add_argument("--no-http", action="store_true")
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="valve-life-plots-"))
    print(f"{os.cpu_count()} CPUs; {load()}", flush=True)
    try:
        for n in sizes:
            if not args.no_http:
                over_http(tmp, n, args.repeats)
            if args.phases:
                phases(tmp, n, args.repeats)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
