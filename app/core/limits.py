"""Request limits as pure ASGI middleware, checked before the application runs.

In the order a request meets them:

1. more than ``max_headers`` headers: 431 (their total size is bounded earlier,
   by the HTTP parser: see :mod:`app.core.protocol`);
2. more than ``max_concurrent_requests`` requests in progress: 503 with
   ``Retry-After``, except the health probes, which always answer;
3. on a write route (one that declares the bearer scheme), when keys are set:
   the key is checked from the headers alone, before any byte of the body is
   read (401), so a keyless upload costs nothing;
4. a ``POST`` to a write route must say its body is JSON or CSV (415): a browser
   sends ``text/plain``, a form type or nothing from another site without asking
   first (a CORS preflight), and this service never answers a preflight;
5. the body: larger than ``max_body_bytes`` is a 413, whether or not the client
   sent ``Content-Length`` (a declared length over the limit is refused before
   anything is read, a chunked or lying body as soon as the count passes it);
   not complete within ``body_timeout_s`` is a 408 and the connection is closed.
   The body is held until it is complete and then replayed to the application,
   so the application never sees a partial body;
6. a write waits for one of ``max_concurrent_writes`` writer slots, at most
   ``write_wait_s`` (then 503), so waiting writers never hold every worker thread
   and reads always find one.
"""

from __future__ import annotations

import asyncio
import json
import re
import time
from collections.abc import Callable
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.config import Settings
from app.core.errors import envelope
from app.core.security import authenticate

EXEMPT_PATHS = frozenset({"/health", "/health/live"})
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
        self._writers: asyncio.Semaphore | None = None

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
        if self.in_progress >= s.max_concurrent_requests:
            await self._unavailable(
                send,
                f"The service is at its limit of {s.max_concurrent_requests} "
                "requests in progress; retry shortly.",
            )
            return
        self.in_progress += 1
        try:
            await self._limited(scope, receive, send)
        finally:
            self.in_progress -= 1

    async def _limited(self, scope: Scope, receive: Receive, send: Send) -> None:
        s = self.settings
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
        if scope["method"] in BODY_METHODS:
            body = await self._read_body(scope, receive, send)
            if body is None:
                return
            receive = _replay(body, receive)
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

    async def _read_body(self, scope: Scope, receive: Receive, send: Send) -> Any:
        """The whole body, or None when an error was sent (or the client left)."""
        s = self.settings
        declared = _content_length(scope)
        if declared == -1:
            await send_error(send, 400, "BadRequest", "Content-Length is not a number.")
            return None
        if declared is not None and declared > s.max_body_bytes:
            await self._too_large(send)
            return None
        chunks: list[bytes] = []
        total = 0
        deadline = time.monotonic() + s.body_timeout_s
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
                    f"The request body did not arrive within {s.body_timeout_s:g} s.",
                )
                return None
            if message["type"] == "http.disconnect":
                return None
            body = message.get("body", b"")
            total += len(body)
            if total > s.max_body_bytes:
                await self._too_large(send)
                return None
            chunks.append(body)
            if not message.get("more_body", False):
                return b"".join(chunks)

    async def _too_large(self, send: Send) -> None:
        await send_error(
            send,
            413,
            "PayloadTooLarge",
            f"The request body is larger than {self.settings.max_body_bytes} bytes; "
            "split it into smaller batches.",
        )

    async def _unavailable(self, send: Send, detail: str) -> None:
        retry = str(self.settings.retry_after_s).encode()
        await send_error(
            send, 503, "ServiceUnavailable", detail, [(b"retry-after", retry)]
        )


def _replay(whole: bytes, receive: Receive) -> Receive:
    replayed = False

    async def replay() -> Message:
        nonlocal replayed
        if not replayed:
            replayed = True
            return {"type": "http.request", "body": whole, "more_body": False}
        return await receive()

    return replay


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
