"""Request dependencies as ``Annotated`` aliases (as the FastAPI template's)."""

from __future__ import annotations

import uuid
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Annotated, Any, TypeVar

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.core.config import Settings
from app.core.db import Database
from app.core.errors import Forbidden, Unauthorized
from app.core.security import ROLES, authenticate
from app.records import path_ids as path_id_service
from app.records.state import ServiceState
from app.schemas.common import ID_PATTERN


async def get_state(request: Request) -> ServiceState:
    """The application's service state (database, caches)."""
    state: ServiceState = request.app.state.service
    return state


StateDep = Annotated[ServiceState, Depends(get_state)]


T = TypeVar("T")


async def run_batch(state: ServiceState, read_and_store: Callable[[], T]) -> T:
    """``read_and_store()`` in the thread pool, holding one of the worker's batch
    slots (:meth:`ServiceState.batch_slot`) while the batch is parsed and stored."""

    def held() -> T:
        with state.batch_slot():
            return read_and_store()

    return await run_in_threadpool(held)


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


@dataclass(frozen=True, slots=True)
class Actor:
    """Who makes a write: the key's name and roles, and the request id.

    Without configured keys the service runs open and the actor is ``open``
    with every role.
    """

    name: str
    roles: frozenset[str]
    request_id: str

    def allows(self, role: str) -> bool:
        """Whether the actor may do what ``role`` may (admin: everything)."""
        return role in self.roles or "admin" in self.roles


OPEN_ROLES = frozenset(ROLES)


def _request_id(request: Request) -> str:
    given = request.headers.get("x-request-id", "")
    if given and len(given) <= 128 and given.isprintable():
        return given
    return uuid.uuid4().hex


def actor_of(request: Request, settings: Settings) -> Actor:
    """The request's actor (401 without a valid key when keys are configured)."""
    cached = getattr(request.state, "actor", None)
    if isinstance(cached, Actor):
        return cached
    rid = _request_id(request)
    if not settings.api_keys:
        actor = Actor("open", OPEN_ROLES, rid)
    else:
        header = request.headers.get("authorization", "")
        scheme, _, token = header.partition(" ")
        if scheme.lower() != "bearer" or not token.strip():
            raise Unauthorized(
                "This write needs 'Authorization: Bearer <key>' with a key from "
                "VALVE_LIFE_API_KEYS."
            )
        key = authenticate(header, settings)
        if key is None:
            raise Unauthorized("The bearer key is not valid for this service.")
        actor = Actor(key.name, key.roles, rid)
    request.state.actor = actor
    return actor


def require(*roles: str) -> Any:
    """A dependency: the actor, who must hold one of ``roles`` (else a 403 naming
    the role needed; admin holds every role)."""

    async def dependency(
        request: Request,
        settings: SettingsDep,
        _documented: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
    ) -> Actor:
        actor = actor_of(request, settings)
        if not any(actor.allows(r) for r in roles):
            needed = " or ".join(repr(r) for r in roles)
            raise Forbidden(
                f"Key {actor.name!r} has roles {sorted(actor.roles)}; this write "
                f"needs the {needed} role (or 'admin')."
            )
        return actor

    return dependency


def roles_doc(*roles: str) -> dict[str, Any]:
    """OpenAPI extension naming the roles a write needs (``x-required-roles``)."""
    return {
        "x-required-roles": [*roles, "admin"] if "admin" not in roles else ["admin"]
    }


async def require_writer(
    request: Request,
    settings: SettingsDep,
    _documented: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
) -> None:
    """Check the bearer key of a write (no-op when no keys are configured)."""
    actor_of(request, settings)


WriterDep = Depends(require_writer)

LabActor = Annotated[Actor, Depends(require("lab"))]
ShopActor = Annotated[Actor, Depends(require("shop"))]
RecordsActor = Annotated[Actor, Depends(require("records"))]
AdminActor = Annotated[Actor, Depends(require("admin"))]
VoidActor = Annotated[Actor, Depends(require("lab", "shop"))]


async def path_ids(request: Request, state: StateDep) -> None:
    """Every route's valve id and registration in the path, normalised like
    body identifiers (:func:`app.records.path_ids.normalise_path_ids`)."""
    params = request.scope.get("path_params")
    if params and any(name in params for name in path_id_service.PATH_IDS):
        await run_in_threadpool(path_id_service.normalise_path_ids, state.db, params)


PATH_IDS = Depends(path_ids)
"""An application dependency: run before any route reads its path parameters."""


# Path parameters shared by the routers (one definition, one OpenAPI wording).
ValveId = Path(
    min_length=1, max_length=128, pattern=ID_PATTERN, description="Valve id."
)
TypeId = Path(min_length=1, max_length=128, pattern=ID_PATTERN, description="Type id.")
