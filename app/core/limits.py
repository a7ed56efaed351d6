"""Request limits as pure ASGI middleware, checked before the application runs.

In the order a request meets them:

1. more than ``max_headers`` headers: 431 (their total size is bounded earlier,
   by the HTTP parser: see :mod:`app.core.protocol`);
2. on a write route (one that declares the bearer scheme), when keys are set:
   the key is checked from the headers alone, before any byte of the body is
   read (401), so a keyless upload costs nothing;
3. a ``POST`` to a write route must say its body is JSON or CSV (415): a browser
   sends ``text/plain``, a form type or nothing from another site without asking
   first (a CORS preflight), and this service never answers a preflight;
4. a keyless request with a body (the calculators) is one of at most
   ``max_keyless_receiving`` receiving at once (else 503), and, when
   ``keyless_rate_per_minute`` is set, within its client's rate (else 429);
5. the body: larger than ``max_body_bytes`` (``keyless_max_body_bytes`` for a
   keyless request) is a 413, whether or not the client sent ``Content-Length``
   (a declared length over the limit is refused before anything is read, a
   chunked or lying body as soon as the count passes it); not complete within
   ``body_timeout_s`` (``keyless_body_timeout_s``) is a 408 and the connection
   is closed. The body is spooled (in memory up to ``SPOOL_BYTES``, then in a
   temporary file) until it is complete and then replayed to the application,
   so the application never sees a partial body and a large batch costs its
   reader's memory, not its size (:func:`body_file`);
6. only a request whose body is in counts against ``max_concurrent_requests``
   (503 with ``Retry-After`` beyond it, except the health probes, which always
   answer): clients still sending a body never hold the slots that reads and
   keyed writes need;
7. a write waits for one of ``max_concurrent_writes`` writer slots, at most
   ``write_wait_s`` (then 503), so waiting writers never hold every worker thread
   and reads always find one.
"""

from __future__ import annotations

import asyncio
import json
import re
import tempfile
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import IO, Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.config import Settings
from app.core.errors import envelope
from app.core.security import authenticate

EXEMPT_PATHS = frozenset({"/health", "/health/live", "/metrics"})
BODY_FILE_KEY = "valve_life.body_file"
"""Scope key of the spooled request body (:func:`body_file`)."""
SPOOL_BYTES = 256 * 1024
"""A body larger than this is spooled to a temporary file, not held in memory."""
BODY_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
WRITE_CONTENT_TYPES = frozenset({"application/json", "text/csv", "application/csv"})


def is_write_content_type(header: str) -> bool:
    """Whether a ``Content-Type`` is one a write accepts (JSON or CSV)."""
    media = header.split(";")[0].strip().lower()
    return media in WRITE_CONTENT_TYPES or (
        media.startswith("application/") and media.endswith("+json")
    )


class WriteRoutes:
    """Which requests are writes: the operations that declare the bearer scheme.

    Read from the application's OpenAPI document on first use (the document
    marks every write with ``security``, as tests/reliability/test_abuse.py
    checks), so a new write route is covered without being listed anywhere.

    Parameters
    ----------
    openapi : callable
        Returns the application's OpenAPI document.
    """

    def __init__(self, openapi: Callable[[], dict[str, Any]]) -> None:
        self._openapi = openapi
        self._writes: dict[str, list[re.Pattern[str]]] | None = None

    def _build(self) -> dict[str, list[re.Pattern[str]]]:
        writes: dict[str, list[re.Pattern[str]]] = {}
        for template, operations in self._openapi().get("paths", {}).items():
            pattern = re.compile(re.sub(r"\\\{[^}]*\\\}", "[^/]+", re.escape(template)))
            for method, operation in operations.items():
                if isinstance(operation, dict) and operation.get("security"):
                    writes.setdefault(method.upper(), []).append(pattern)
        return writes

    def __call__(self, scope: Scope) -> bool:
        """Whether ``scope`` is a request to a write route."""
        if scope["method"] not in BODY_METHODS:
            return False
        if self._writes is None:
            self._writes = self._build()
        path = scope["path"]
        return any(p.fullmatch(path) for p in self._writes.get(scope["method"], ()))


class RequestLimitMiddleware:
    """The limits above, from the settings.

    Parameters
    ----------
    app : ASGI application
        The wrapped application.
    settings : Settings
        The limits.
    is_write : callable
        ``is_write(scope)``: whether the request is a write (:class:`WriteRoutes`).
    """

    def __init__(
        self, app: ASGIApp, settings: Settings, is_write: Callable[[Scope], bool]
    ) -> None:
        self.app = app
        self.settings = settings
        self.is_write = is_write
        self.in_progress = 0
        self.keyless_receiving = 0
        self._writers: asyncio.Semaphore | None = None
        self._rate = ClientRate(settings.keyless_rate_per_minute)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        s = self.settings
        if len(scope.get("headers", ())) > s.max_headers:
            await send_error(
                send,
                431,
                "RequestHeaderFieldsTooLarge",
                f"The request has more than {s.max_headers} headers.",
            )
            return
        if scope["path"] in EXEMPT_PATHS:
            await self.app(scope, receive, send)
            return
        write = self.is_write(scope)
        if write and s.api_keys:
            if authenticate(_header(scope, b"authorization"), s) is None:
                await send_error(
                    send,
                    401,
                    "Unauthorized",
                    "This write needs 'Authorization: Bearer <key>' with a valid key "
                    "from VALVE_LIFE_API_KEYS.",
                    [(b"www-authenticate", b"Bearer")],
                )
                return
        if write and scope["method"] == "POST":
            content_type = _header(scope, b"content-type") or ""
            if not is_write_content_type(content_type):
                await send_error(
                    send,
                    415,
                    "UnsupportedMediaType",
                    f"Content-Type {content_type!r} is not accepted for a write: send "
                    "application/json (or text/csv for a batch).",
                )
                return
        if scope["method"] not in BODY_METHODS:
            await self._admitted(scope, receive, send, write)
            return
        if write:
            spooled = await self._read_body(
                scope, receive, send, s.max_body_bytes, s.body_timeout_s
            )
        else:
            if self.keyless_receiving >= s.max_keyless_receiving:
                await self._unavailable(
                    send,
                    f"{s.max_keyless_receiving} requests without a key are sending "
                    "their body; retry shortly.",
                )
                return
            if not self._rate.allow(_client(scope)):
                await send_error(
                    send,
                    429,
                    "TooManyRequests",
                    f"More than {s.keyless_rate_per_minute} requests without a key "
                    "from this client in a minute; retry later.",
                    [(b"retry-after", str(self._rate.retry_after_s).encode())],
                )
                return
            self.keyless_receiving += 1
            try:
                spooled = await self._read_body(
                    scope,
                    receive,
                    send,
                    min(s.keyless_max_body_bytes, s.max_body_bytes),
                    min(s.keyless_body_timeout_s, s.body_timeout_s),
                )
            finally:
                self.keyless_receiving -= 1
        if spooled is None:
            return
        try:
            scope[BODY_FILE_KEY] = spooled
            await self._admitted(scope, _replay(spooled, receive), send, write)
        finally:
            spooled.close()

    async def _admitted(
        self, scope: Scope, receive: Receive, send: Send, write: bool
    ) -> None:
        """Run a request whose body is in, within the request and writer limits."""
        s = self.settings
        if self.in_progress >= s.max_concurrent_requests:
            await self._unavailable(
                send,
                f"The service is at its limit of {s.max_concurrent_requests} "
                "requests in progress; retry shortly.",
            )
            return
        self.in_progress += 1
        try:
            if not write:
                await self.app(scope, receive, send)
                return
            if self._writers is None:
                self._writers = asyncio.Semaphore(s.max_concurrent_writes)
            try:
                await asyncio.wait_for(self._writers.acquire(), timeout=s.write_wait_s)
            except TimeoutError:
                await self._unavailable(
                    send,
                    f"{s.max_concurrent_writes} writes are in progress and this one "
                    f"waited {s.write_wait_s:g} s; retry shortly.",
                )
                return
            try:
                await self.app(scope, receive, send)
            finally:
                self._writers.release()
        finally:
            self.in_progress -= 1

    async def _read_body(
        self,
        scope: Scope,
        receive: Receive,
        send: Send,
        limit: int,
        timeout_s: float,
    ) -> IO[bytes] | None:
        """The whole body, spooled and rewound, or None when an error was sent
        (or the client left)."""
        declared = _content_length(scope)
        if declared == -1:
            await send_error(send, 400, "BadRequest", "Content-Length is not a number.")
            return None
        if declared is not None and declared > limit:
            await self._too_large(send, limit)
            return None
        spooled: IO[bytes] = tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES)
        total = 0
        deadline = time.monotonic() + timeout_s
        complete = False
        try:
            while True:
                try:
                    message = await asyncio.wait_for(
                        receive(), timeout=max(0.0, deadline - time.monotonic())
                    )
                except TimeoutError:
                    await send_error(
                        send,
                        408,
                        "RequestTimeout",
                        f"The request body did not arrive within {timeout_s:g} s.",
                    )
                    return None
                if message["type"] == "http.disconnect":
                    return None
                body = message.get("body", b"")
                total += len(body)
                if total > limit:
                    await self._too_large(send, limit)
                    return None
                if body:
                    spooled.write(body)
                if not message.get("more_body", False):
                    spooled.seek(0)
                    complete = True
                    return spooled
        finally:
            if not complete:
                spooled.close()

    async def _too_large(self, send: Send, limit: int) -> None:
        hint = (
            "split it into smaller batches."
            if limit == self.settings.max_body_bytes
            else "a request without a key (a calculator) has a small body."
        )
        await send_error(
            send,
            413,
            "PayloadTooLarge",
            f"The request body is larger than {limit} bytes; {hint}",
        )

    async def _unavailable(self, send: Send, detail: str) -> None:
        retry = str(self.settings.retry_after_s).encode()
        await send_error(
            send, 503, "ServiceUnavailable", detail, [(b"retry-after", retry)]
        )


REPLAY_CHUNK_BYTES = 64 * 1024


def _replay(spooled: IO[bytes], receive: Receive) -> Receive:
    """The spooled body as ``http.request`` messages, then the client's."""
    done = False
    position = 0

    async def replay() -> Message:
        nonlocal done, position
        if not done:
            spooled.seek(position)
            chunk = spooled.read(REPLAY_CHUNK_BYTES)
            position += len(chunk)
            more = len(chunk) == REPLAY_CHUNK_BYTES and spooled.read(1) != b""
            done = not more
            return {"type": "http.request", "body": chunk, "more_body": more}
        return await receive()

    return replay


def body_file(scope: Scope) -> IO[bytes] | None:
    """The request's whole body as a binary file rewound to its start (spooled by
    :class:`RequestLimitMiddleware`), or None outside it.

    A batch route reads it as a stream (:mod:`app.records.batch_stream`), so a
    16 MiB upload never becomes a 16 MiB string and a list of every row."""
    found: IO[bytes] | None = scope.get(BODY_FILE_KEY)
    if found is not None:
        found.seek(0)
    return found


class ClientRate:
    """Requests per minute per client address: a token bucket each (burst: the
    rate), in a bounded table (the least recently seen clients leave first).

    Parameters
    ----------
    per_minute : int
        The rate; 0: no limit.
    max_clients : int
        Clients remembered at once.
    """

    def __init__(self, per_minute: int, max_clients: int = 10_000) -> None:
        self.per_minute = per_minute
        self.max_clients = max_clients
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()

    @property
    def retry_after_s(self) -> int:
        """Seconds until a client at its limit has a token again."""
        return max(1, round(60.0 / max(self.per_minute, 1)))

    def allow(self, client: str, now: float | None = None) -> bool:
        """Take a token of ``client``'s bucket; False when it has none."""
        if self.per_minute <= 0:
            return True
        now = time.monotonic() if now is None else now
        tokens, last = self._buckets.pop(client, (float(self.per_minute), now))
        refill = (now - last) * self.per_minute / 60.0
        tokens = min(float(self.per_minute), tokens + refill)
        allowed = tokens >= 1.0
        self._buckets[client] = (tokens - 1.0 if allowed else tokens, now)
        while len(self._buckets) > self.max_clients:
            self._buckets.popitem(last=False)
        return allowed


def _client(scope: Scope) -> str:
    client = scope.get("client")
    return str(client[0]) if client else "-"


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return bytes(value).decode("latin-1")
    return None


def _content_length(scope: Scope) -> int | None:
    value = _header(scope, b"content-length")
    if value is None:
        return None
    try:
        n = int(value)
    except ValueError:
        return -1
    return n if n >= 0 else -1


async def send_error(
    send: Send,
    status: int,
    error: str,
    detail: str,
    headers: list[tuple[bytes, bytes]] | None = None,
) -> None:
    """Send the error envelope and close the connection."""
    payload: Any = envelope(error, detail)
    body = json.dumps(payload).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
                *(headers or []),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


CHUNK_BYTES = 64 * 1024


class ChunkedResponseMiddleware:
    """Send a large response body in slices of ``CHUNK_BYTES``.

    The server writes a slice, and waits (transport flow control) while the
    client does not read; so a client that never reads holds one slice of copied
    bytes, not a copy of the whole answer. The slices are views of the one body
    (which the answer caches share between requests).

    Parameters
    ----------
    app : ASGI application
        The wrapped application.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_chunked(message: Message) -> None:
            body = message.get("body", b"")
            if message["type"] != "http.response.body" or len(body) <= CHUNK_BYTES:
                await send(message)
                return
            more = message.get("more_body", False)
            view = memoryview(body)
            for start in range(0, len(view), CHUNK_BYTES):
                last = start + CHUNK_BYTES >= len(view)
                await send(
                    {
                        "type": "http.response.body",
                        "body": view[start : start + CHUNK_BYTES],
                        "more_body": more or not last,
                    }
                )

        await self.app(scope, receive, send_chunked)
