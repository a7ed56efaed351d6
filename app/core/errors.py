"""One error envelope for every 4xx and 5xx response.

Every error body is ``{"error": "<ClassName>", "detail": "<what to fix>", "fields":
[{"loc": [...], "msg": "..."}]}``. ``fields`` lists the offending inputs where
validation failed (for a batch, ``loc`` starts with the item's index) and is empty
otherwise. A 500 says only that something went wrong and logs the traceback on the
server; it never shows a traceback, a path or an exception message to the client.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

logger = logging.getLogger("valve_life")

FieldError = dict[str, Any]


def field_error(loc: Sequence[str | int], msg: str) -> FieldError:
    """One entry of ``fields``."""
    return {"loc": list(loc), "msg": msg}


class AppError(Exception):
    """Base class of every error the service reports to a client.

    Parameters
    ----------
    detail : str
        What a maintenance engineer needs to know to fix the request.
    fields : sequence of dict, optional
        ``{"loc", "msg"}`` entries naming the offending inputs.
    """

    status_code = 400

    def __init__(self, detail: str, fields: Sequence[FieldError] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.fields = list(fields or [])

    @property
    def error(self) -> str:
        """The envelope's ``error``: the class name."""
        return type(self).__name__


class NotFound(AppError):
    """Something named in the path does not exist (404)."""

    status_code = 404


class ValveNotFound(NotFound):
    """The valve does not exist."""


class ValveTypeNotFound(NotFound):
    """The valve type does not exist."""


class Conflict(AppError):
    """The request contradicts what is stored (409)."""

    status_code = 409


class SampleConflict(Conflict):
    """An oil sample contradicts a stored (or another sent) sample."""


class ValveConflict(Conflict):
    """A valve already exists with other content, or its counter would go back."""


class ValveTypeConflict(Conflict):
    """A valve type already exists with other content."""


class NoSamples(Conflict):
    """The answer needs at least one oil sample and the valve has none."""


class UnprocessableInput(AppError):
    """Well-formed input with invalid values (422)."""

    status_code = 422


class UnsupportedMediaType(AppError):
    """A body in a format the route does not take (415)."""

    status_code = 415


class Unauthorized(AppError):
    """A write without a valid bearer key (401)."""

    status_code = 401


class Forbidden(AppError):
    """A write the key's roles do not allow (403, naming the role needed)."""

    status_code = 403


class NotFoundRecord(NotFound):
    """An unknown aircraft, sample, installation or other record (404)."""


class RecordConflict(Conflict):
    """A record write that contradicts the stored records (409)."""


class PayloadTooLarge(AppError):
    """A request body or batch over the configured limit (413)."""

    status_code = 413


class TypeNotReady(AppError):
    """The valve's type is still computing its tables (503, ``Retry-After``)."""

    status_code = 503

    def __init__(
        self,
        detail: str,
        fields: Sequence[FieldError] | None = None,
        retry_after_s: int = 5,
    ) -> None:
        super().__init__(detail, fields)
        self.headers = {"Retry-After": str(retry_after_s)}


class BatchesBusy(AppError):
    """Every batch slot of this worker stayed taken for the configured wait (503,
    ``Retry-After``): the batch was not read; send it again."""

    status_code = 503

    def __init__(self, detail: str, retry_after_s: int) -> None:
        super().__init__(detail)
        self.headers = {"Retry-After": str(retry_after_s)}


class InternalServerError(AppError):
    """An unexpected failure (500); the details are in the server log."""

    status_code = 500


def envelope(
    error: str, detail: str, fields: Sequence[FieldError] = ()
) -> dict[str, Any]:
    """The error body."""
    return {"error": error, "detail": detail, "fields": list(fields)}


def error_response(exc: AppError) -> JSONResponse:
    """The JSON response for ``exc``."""
    headers = {"WWW-Authenticate": "Bearer"} if exc.status_code == 401 else None
    extra = getattr(exc, "headers", None)
    if extra:
        headers = {**(headers or {}), **extra}
    return JSONResponse(
        envelope(exc.error, exc.detail, exc.fields),
        status_code=exc.status_code,
        headers=headers,
    )


_HTTP_NAMES = {
    400: "BadRequest",
    401: "Unauthorized",
    403: "Forbidden",
    404: "NotFound",
    405: "MethodNotAllowed",
    406: "NotAcceptable",
    413: "PayloadTooLarge",
    415: "UnsupportedMediaType",
    422: "UnprocessableInput",
}


def _loc(raw: Sequence[Any]) -> list[str | int]:
    loc = [p if isinstance(p, int) else str(p) for p in raw]
    if loc and loc[0] == "body":
        loc = loc[1:]
        # A batch: the item's index comes first.
        if len(loc) >= 2 and loc[0] == "samples" and isinstance(loc[1], int):
            loc = loc[1:]
    return loc


def validation_fields(errors: Sequence[Any]) -> list[FieldError]:
    """``fields`` entries from pydantic/FastAPI validation errors."""
    out = []
    for err in errors:
        msg = str(err.get("msg", "invalid"))
        out.append(field_error(_loc(err.get("loc", ())), msg))
    return out


def validation_detail(fields: Sequence[FieldError]) -> str:
    """A one-line summary of invalid fields."""
    parts = []
    for f in fields[:5]:
        where = ".".join(str(p) for p in f["loc"]) or "body"
        parts.append(f"{where}: {f['msg']}")
    more = f" (and {len(fields) - 5} more)" if len(fields) > 5 else ""
    n = len(fields)
    return f"{n} invalid input{'s' if n != 1 else ''}: " + "; ".join(parts) + more


_METHODS = {"get", "put", "post", "delete", "options", "head", "patch", "trace"}


def _allowed_methods(request: Request) -> str | None:
    """The methods the OpenAPI document gives for the request's path."""
    path = request.url.path
    for template, operations in request.app.openapi().get("paths", {}).items():
        pattern = re.sub(r"\\\{[^}]*\\\}", "[^/]+", re.escape(template))
        if re.fullmatch(pattern, path):
            return ", ".join(sorted(m.upper() for m in operations if m in _METHODS))
    return None


def add_exception_handlers(app: FastAPI) -> None:
    """Install the handlers that turn every error into the envelope."""

    @app.exception_handler(AppError)
    def _app_error(_request: Request, exc: AppError) -> JSONResponse:
        return error_response(exc)

    @app.exception_handler(RequestValidationError)
    def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        fields = validation_fields(exc.errors())
        return JSONResponse(
            envelope("UnprocessableInput", validation_detail(fields), fields),
            status_code=422,
        )

    @app.exception_handler(StarletteHTTPException)
    def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        name = _HTTP_NAMES.get(exc.status_code, "HTTPError")
        detail = exc.detail if isinstance(exc.detail, str) else name
        if exc.status_code == 404 and detail == "Not Found":
            detail = "No such path; see /docs for the API."
        if exc.status_code == 400 and detail == "There was an error parsing the body":
            # A body that is not JSON text (e.g. not UTF-8) is invalid input, as
            # FastAPI's own json_invalid error is: 422, the documented status.
            fields = [field_error(["body"], "not a JSON document (or not UTF-8)")]
            return JSONResponse(
                envelope("UnprocessableInput", validation_detail(fields), fields),
                status_code=422,
            )
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            # Starlette lists only the methods of the first matching route; Allow
            # must list every method of the resource (RFC 9110 section 15.5.6).
            allowed = _allowed_methods(request)
            if allowed:
                headers["Allow"] = allowed
        return JSONResponse(
            envelope(name, detail),
            status_code=exc.status_code,
            headers=headers or None,
        )

    @app.exception_handler(Exception)
    def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        return unexpected_response(request, exc)


def unexpected_response(request: Request, exc: Exception) -> JSONResponse:
    logger.error(
        "unhandled error on %s %s", request.method, request.url.path, exc_info=exc
    )
    return JSONResponse(
        envelope(
            "InternalServerError",
            "The service failed to answer this request; the error is logged on "
            "the server. Retry later or report it.",
        ),
        status_code=500,
    )
