"""Clearance, remaining life, simulated response, fleet, and the calculators."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path, Query, Response

from app.api.deps import StateDep
from app.schemas.common import ID_PATTERN
from app.schemas.errors import error_responses
from app.schemas.life import (
    ClearancePublic,
    ErosionRatePublic,
    ErosionRateRequest,
    FleetPublic,
    RemainingLifePublic,
    Scenario,
    ServiceLifePublic,
    ServiceLifeRequest,
)
from app.schemas.simulation import StepResponsePublic
from app.services import life, simulation

router = APIRouter(tags=["life"])
ValveId = Path(
    min_length=1, max_length=128, pattern=ID_PATTERN, description="Valve id."
)
AtCycles = Query(
    default=None,
    ge=0,
    le=1_000_000_000,
    description=(
        "Flight-cycle count to answer at (default: the valve's latest known "
        "counter, its flight_cycles or its last sample, whichever is larger)."
    ),
)


@router.get(
    "/valves/{valve_id}/clearance",
    response_model=ClearancePublic,
    summary="Nozzle-flapper clearance from the oil-sample history",
    responses=error_responses(404, 409, 422),
)
def clearance(
    state: StateDep,
    valve_id: str = ValveId,
    at_flight_cycles: int | None = AtCycles,
) -> Any:
    """Erosion integrated exactly over the samples, with the ledger per interval
    and Monte Carlo quantiles. 409 when the valve has no samples."""
    data = life.clearance_json(state, valve_id, at_flight_cycles=at_flight_cycles)
    return Response(content=data, media_type="application/json")


@router.get(
    "/valves/{valve_id}/remaining-life",
    response_model=RemainingLifePublic,
    summary="Remaining flight cycles to the failure threshold",
    responses=error_responses(404, 409, 422),
)
def remaining_life(
    state: StateDep,
    valve_id: str = ValveId,
    scenario: Scenario = Query(
        default="hold",
        description=(
            "hold: the last level persists; schedule: the paper's, one level worse "
            "every 5000 cycles after the last sample."
        ),
    ),
    at_flight_cycles: int | None = AtCycles,
) -> Any:
    """Deterministic answer plus p05/p50/p95. 409 when the valve has no samples."""
    data = life.remaining_life_json(
        state, valve_id, scenario=scenario, at_flight_cycles=at_flight_cycles
    )
    return Response(content=data, media_type="application/json")


@router.get(
    "/valves/{valve_id}/simulated-response",
    response_model=StepResponsePublic,
    summary="Simulated pulse response at the valve's current clearance",
    responses=error_responses(404, 422),
)
def simulated_response(
    state: StateDep,
    valve_id: str = ValveId,
    current_ma: float = Query(
        default=60.0, ge=0.0, le=200.0, allow_inf_nan=False, description="[mA]"
    ),
    pulse_width_s: float = Query(
        default=0.2, ge=1e-4, le=10.0, allow_inf_nan=False, description="[s]"
    ),
    duration_s: float = Query(
        default=0.4, ge=1e-4, le=10.0, allow_inf_nan=False, description="[s]"
    ),
    points: int = Query(default=401, ge=2, le=20_000, description="Output samples."),
) -> Any:
    """The clearance is the valve's estimate now (its initial one without samples)."""
    vt, clearance_um = life.current_state(state, None, valve_id)
    return simulation.step_response(
        state,
        vt,
        clearance_um=clearance_um,
        current_ma=current_ma,
        pulse_width_s=pulse_width_s,
        duration_s=duration_s,
        points=points,
    )


@router.get(
    "/fleet/remaining-life",
    response_model=FleetPublic,
    summary="Valves ranked by remaining flight cycles",
    responses=error_responses(422),
)
def fleet(
    state: StateDep,
    below_flight_cycles: int | None = Query(
        default=None, ge=0, le=2_000_000_000, description="Only valves with fewer left."
    ),
    limit: int = Query(default=100, ge=1, le=10_000),
    scenario: Scenario = Query(default="hold"),
) -> Any:
    """Fewest remaining cycles first; valves without samples are counted apart."""
    with state.db.read() as session:
        return life.fleet(
            state,
            session,
            scenario=scenario,
            below_flight_cycles=below_flight_cycles,
            limit=limit,
        )


@router.post(
    "/service-life",
    response_model=ServiceLifePublic,
    summary="The paper's service-life calculator (eqs 25-27, Table 4)",
    responses=error_responses(404, 413, 422),
)
def service_life(state: StateDep, body: ServiceLifeRequest | None = None) -> Any:
    """Every field optional; the defaults are Table 4's case (15091 cycles)."""
    with state.db.read() as session:
        return life.service_life(state, session, body or ServiceLifeRequest())


@router.post(
    "/erosion-rate",
    response_model=ErosionRatePublic,
    summary="Erosion rate at a distance and level",
    responses=error_responses(404, 413, 422),
)
def erosion_rate(state: StateDep, body: ErosionRateRequest) -> Any:
    """The calibrated curve (or the type's own), doubled per level."""
    with state.db.read() as session:
        return life.erosion_rate(state, session, body)
