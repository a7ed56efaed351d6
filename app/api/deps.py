"""Request dependencies as ``Annotated`` aliases (as the FastAPI template's)."""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.db import Database
from app.core.errors import Unauthorized
from app.services.state import ServiceState


async def get_state(request: Request) -> ServiceState:
    """The application's service state (database, caches)."""
    state: ServiceState = request.app.state.service
    return state


StateDep = Annotated[ServiceState, Depends(get_state)]


async def get_settings_dep(state: StateDep) -> Settings:
    """The application's settings."""
    return state.settings


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]


async def get_db(state: StateDep) -> Database:
    """The application's database."""
    return state.db


DatabaseDep = Annotated[Database, Depends(get_db)]


async def get_read_session(db: DatabaseDep) -> AsyncIterator[Session]:
    """A read session, closed after the request.

    An async generator on purpose: its setup and teardown run on the event loop,
    so closing a session never waits for a worker thread. (A sync generator's
    teardown needs a pool thread; with every thread waiting for a connection held
    by a finished request, that deadlocks.) Routes of this package open their
    session inside the route instead (``with state.db.read()``), which returns
    the connection before the response is sent.
    """
    session = db.read()
    try:
        yield session
    finally:
        session.close()


ReadSessionDep = Annotated[Session, Depends(get_read_session)]


# Declares the bearer scheme in the OpenAPI document (securitySchemes, and
# "security" on every write), so clients and fuzzers know writes need a key; the
# check itself is below (auto_error=False: our 401 and envelope, not FastAPI's).
BEARER = HTTPBearer(
    auto_error=False,
    scheme_name="bearer",
    description="A key from VALVE_LIFE_API_KEYS; writes only, when keys are set.",
)


async def require_writer(
    request: Request,
    settings: SettingsDep,
    _documented: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
) -> None:
    """Check the bearer key of a write (no-op when no keys are configured)."""
    keys = settings.api_keys
    if not keys:
        return
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token:
        raise Unauthorized(
            "This write needs 'Authorization: Bearer <key>' with a key from "
            "VALVE_LIFE_API_KEYS."
        )
    given = token.strip().encode()
    if not any(hmac.compare_digest(given, k.encode()) for k in keys):
        raise Unauthorized("The bearer key is not valid for this service.")


WriterDep = Depends(require_writer)
