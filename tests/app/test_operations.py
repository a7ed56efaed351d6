"""Operations: /metrics in the Prometheus text format, a request id on every
answer and log line, secrets redacted from the access log, JSON log lines, and
/health 'warming' until the start-up tables are in."""

from __future__ import annotations

import io
import json
import logging
import threading

import pytest
from prometheus_client.parser import text_string_to_metric_families

from app.core.request_log import (
    JsonFormatter,
    RequestIdFilter,
    redact_query,
    request_id_var,
)
from tests.app.factories import create_valve


def _families(text: str) -> dict[str, dict[tuple, float]]:
    out: dict[str, dict[tuple, float]] = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            key = tuple(sorted(s.labels.items()))
            out.setdefault(s.name, {})[key] = s.value
    return out


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_metrics_are_scraped_in_the_prometheus_text_format(client):
    create_valve(client, "M-1")
    for _ in range(3):
        assert client.get("/valves/M-1").status_code == 200
    assert client.get("/valves/NOPE").status_code == 404
    assert client.get("/no-such-path").status_code == 404
    r = client.get("/metrics")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/plain")
    f = _families(r.text)
    requests = f["valve_life_requests_total"]
    route = "/valves/{valve_id}"
    assert requests[(("method", "GET"), ("route", route), ("status", "200"))] == 3
    assert requests[(("method", "GET"), ("route", route), ("status", "404"))] == 1
    assert requests[(("method", "POST"), ("route", "/valves"), ("status", "201"))] == 1
    assert requests[(("method", "GET"), ("route", "unmatched"), ("status", "404"))] == 1
    count = f["valve_life_request_duration_seconds_count"]
    assert count[(("method", "GET"), ("route", route))] == 4
    buckets = f["valve_life_request_duration_seconds_bucket"]
    inf = buckets[(("le", "+Inf"), ("method", "GET"), ("route", route))]
    assert inf == 4
    assert f["valve_life_requests_in_progress"][()] == 0  # the scrape is not counted
    pid = next(iter(f["valve_life_cache_entries"]))[1]
    assert f["valve_life_cache_entries"][(("cache", "answers"), pid)] >= 0
    assert (("kind", "type_tables"), pid) in f["valve_life_background_jobs"]
    # no valve id, no query value in any label: bounded label values
    assert "M-1" not in r.text
    assert "NOPE" not in r.text


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_database_errors_are_counted_by_kind(make_client, db_url):
    import sqlite3

    path = db_url.removeprefix("sqlite:///")
    client = make_client(sqlite_busy_timeout_ms=50)
    create_valve(client, "E-1")
    holder = sqlite3.connect(path, timeout=0, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        # a write while another connection holds the write lock: busy, a 503
        c = client.patch("/valves/E-1", json={"flight_cycles": 10})
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert c.status_code == 503
    f = _families(client.get("/metrics").text)
    errors = f["valve_life_database_errors_total"]
    assert errors[(("kind", "the database is locked by another writer"),)] >= 1


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_every_answer_has_a_request_id(client):
    ids = set()
    for path in ("/health/live", "/valves", "/valves/NOPE", "/metrics"):
        r = client.get(path)
        ids.add(r.headers["x-request-id"])
    assert len(ids) == 4
    assert all(len(i) == 16 for i in ids)
    r = client.get("/valves", headers={"X-Request-ID": "trace-42.a_b"})
    assert r.headers["x-request-id"] == "trace-42.a_b"
    r = client.get("/valves", headers={"X-Request-ID": "bad id;x"})
    assert r.headers["x-request-id"] != "bad id;x"
    # a refusal of the limits carries one too
    r = client.post(
        "/service-life",
        content=b"{" + b" " * 70_000 + b"}",
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 413
    assert len(r.headers["x-request-id"]) == 16


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_the_access_line_has_the_id_and_no_secret(make_client, caplog):
    client = make_client(access_log=True, api_keys="ops:admin:TOPSECRET")
    with caplog.at_level(logging.INFO, logger="valve_life.access"):
        r = client.get(
            "/valves?api_key=TOPSECRET&limit=5",
            headers={"X-Request-ID": "req-1"},
        )
        client.get("/valves", params={"token": "TOPSECRET", "x": "Bearer TOPSECRET"})
    assert r.status_code in (200, 422)
    lines = [rec for rec in caplog.records if rec.name == "valve_life.access"]
    assert len(lines) == 2
    assert lines[0].request_id == "req-1"
    assert "api_key=***" in lines[0].getMessage()
    assert "limit=5" in lines[0].getMessage()
    assert all("TOPSECRET" not in rec.getMessage() for rec in caplog.records)
    assert "TOPSECRET" not in caplog.text


def test_redact_query():
    assert redact_query("api_key=S3&limit=5") == "api_key=***&limit=5"
    assert redact_query("access_token=a&Password=b&q=c") == (
        "access_token=***&Password=***&q=c"
    )
    assert redact_query("x=Bearer%20abc") == "x=***"
    assert redact_query("") == ""


def test_json_log_lines_carry_the_request_id():
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(JsonFormatter())
    handler.addFilter(RequestIdFilter())
    logger = logging.getLogger("valve_life.test_json")
    logger.addHandler(handler)
    logger.propagate = False
    logger.setLevel(logging.INFO)
    try:
        token = request_id_var.set("abc123")
        try:
            logger.warning("disk %s", "full")
        finally:
            request_id_var.reset(token)

        def other() -> None:
            logger.info("no request here")

        t = threading.Thread(target=other)
        t.start()
        t.join()
    finally:
        logger.removeHandler(handler)
    first, second = (json.loads(line) for line in stream.getvalue().splitlines())
    assert first["message"] == "disk full"
    assert (first["level"], first["request_id"]) == ("WARNING", "abc123")
    assert first["logger"] == "valve_life.test_json"
    assert second["request_id"] == "-"


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_health_is_warming_until_the_tables_are_in(client):
    state = client.app.state.service
    assert client.get("/health").status_code == 200
    state.warm.clear()
    r = client.get("/health")
    assert r.status_code == 503
    body = r.json()
    assert (body["status"], body["error"]) == ("warming", "ServiceWarming")
    assert body["fields"] == []
    assert client.get("/health/live").status_code == 200
    state.warm.set()
    assert client.get("/health").status_code == 200


def test_metrics_of_several_worker_processes_add_up(tmp_path):
    """prometheus-client's multi-process mode, as `serve --workers N` sets it up:
    each worker counts into the shared directory, any worker's scrape sums them."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "PROMETHEUS_MULTIPROC_DIR": str(tmp_path)}
    count = (
        "import sys\n"
        "from app.core.metrics import Metrics\n"
        "m = Metrics(lambda: {})\n"
        "for _ in range(int(sys.argv[1])):\n"
        "    m.requests.labels('GET', '/valves', '200').inc()\n"
        "    m.latency.labels('GET', '/valves').observe(0.02)\n"
    )
    for n in (3, 4):
        subprocess.run([sys.executable, "-c", count, str(n)], env=env, check=True)
    scrape = (
        "from app.core.metrics import Metrics\n"
        "print(Metrics(lambda: {}).exposition().decode())\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", scrape],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    f = _families(out)
    key = (("method", "GET"), ("route", "/valves"), ("status", "200"))
    assert f["valve_life_requests_total"][key] == 7
    assert f["valve_life_request_duration_seconds_count"][key[:2]] == 7
