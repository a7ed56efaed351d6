"""Hostile clients against a live ``valve-life serve``: endless headers, slow
bodies, keyless uploads, clients that never read.

Memory is the server process's resident set (psutil), compared with the same
process idle; bounds are the issue's (50 MB, 100 MB). The server runs one worker
(``uvicorn.run`` in the serve process itself).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

import httpx
import psutil

from tests.reliability.clients import seed_history
from tests.reliability.conftest import API_KEY

MB = 1024 * 1024
# The background preset warm-up only costs start-up CPU here.
NO_WARM_UP = {"VALVE_LIFE_WARM_UP": "false"}


def _rss(server: Any) -> float:
    return float(psutil.Process(server.proc.pid).memory_info().rss) / MB


def _connect(server: Any, rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket()
    if rcvbuf is not None:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", server.port))
    s.settimeout(10)
    return s


def _read_all(s: socket.socket) -> bytes:
    out = b""
    while True:
        try:
            chunk = s.recv(65536)
        except (ConnectionResetError, TimeoutError):
            return out
        if not chunk:
            return out
        out += chunk


def test_endless_and_numerous_headers_get_431_and_memory_stays(
    live_server: Callable[..., Any], fresh_db: Callable[[str], str]
) -> None:
    server = live_server(fresh_db("sqlite"), env=NO_WARM_UP)
    idle = _rss(server)
    s = _connect(server)
    s.sendall(b"GET /valves HTTP/1.1\r\nHost: x\r\n")
    sent = 0
    try:
        while sent < 256 * MB:  # the red team's client sent gigabytes
            s.sendall(b"X-Pad: " + b"a" * 8000 + b"\r\n")
            sent += 8009
    except OSError:
        pass  # the server closed the connection
    answer = _read_all(s)
    s.close()
    assert answer.startswith(b"HTTP/1.1 431 "), answer[:200]
    assert sent < 4 * MB, "the server kept reading headers"
    assert _rss(server) - idle < 50, (idle, _rss(server))
    # Many small headers (under the size limit, over the count) are a 431 too.
    many = {f"X-H{i}": "1" for i in range(150)}
    r = httpx.get(server.url + "/valves", headers=many)
    assert r.status_code == 431, r.text
    assert r.json()["error"] == "RequestHeaderFieldsTooLarge"
    assert httpx.get(server.url + "/health").status_code == 200


def test_half_sent_body_and_headers_are_dropped_after_their_timeouts(
    live_server: Callable[..., Any], fresh_db: Callable[[str], str]
) -> None:
    server = live_server(
        fresh_db("sqlite"),
        env={
            **NO_WARM_UP,
            "VALVE_LIFE_BODY_TIMEOUT_S": "2",
            "VALVE_LIFE_HEADER_TIMEOUT_S": "1",
            "VALVE_LIFE_MAX_CONCURRENT_REQUESTS": "2",
        },
    )
    bodies = []
    for _ in range(2):
        body = _connect(server)
        body.sendall(
            b"POST /valves HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Authorization: Bearer " + API_KEY.encode() + b"\r\n"
            b'Content-Length: 1000\r\n\r\n{"valve_id": '
        )
        bodies.append(body)
    time.sleep(0.3)
    # Two clients still sending their bodies (as many as the limit of requests in
    # progress) hold no slot: only a request whose body is in counts against
    # max_concurrent_requests (docs/service.md "Running it in production"), so a
    # read is answered at once, and so are the health probes.
    read = httpx.get(server.url + "/valves")
    assert read.status_code == 200, read.text
    assert read.json()["count"] == 0
    assert httpx.get(server.url + "/health/live").status_code == 200
    assert httpx.get(server.url + "/health").status_code == 200
    body = bodies[0]
    headers = _connect(server)
    headers.sendall(b"GET /valves HTTP/1.1\r\nHost: x\r\nX-Slow: ")
    idle = _connect(server)  # sends nothing at all
    answer = _read_all(body)  # returns when the server closes (10 s at most)
    assert answer.startswith(b"HTTP/1.1 408 "), answer[:200]
    assert b"RequestTimeout" in answer
    assert _read_all(headers) == b""  # closed without an answer
    assert _read_all(idle) == b""
    assert _read_all(bodies[1]).startswith(b"HTTP/1.1 408 ")
    for s in (*bodies, headers, idle):
        s.close()
    assert httpx.get(server.url + "/valves/V-1").status_code == 404


def test_keyless_uploads_and_clients_that_never_read_hold_no_memory(
    live_server: Callable[..., Any],
    fresh_db: Callable[[str], str],
    figures: Callable[[str], None],
) -> None:
    url = fresh_db("sqlite")
    seed_history(url, "BIG", 30_000)
    server = live_server(url, env=NO_WARM_UP)
    first = httpx.get(server.url + "/valves/BIG/clearance", timeout=120)
    assert first.status_code == 200, first.text
    size = len(first.content)
    assert size > 3 * MB  # 40 copies would be 150 MB
    idle = _rss(server)
    uploads = []
    for _ in range(40):
        s = _connect(server)
        s.sendall(
            b"POST /oil-samples/batch HTTP/1.1\r\nHost: x\r\n"
            b"Content-Type: application/json\r\nContent-Length: 16000000\r\n\r\n"
            + b" "
            * 65536
        )
        uploads.append(s)
    readers = []
    for _ in range(40):
        s = _connect(server, rcvbuf=4096)
        s.sendall(b"GET /valves/BIG/clearance HTTP/1.1\r\nHost: x\r\n\r\n")
        readers.append(s)
    time.sleep(3)  # the server has answered what it will answer
    peak = _rss(server)
    statuses = [_read_all(s)[:12] for s in uploads]
    assert all(st == b"HTTP/1.1 401" for st in statuses), set(statuses)
    live = httpx.get(server.url + "/health", timeout=10)
    assert live.status_code == 200
    figures(
        f"hostile: 40 keyless uploads + 40 non-readers of a {size / MB:.1f} MB "
        f"answer: RSS {idle:.0f} -> {peak:.0f} MB"
    )
    assert peak - idle < 100, (idle, peak)
    # A reader that does read gets the whole answer (however long the 40
    # answers take on a busy machine: no 10 s socket timeout here)
    readers[0].settimeout(120)
    got = _read_all(readers[0])
    assert got.startswith(b"HTTP/1.1 200 ")
    assert len(got) > size
    for s in uploads + readers:
        s.close()
