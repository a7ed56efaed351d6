"""Liveness and readiness probes."""

from __future__ import annotations

import anyio
import anyio.to_thread
from fastapi import APIRouter
from fastapi.responses import JSONResponse

from app.api.deps import StateDep
from app.core.errors import envelope
from app.records import health as health_service
from app.schemas.errors import ErrorEnvelope
from app.schemas.health import Health, Live

router = APIRouter(tags=["health"])


@router.get("/health/live", response_model=Live, summary="Liveness (no I/O)")
async def live() -> dict[str, str]:
    """Answers as long as the process serves requests; touches nothing."""
    return {"status": "ok"}


@router.get(
    "/health",
    response_model=Health,
    summary="Readiness: the database answers",
    responses={
        503: {
            "model": ErrorEnvelope,
            "description": "Database unavailable, or warming up at start "
            '(`"status": "warming"`).',
        }
    },
)
async def health(state: StateDep) -> object:
    """The start-up tables are loaded, the database file (and its -wal and -shm)
    is the one opened, writable, with free space, its schema did not move, and
    the database answers ``SELECT 1`` (without taking the write lock).

    The check runs in a thread of its own small pool, so it answers even when
    every request thread is busy."""
    if state.health_limiter is None:
        state.health_limiter = anyio.CapacityLimiter(2)
    problem = await anyio.to_thread.run_sync(
        health_service.problem,
        state.db,
        state.settings.min_free_disk_bytes,
        limiter=state.health_limiter,
    )
    retry = {"Retry-After": str(state.settings.retry_after_s)}
    if problem is not None:
        return JSONResponse(
            envelope("DatabaseUnavailable", f"The database cannot serve: {problem}."),
            status_code=503,
            headers=retry,
        )
    if not state.warm.is_set():
        return JSONResponse(
            envelope(
                "ServiceWarming",
                "The service is loading the valve types' tables at start-up; it "
                "answers once they are in (/health/live says the process runs).",
            )
            | {"status": "warming"},
            status_code=503,
            headers=retry,
        )
    return health_service.report(state)
