"""Valve types and their failure threshold."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path, Response

from app.api.deps import AdminActor, StateDep, roles_doc
from app.schemas.common import ID_PATTERN
from app.schemas.errors import error_responses
from app.schemas.valve_type import (
    ThresholdPublic,
    ValveTypeCreate,
    ValveTypePublic,
    ValveTypesPublic,
)
from app.services import audit, life
from app.services import valve_types as service

router = APIRouter(prefix="/valve-types", tags=["valve types"])
TypeId = Path(min_length=1, max_length=128, pattern=ID_PATTERN, description="Type id.")


@router.get("", response_model=ValveTypesPublic, summary="List valve types")
def list_types(state: StateDep) -> dict[str, Any]:
    """The seeded presets, then custom types."""
    with state.db.read() as session:
        data = service.list_types(state.types, session)
    return {"data": data, "count": len(data)}


@router.post(
    "",
    response_model=ValveTypePublic,
    status_code=201,
    summary="Create a custom valve type",
    openapi_extra=roles_doc("admin"),
    responses={200: {"model": ValveTypePublic, "description": "Identical re-send."}}
    | error_responses(401, 403, 404, 409, 413, 422),
)
def create_type(
    body: ValveTypeCreate, state: StateDep, response: Response, who: AdminActor
) -> Any:
    """A base type plus parameter overrides (SI). Types are immutable.

    The new type's failure threshold (eq 24) and erosion rate are computed here,
    once (about a second), and stored with it; a parameter set the model cannot
    evaluate is a 422 and nothing is stored."""
    row, created = service.create_type(
        state.db, state.types, body, evaluate=life.evaluate_new_type
    )
    if created:
        with state.db.write() as session, session.begin():
            audit.record(
                session,
                who,
                "valve_type.create",
                "valve_type",
                row.type_id,
                changes=body.model_dump(),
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
    responses=error_responses(404, 422),
)
def threshold(state: StateDep, type_id: str = TypeId) -> Any:
    """Computed once per parameter set (about a second), then cached and stored."""
    with state.db.read() as session:
        return life.threshold_public(state, session, type_id)
