"""The application factory."""

from __future__ import annotations

import functools
import gc
import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import anyio.to_thread
from fastapi import FastAPI
from fastapi_offline import FastAPIOffline
from sqlalchemy import event
from sqlalchemy.exc import SQLAlchemyError

import app as app_package
from app.api.deps import PATH_IDS
from app.api.routes import frequency as frequency_routes
from app.api.routes import health, life, records, simulations, valve_types, valves
from app.api.routes import measurements as measurement_routes
from app.api.routes import plots as plot_routes
from app.api.routes import population as population_routes
from app.api.routes import ui as ui_routes
from app.api.strict_query import STRICT_QUERY
from app.core.config import Settings, get_settings
from app.core.db import Database, make_engine
from app.core.errors import add_exception_handlers
from app.core.limits import (
    ChunkedResponseMiddleware,
    RequestLimitMiddleware,
    WriteRoutes,
)
from app.core.metrics import Metrics, MetricsMiddleware
from app.core.request_log import RequestIdMiddleware, install_filter
from app.core.storage import add_storage_fault_handler
from app.prognosis import thresholds
from app.prognosis.warm import warm_up
from app.records.state import ServiceState

logger = logging.getLogger("valve_life")

DESCRIPTION = """\
Wear-out prediction for the nozzle-flapper pressure servo valve of an aircraft brake,
from each valve's own oil-contamination history.

Field names carry their unit (`clearance_um`, `brake_pressure_mpa`, `flight_cycles`).
Reads are open; writes need `Authorization: Bearer <key>` when the service has keys.
Every error body is `{"error", "detail", "fields": [{"loc", "msg"}]}`.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the FastAPI application.

    Parameters
    ----------
    settings : Settings, optional
        Default: from ``VALVE_LIFE_*`` environment variables.

    Notes
    -----
    The database schema is not created here: run ``valve-life db upgrade`` (or
    ``valve-life serve``, which migrates first).
    """
    settings = settings or get_settings()
    db = Database(
        make_engine(
            settings.database_url,
            busy_timeout_ms=settings.sqlite_busy_timeout_ms,
            pool_size=settings.db_pool_size,
            lock_timeout_ms=settings.pg_lock_timeout_ms,
            statement_timeout_ms=settings.pg_statement_timeout_ms,
        )
    )
    state = ServiceState(settings, db)
    metrics = Metrics(state.gauges)
    event.listen(
        db.engine,
        "handle_error",
        lambda context: metrics.database_error(context.original_exception),
    )
    install_filter()
    state.types.evaluate = functools.partial(
        thresholds.type_tables,
        n_calibration=settings.type_calibration_draws,
        n_unit=settings.type_unit_draws,
        n_measurement_units=settings.type_measurement_units,
    )

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.threads
        # Build what pydantic builds lazily (every route's dependants, the OpenAPI
        # document the write-route table reads) now, one app at a time: apps in one
        # process (the tests' clients) share the routes' parameter objects, and
        # pydantic's schema building on them is not thread-safe.
        with _SCHEMA_BUILD_LOCK:
            await _build_routes(_app)
            _app.openapi()
        # a type left computing by a process that died is taken over (in the
        # background; its lease must have expired)
        try:
            state.types.recover()
        except SQLAlchemyError as exc:
            logger.warning("could not look for valve types to recover: %s", exc)
        if not settings.warm_up:
            state.warm.set()
        else:
            warm_up(state)
            # A served process: everything imported and built so far lives as long
            # as it does; keep it out of the cyclic GC's scans, so collections stay
            # short under load (p99 latency).
            gc.collect()
            gc.freeze()
        try:
            yield
        finally:
            db.dispose()

    # Swagger UI and ReDoc from the assets fastapi-offline ships (no CDN: /docs
    # and /redoc work on networks that block them).
    application = FastAPIOffline(
        title="valve-life",
        version=app_package.__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        dependencies=[STRICT_QUERY, PATH_IDS],
    )
    application.state.service = state
    add_exception_handlers(application)
    ui_routes.add_page_error_handlers(application)
    add_storage_fault_handler(application, settings.retry_after_s)
    application.include_router(health.router)
    application.include_router(valve_types.router)
    application.include_router(population_routes.router)
    application.include_router(valves.router)
    application.include_router(life.router)
    application.include_router(records.router)
    application.include_router(measurement_routes.router)
    application.include_router(frequency_routes.router)
    application.include_router(simulations.router)
    application.include_router(plot_routes.router)
    application.include_router(ui_routes.router)
    application.add_middleware(ChunkedResponseMiddleware)
    application.add_middleware(
        RequestLimitMiddleware,
        settings=settings,
        is_write=WriteRoutes(lambda: application.openapi()),
    )
    application.add_middleware(MetricsMiddleware, metrics=metrics)
    application.add_middleware(RequestIdMiddleware, access_log=settings.access_log)
    application.state.metrics = metrics
    _add_batch_schema(application)
    return application


_SCHEMA_BUILD_LOCK = threading.Lock()
"""Serialises the start-up schema building of the apps in one process."""


async def _build_routes(application: FastAPI) -> None:
    """Route the path nothing serves once, so FastAPI builds every route's
    dependants now, in one task, and not on the first concurrent requests (the
    app-level dependency makes it build them lazily; several apps in one process
    building them at once race on the shared parameter objects)."""
    from starlette.exceptions import HTTPException

    scope: dict[str, Any] = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "GET",
        "scheme": "http",
        "path": "/.well-known/valve-life-warm-up",
        "raw_path": b"/.well-known/valve-life-warm-up",
        "root_path": "",
        "query_string": b"",
        "headers": [],
        "client": ("127.0.0.1", 0),
        "server": ("127.0.0.1", 80),
        "app": application,
        "state": {},
    }

    async def receive() -> dict[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(_message: dict[str, Any]) -> None:
        return None

    try:
        await application.router(scope, receive, send)
    except HTTPException:
        pass  # the 404 of the path nothing serves


def _add_batch_schema(application: FastAPI) -> None:
    """Put the models of the hand-parsed batch body into the OpenAPI components."""
    from pydantic.json_schema import models_json_schema

    from app.api.routes.measurements import BODY_MODELS as MEASUREMENT_MODELS
    from app.api.routes.records import BODY_MODELS
    from app.api.routes.valves import BATCH_MODELS

    original = application.openapi

    def openapi() -> dict[str, Any]:
        if application.openapi_schema is not None:
            return application.openapi_schema
        schema = original()
        _, defs = models_json_schema(
            [
                (m, "validation")
                for m in (*BATCH_MODELS, *BODY_MODELS, *MEASUREMENT_MODELS)
            ],
            ref_template="#/components/schemas/{model}",
        )
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for name, value in defs.get("$defs", {}).items():
            components.setdefault(name, value)
        _add_limit_responses(schema)
        application.openapi_schema = schema
        return schema

    application.openapi = openapi  # type: ignore[method-assign]


_LIMIT_RESPONSES = {
    "415": "A write whose body is not JSON (or CSV for a batch).",
    "503": (
        "The database cannot serve now (locked, read-only, full, unreachable) or "
        "the service is at its request limit; retry after Retry-After seconds."
    ),
}


def _add_limit_responses(schema: dict[str, Any]) -> None:
    """Document what the request limits answer: 415 on every write (the
    operations with the bearer scheme), 503 everywhere."""
    envelope = {
        "application/json": {"schema": {"$ref": "#/components/schemas/ErrorEnvelope"}}
    }
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            if not isinstance(operation, dict) or "responses" not in operation:
                continue
            codes = ["503"] + (["415"] if operation.get("security") else [])
            for code in codes:
                operation["responses"].setdefault(
                    code, {"description": _LIMIT_RESPONSES[code], "content": envelope}
                )
