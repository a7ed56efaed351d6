"""Keyless work is bounded: small bodies, a short body time, and requests still
sending a body never hold the slots reads and keyed writes need."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import pytest

from app.core.config import Settings
from app.core.limits import ClientRate, RequestLimitMiddleware, body_file


async def _app(scope: Any, receive: Any, send: Any) -> None:
    """Answers 200 with the body length (read to its end)."""
    total = 0
    while True:
        message = await receive()
        total += len(message.get("body", b""))
        if not message.get("more_body", False):
            break
    spooled = body_file(scope)
    size = None if spooled is None else len(spooled.read())
    body = json.dumps({"received": total, "spooled": size}).encode()
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": body})


def _scope(method: str, path: str, headers: list[tuple[bytes, bytes]] | None = None):
    return {
        "type": "http",
        "method": method,
        "path": path,
        "headers": headers or [],
        "client": ("10.0.0.7", 5555),
    }


class Call:
    """One request through the middleware, its body fed on demand."""

    def __init__(self, middleware: Any, scope: dict[str, Any]) -> None:
        self.messages: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self.sent: list[dict[str, Any]] = []
        self.task = asyncio.ensure_future(middleware(scope, self._receive, self._send))

    async def _receive(self) -> dict[str, Any]:
        return await self.messages.get()

    async def _send(self, message: dict[str, Any]) -> None:
        self.sent.append(message)

    def feed(self, body: bytes, more: bool) -> None:
        self.messages.put_nowait(
            {"type": "http.request", "body": body, "more_body": more}
        )

    @property
    def status(self) -> int | None:
        starts = [m for m in self.sent if m["type"] == "http.response.start"]
        return starts[0]["status"] if starts else None

    def json(self) -> Any:
        return json.loads(b"".join(m.get("body", b"") for m in self.sent[1:]))


def _middleware(**overrides: Any) -> RequestLimitMiddleware:
    settings = Settings(
        database_url="sqlite:///unused.db",
        api_keys="writer:admin:SECRET",
        max_concurrent_requests=2,
        max_keyless_receiving=4,
        **overrides,
    )
    return RequestLimitMiddleware(
        _app, settings, is_write=lambda scope: scope["path"] == "/valves"
    )


def test_slow_keyless_bodies_leave_reads_and_keyed_writes_their_slots():
    async def run() -> None:
        mw = _middleware()
        slow = [Call(mw, _scope("POST", "/service-life")) for _ in range(4)]
        for c in slow:
            c.feed(b"{", more=True)  # one byte, then nothing
        await asyncio.sleep(0)
        # four keyless bodies in receipt, more than max_concurrent_requests=2
        assert mw.keyless_receiving == 4
        assert mw.in_progress == 0
        read = Call(mw, _scope("GET", "/valves/BV-1"))
        read.feed(b"", more=False)
        await read.task
        assert read.status == 200
        write = Call(
            mw,
            _scope(
                "POST",
                "/valves",
                [
                    (b"authorization", b"Bearer SECRET"),
                    (b"content-type", b"application/json"),
                ],
            ),
        )
        write.feed(b'{"valve_id": "BV-1"}', more=False)
        await write.task
        assert write.status == 200
        assert write.json() == {"received": 20, "spooled": 20}
        # the fifth keyless body is refused at once: its pool is full
        fifth = Call(mw, _scope("POST", "/erosion-rate"))
        await fifth.task
        assert fifth.status == 503
        for c in slow:
            c.feed(b"}", more=False)
        await asyncio.gather(*(c.task for c in slow))
        assert [c.status for c in slow] == [200] * 4
        assert [c.json()["received"] for c in slow] == [2] * 4
        assert (mw.in_progress, mw.keyless_receiving) == (0, 0)

    asyncio.run(run())


def test_requests_whose_body_is_in_are_held_to_the_limit_with_retry_after():
    async def run() -> None:
        mw = _middleware()
        # two reads admitted (no body to wait for) whose application is still
        # reading: the limit of max_concurrent_requests=2
        held = [Call(mw, _scope("GET", "/valves/BV-1")) for _ in range(2)]
        await asyncio.sleep(0)
        assert mw.in_progress == 2
        busy = Call(mw, _scope("GET", "/valves/BV-2"))
        await busy.task
        assert busy.status == 503
        headers = dict(busy.sent[0]["headers"])
        assert headers[b"retry-after"].isdigit()
        assert "2 requests in progress" in busy.json()["detail"]
        for c in held:
            c.feed(b"", more=False)
        await asyncio.gather(*(c.task for c in held))
        assert [c.status for c in held] == [200, 200]
        assert mw.in_progress == 0

    asyncio.run(run())


def test_a_keyless_body_is_capped_small_and_a_keyed_one_is_not():
    async def run() -> None:
        mw = _middleware(keyless_max_body_bytes=1000)
        big = Call(
            mw, _scope("POST", "/simulations/step", [(b"content-length", b"1001")])
        )
        await big.task
        assert big.status == 413
        assert "1000 bytes" in big.json()["detail"]
        chunked = Call(mw, _scope("POST", "/service-life"))
        chunked.feed(b"x" * 600, more=True)
        chunked.feed(b"x" * 600, more=True)
        await chunked.task
        assert chunked.status == 413
        keyed = Call(
            mw,
            _scope(
                "POST",
                "/valves",
                [(b"authorization", b"Bearer SECRET"), (b"content-type", b"text/csv")],
            ),
        )
        for _ in range(40):
            keyed.feed(b"y" * 10_000, more=True)  # spooled to a file past 256 KiB
        keyed.feed(b"", more=False)
        await keyed.task
        assert keyed.status == 200
        assert keyed.json() == {"received": 400_000, "spooled": 400_000}

    asyncio.run(run())


def test_a_keyless_body_has_a_short_time_to_arrive():
    async def run() -> None:
        mw = _middleware(keyless_body_timeout_s=0.05, body_timeout_s=30.0)
        slow = Call(mw, _scope("POST", "/service-life"))
        slow.feed(b"{", more=True)
        await slow.task  # ends by itself: the keyless timeout, not the 30 s one
        assert slow.status == 408
        assert "0.05 s" in slow.json()["detail"]
        assert mw.keyless_receiving == 0

    asyncio.run(run())


def test_the_keyless_rate_per_client_when_set():
    rate = ClientRate(per_minute=3)
    assert [rate.allow("a", now=0.0) for _ in range(4)] == [True, True, True, False]
    assert rate.allow("b", now=0.0)  # per client
    assert not rate.allow("a", now=10.0)  # 0.5 token back after 10 s
    assert rate.allow("a", now=20.0)  # one token after 20 s
    assert rate.retry_after_s == 20
    assert all(ClientRate(0).allow("a", now=0.0) for _ in range(100))
    small = ClientRate(per_minute=1, max_clients=2)
    for client in ("a", "b", "c"):
        small.allow(client, now=0.0)
    assert small.allow("a", now=0.0)  # 'a' was forgotten first


def test_the_keyless_rate_answers_429_with_retry_after():
    async def run() -> None:
        mw = _middleware(keyless_rate_per_minute=2)
        statuses = []
        for _ in range(3):
            c = Call(mw, _scope("POST", "/service-life"))
            c.feed(b"{}", more=False)
            await c.task
            statuses.append(c.status)
        assert statuses == [200, 200, 429]
        start = next(m for m in c.sent if m["type"] == "http.response.start")
        assert (b"retry-after", b"30") in start["headers"]

    asyncio.run(run())


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_the_calculators_answer_through_the_limits(client):
    r = client.post("/service-life", json={})
    assert r.status_code == 200, r.text
    assert r.json()["service_life_flight_cycles"] == 15091
    r = client.post(
        "/service-life",
        content=b"{" + b" " * 70_000 + b"}",
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 413
