"""A valve type's erosion-factor population (fleet learning) and its switch."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import AdminActor, StateDep, TypeId, roles_doc
from app.records import population as service
from app.schemas.errors import error_responses
from app.schemas.population import ErosionFactorPublic, ErosionFactorSwitch

router = APIRouter(prefix="/valve-types", tags=["valve types"])


@router.get(
    "/{type_id}/erosion-factor",
    response_model=ErosionFactorPublic,
    summary="The type's erosion-factor population (fleet learning)",
    responses=error_responses(404, 422),
)
def erosion_factor(state: StateDep, type_id: str = TypeId) -> Any:
    """Median and log-sigma of the erosion-rate factor over the type's valves,
    fitted from every valve with consistent measurements when one is written or
    voided (not on this read), with 90 % intervals, the valves and measurements
    used, when it was updated, whether it is the prior of the type's valves now
    (``enabled``) and its revision."""
    with state.db.read() as session:
        return service.population_public(session, type_id)


@router.patch(
    "/{type_id}/erosion-factor",
    response_model=ErosionFactorPublic,
    summary="Switch the type's fleet prior on or off",
    openapi_extra=roles_doc("admin"),
    responses=error_responses(401, 403, 404, 422),
)
def switch(
    body: ErosionFactorSwitch, state: StateDep, who: AdminActor, type_id: str = TypeId
) -> Any:
    """``{"enabled": true}``: the fitted population is the factor prior of every
    valve of the type (``basis.prior = "fleet"``); ``false``: the model's default;
    ``null``: the default rule (on once 5 valves inform it). Audited; every
    answer of the type's valves follows at once (the revision grows)."""
    with state.db.write() as session, session.begin():
        service.set_enabled(session, type_id, body.enabled, who)
    with state.db.read() as session:
        return service.population_public(session, type_id)
