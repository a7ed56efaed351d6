"""Valve types and their failure threshold."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response

from app.api.deps import AdminActor, StateDep, TypeId, roles_doc
from app.prognosis import thresholds
from app.records import valve_types as service
from app.schemas.errors import error_responses
from app.schemas.valve_type import (
    ThresholdPublic,
    ValveTypeCreate,
    ValveTypePublic,
    ValveTypesPublic,
)

router = APIRouter(prefix="/valve-types", tags=["valve types"])


@router.get("", response_model=ValveTypesPublic, summary="List valve types")
def list_types(state: StateDep) -> dict[str, Any]:
    """The seeded presets, then custom types."""
    with state.db.read() as session:
        data = service.list_types(state.types, session)
    return {"data": data, "count": len(data)}


@router.post(
    "",
    response_model=ValveTypePublic,
    status_code=202,
    summary="Create a custom valve type",
    openapi_extra=roles_doc("admin"),
    responses={200: {"model": ValveTypePublic, "description": "Identical re-send."}}
    | error_responses(401, 403, 404, 409, 413, 422),
)
def create_type(
    body: ValveTypeCreate, state: StateDep, response: Response, who: AdminActor
) -> Any:
    """A base type plus parameter overrides (SI). Types are immutable.

    Answers 202 with ``status: "computing"``: the new type's tables (the eq 24
    threshold distribution, the erosion rate) are computed in the background (up
    to a minute) and stored with it; ``GET /valve-types/{type_id}`` then shows
    ``ready``, or ``failed`` with ``status_reason``. Until it is ready, its
    valves' computed answers are a 503 with ``Retry-After``. The quick checks run
    first (about a second): overrides that are not parameters or out of their
    range, and a parameter set the model cannot evaluate or that cannot be
    healthy when new, are a 422 and nothing is stored. A type with a fixed
    threshold (``wear.failure_threshold``) is ``ready`` at once. An identical
    re-send is a 200 with the type's current status."""
    row, created = service.create_type(
        state.db, state.types, body, evaluate=thresholds.evaluate_new_type, who=who
    )
    if not created:
        response.status_code = 200
    with state.db.read() as session:
        return service.get_type(state.types, session, row.type_id)


@router.get(
    "/{type_id}",
    response_model=ValveTypePublic,
    summary="One valve type",
    responses=error_responses(404, 422),
)
def get_type(state: StateDep, type_id: str = TypeId) -> Any:
    """Every parameter in SI, and the threshold if computed."""
    with state.db.read() as session:
        return service.get_type(state.types, session, type_id)


@router.get(
    "/{type_id}/threshold",
    response_model=ThresholdPublic,
    summary="Failure threshold (eq 24)",
    responses=error_responses(404, 422, 503),
)
def threshold(state: StateDep, type_id: str = TypeId) -> Any:
    """Computed once per parameter set (about a second), then cached and stored."""
    with state.db.read() as session:
        return thresholds.threshold_public(state, session, type_id)
