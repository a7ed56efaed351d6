"""The application factory."""

from __future__ import annotations

import functools
import gc
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import anyio.to_thread
from fastapi import FastAPI
from sqlalchemy.exc import SQLAlchemyError

import app as app_package
from app.api.routes import health, life, simulations, valve_types, valves
from app.api.routes import plots as plot_routes
from app.api.routes import ui as ui_routes
from app.core.config import Settings, get_settings
from app.core.db import Database, make_engine
from app.core.errors import add_exception_handlers
from app.core.limits import BodyLimitMiddleware
from app.services import life as life_service
from app.services.state import ServiceState
from app.services.warm import warm_up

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
        )
    )
    state = ServiceState(settings, db)
    state.types.evaluate = functools.partial(
        life_service.type_tables,
        n_calibration=settings.type_calibration_draws,
        n_unit=settings.type_unit_draws,
    )

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.threads
        # a type left computing by a process that died is taken over (in the
        # background; its lease must have expired)
        try:
            state.types.recover()
        except SQLAlchemyError as exc:
            logger.warning("could not look for valve types to recover: %s", exc)
        if settings.warm_up:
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

    application = FastAPI(
        title="valve-life",
        version=app_package.__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    application.state.service = state
    add_exception_handlers(application)
    application.include_router(health.router)
    application.include_router(valve_types.router)
    application.include_router(valves.router)
    application.include_router(life.router)
    application.include_router(simulations.router)
    application.include_router(plot_routes.router)
    application.include_router(ui_routes.router)
    application.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    _add_batch_schema(application)
    return application


def _add_batch_schema(application: FastAPI) -> None:
    """Put the models of the hand-parsed batch body into the OpenAPI components."""
    from pydantic.json_schema import models_json_schema

    from app.api.routes.valves import BATCH_MODELS

    original = application.openapi

    def openapi() -> dict[str, Any]:
        if application.openapi_schema is not None:
            return application.openapi_schema
        schema = original()
        _, defs = models_json_schema(
            [(m, "validation") for m in BATCH_MODELS],
            ref_template="#/components/schemas/{model}",
        )
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for name, value in defs.get("$defs", {}).items():
            components.setdefault(name, value)
        application.openapi_schema = schema
        return schema

    application.openapi = openapi  # type: ignore[method-assign]
