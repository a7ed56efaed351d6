"""Metrics of ``valve-life serve --workers 2`` when a worker dies, through the
live server: the directory is emptied at start (an earlier run's request in
progress is not counted), a killed worker's live-gauge files are marked dead by
the supervisor (its request in progress stops counting, its counts stay), and
``/metrics`` parses with the Prometheus text parser throughout."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
from prometheus_client.mmap_dict import MmapedDict
from prometheus_client.parser import text_string_to_metric_families

from tests.reliability.conftest import API_KEY

IN_PROGRESS = "valve_life_requests_in_progress"


def _scrape(url: str) -> dict[str, dict[tuple, float]]:
    r = httpx.get(url + "/metrics", timeout=30)
    assert r.status_code == 200, r.text
    out: dict[str, dict[tuple, float]] = {}
    for family in text_string_to_metric_families(r.text):
        for s in family.samples:
            key = tuple(sorted(s.labels.items()))
            out.setdefault(s.name, {})[key] = s.value
    return out


def _live_files(directory: Path) -> dict[int, float]:
    """pid to the in-progress value in its live-gauge file."""
    out = {}
    for path in directory.glob("gauge_livesum_*.db"):
        pid = int(path.stem.rsplit("_", 1)[1])
        values = [v for key, v, _, _ in MmapedDict.read_all_values_from_file(path)]
        out[pid] = sum(values)
    return out


def _until(predicate: Any, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, "condition not met in time"
        time.sleep(0.1)


def test_dead_workers_gauges_stop_counting(
    tmp_path: Path, fresh_db: Any, live_server: Any
) -> None:
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    # an earlier run's worker that died with a request in progress
    stale = (
        "from app.core.metrics import Metrics\nMetrics(lambda: {}).in_progress.inc()\n"
    )
    env = {**os.environ, "PROMETHEUS_MULTIPROC_DIR": str(metrics)}
    subprocess.run([sys.executable, "-c", stale], env=env, check=True)
    assert list(_live_files(metrics).values()) == [1.0]
    server = live_server(
        fresh_db("sqlite"),
        workers=2,
        env={
            "PROMETHEUS_MULTIPROC_DIR": str(metrics),
            "VALVE_LIFE_BODY_TIMEOUT_S": "120",
            "VALVE_LIFE_WARM_UP": "false",
        },
    )
    # emptied at start: the stale request is not counted
    first = _scrape(server.url)
    assert first[IN_PROGRESS][()] == 0.0
    live = (("method", "GET"), ("route", "/health/live"), ("status", "200"))
    started = first["valve_life_requests_total"][live]  # the start-up's probes
    for _ in range(4):
        assert httpx.get(server.url + "/health/live").status_code == 200
    counted = _scrape(server.url)["valve_life_requests_total"]
    assert counted[live] == started + 4.0
    # a keyed write whose body never comes: in progress in one worker
    stalled = socket.create_connection(("127.0.0.1", server.port))
    try:
        stalled.sendall(
            b"POST /valves HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer "
            + API_KEY.encode()
            + b"\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{"
        )
        _until(lambda: 1.0 in _live_files(metrics).values())
        assert _scrape(server.url)[IN_PROGRESS][()] == 1.0
        holder = next(p for p, v in _live_files(metrics).items() if v == 1.0)
        os.kill(holder, signal.SIGKILL)
        # the supervisor sees it gone: its live-gauge file is marked dead
        _until(lambda: holder not in _live_files(metrics))
        assert not list(metrics.glob(f"gauge_live*_{holder}.db"))
        after = _scrape(server.url)
        assert after[IN_PROGRESS][()] == 0.0
        # what it counted stays counted (its counter files are kept)
        assert after["valve_life_requests_total"][live] == started + 4.0
        # the supervisor starts a new worker in its place, which counts too
        _until(lambda: server.log_text().count("Application startup complete") >= 3)
        for _ in range(6):
            assert httpx.get(server.url + "/health/live").status_code == 200
        total = _scrape(server.url)["valve_life_requests_total"][live]
        assert total == started + 10.0
    finally:
        stalled.close()
    server.stop()
    # every worker gone at shutdown: no live-gauge file left
    assert _live_files(metrics) == {}
