"""Request ids and log lines: every answer and every log line of a request carry
its id; secrets in a query string never reach a log; JSON lines on request.

- The id is the client's ``X-Request-ID`` when it is a short token (1-64 of
  ``A-Z a-z 0-9 . _ -``), else a new random one; it is sent back as
  ``X-Request-ID`` on every answer (errors and refusals included) and set in a
  context variable, which :class:`RequestIdFilter` adds to every log record made
  while the request runs (in its threads too: they copy the context).
- The access line (logger ``valve_life.access``, one per request when
  ``valve-life serve --access-log``) is written here, not by uvicorn, so it has
  the id and a query string with its secret values replaced by ``***``
  (:func:`redact_query`).
- :class:`JsonFormatter` writes one JSON object a line (``time``, ``level``,
  ``logger``, ``message``, ``request_id``); ``VALVE_LIFE_REQUEST_LOG_FORMAT=json``
  turns it on for ``valve-life serve`` (:func:`log_config`).
"""

from __future__ import annotations

import contextvars
import json
import logging
import re
import secrets
import time
from datetime import UTC, datetime
from typing import Any
from urllib.parse import parse_qsl, quote

from starlette.types import ASGIApp, Message, Receive, Scope, Send

REQUEST_ID_HEADER = b"x-request-id"
_VALID_ID = re.compile(r"^[A-Za-z0-9._-]{1,64}$")
SECRET_NAMES = re.compile(
    r"(key|token|secret|password|passwd|auth|bearer|credential|signature|session)",
    re.IGNORECASE,
)
"""Query parameter names whose values are secrets (api_key, access_token, ...)."""

request_id_var: contextvars.ContextVar[str] = contextvars.ContextVar(
    "valve_life_request_id", default="-"
)


def new_request_id() -> str:
    """A fresh random id (16 hex digits)."""
    return secrets.token_hex(8)


def redact_query(query: str) -> str:
    """``query`` with the values of secret-named parameters as ``***``.

    Examples
    --------
    >>> redact_query("api_key=S3&limit=5")
    'api_key=***&limit=5'
    """
    if not query:
        return ""
    parts = []
    for name, value in parse_qsl(query, keep_blank_values=True):
        shown = "***" if SECRET_NAMES.search(name) or _looks_secret(value) else value
        parts.append(f"{quote(name, safe='')}={quote(shown, safe='*')}")
    return "&".join(parts)


def _looks_secret(value: str) -> bool:
    return value.lower().startswith("bearer ")


class RequestIdFilter(logging.Filter):
    """Adds ``request_id`` (the running request's, else ``-``) to each record."""

    def filter(self, record: logging.LogRecord) -> bool:
        record.request_id = request_id_var.get()
        return True


class JsonFormatter(logging.Formatter):
    """One JSON object per log line."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
            "request_id": getattr(record, "request_id", request_id_var.get()),
        }
        for name in ("method", "path", "status", "duration_ms", "client"):
            if hasattr(record, name):
                out[name] = getattr(record, name)
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info)
        return json.dumps(out, ensure_ascii=False)


TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s [%(request_id)s] %(message)s"


def log_config(fmt: str) -> dict[str, Any]:
    """The ``logging.config`` dictionary of ``valve-life serve`` (uvicorn's
    ``log_config``): text or JSON lines, each with its request id."""
    formatter: dict[str, Any] = (
        {"()": "app.core.request_log.JsonFormatter"}
        if fmt == "json"
        else {"format": TEXT_FORMAT}
    )
    handler = {
        "class": "logging.StreamHandler",
        "stream": "ext://sys.stderr",
        "formatter": "default",
        "filters": ["request_id"],
    }
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "filters": {"request_id": {"()": "app.core.request_log.RequestIdFilter"}},
        "formatters": {"default": formatter},
        "handlers": {"default": handler},
        "loggers": {
            name: {"handlers": ["default"], "level": "INFO", "propagate": False}
            for name in ("uvicorn", "uvicorn.error", "valve_life")
        }
        | {"uvicorn.access": {"handlers": [], "propagate": False}},
    }


def install_filter() -> None:
    """Make every ``valve_life`` record carry its request id (for handlers the
    process already has, such as a test's log capture)."""
    logger = logging.getLogger("valve_life")
    if not any(isinstance(f, RequestIdFilter) for f in logger.filters):
        logger.addFilter(RequestIdFilter())
    access = logging.getLogger("valve_life.access")
    if not any(isinstance(f, RequestIdFilter) for f in access.filters):
        access.addFilter(RequestIdFilter())


class RequestIdMiddleware:
    """Gives each request its id (header, context, log) and writes its access
    line when ``access_log`` is set.

    Parameters
    ----------
    app : ASGI application
        The wrapped application.
    access_log : bool
        Write one ``valve_life.access`` line per request.
    """

    def __init__(self, app: ASGIApp, access_log: bool = False) -> None:
        self.app = app
        self.access_log = access_log
        self.logger = logging.getLogger("valve_life.access")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = next(
            (
                bytes(v).decode("latin-1")
                for k, v in scope["headers"]
                if k == REQUEST_ID_HEADER
            ),
            None,
        )
        rid = (
            given if given is not None and _VALID_ID.match(given) else new_request_id()
        )
        token = request_id_var.set(rid)
        status = 500
        started = time.perf_counter()

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                headers = [
                    (k, v)
                    for k, v in message.get("headers", [])
                    if k != REQUEST_ID_HEADER
                ]
                headers.append((REQUEST_ID_HEADER, rid.encode()))
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            if self.access_log:
                query = redact_query(
                    bytes(scope.get("query_string", b"")).decode("latin-1")
                )
                path = scope["path"] + (f"?{query}" if query else "")
                client = scope.get("client")
                ms = round((time.perf_counter() - started) * 1000.0, 1)
                self.logger.info(
                    '%s "%s %s" %d %.1f ms',
                    client[0] if client else "-",
                    scope["method"],
                    path,
                    status,
                    ms,
                    extra={
                        "method": scope["method"],
                        "path": path,
                        "status": status,
                        "duration_ms": ms,
                        "client": client[0] if client else None,
                    },
                )
            request_id_var.reset(token)


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return bytes(value).decode("latin-1")
    return None
