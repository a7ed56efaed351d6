"""The HTTP/1.1 protocol ``valve-life serve`` runs: uvicorn's h11 one, bounded.

uvicorn's httptools parser buffers request headers without a limit (one client
sending endless headers grew a server to 3 GB); its h11 parser refuses a request
line plus headers larger than ``h11_max_incomplete_event_size``. This subclass
answers that case with a 431 (h11's hint) instead of uvicorn's generic 400, and
closes a connection that has not sent complete headers within
``header_timeout_s`` (a new connection that sends nothing, or a slow trickle of
header bytes), which uvicorn's keep-alive timeout does not cover. The limits come
from :func:`app.core.config.get_settings` (the serve command sets them in the
environment of every worker).
"""

from __future__ import annotations

import asyncio
from typing import Any

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

from app.core.config import get_settings


class BoundedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with a 431 and a header timeout."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.header_timeout_s = get_settings().header_timeout_s
        self._header_timer: asyncio.TimerHandle | None = None
        self._error_hint = 400
        next_event = self.conn.next_event

        def recording_next_event() -> Any:
            try:
                return next_event()
            except h11.RemoteProtocolError as exc:
                self._error_hint = exc.error_status_hint
                raise

        self.conn.next_event = recording_next_event  # type: ignore[method-assign]

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_header_timer()

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        self._arm_header_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_header_timer()
        super().connection_lost(exc)

    def _arm_header_timer(self) -> None:
        waiting = self.conn.their_state is h11.IDLE and not self.transport.is_closing()
        if not waiting:
            self._cancel_header_timer()
        elif self._header_timer is None and self.conn.our_state is h11.IDLE:
            self._header_timer = self.loop.call_later(
                self.header_timeout_s, self._header_timeout
            )

    def _cancel_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
            self.transport.close()

    def send_400_response(self, msg: str) -> None:
        if self._error_hint != 431:
            super().send_400_response(msg)
            return
        self.logger.warning("request headers over the size limit: 431")
        body = b"Request headers too large."
        self.transport.write(
            b"HTTP/1.1 431 Request Header Fields Too Large\r\n"
            b"content-type: text/plain; charset=utf-8\r\n"
            b"content-length: " + str(len(body)).encode() + b"\r\n"
            b"connection: close\r\n\r\n" + body
        )
        self.transport.close()
