"""Pure computations on a valve type (reads: no key needed)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import StateDep
from app.prognosis import simulation
from app.schemas.errors import error_responses
from app.schemas.simulation import (
    PressureCurrentPublic,
    PressureCurrentRequest,
    StepResponsePublic,
    StepResponseRequest,
)

router = APIRouter(prefix="/simulations", tags=["simulations"])


@router.post(
    "/step-response",
    response_model=StepResponsePublic,
    summary="Simulate the pulse response at a clearance",
    responses=error_responses(404, 413, 422),
)
def step_response(body: StepResponseRequest, state: StateDep) -> Any:
    """Brake pressure, flapper offset and spool displacement, with the metrics,
    for a pulse from rest or from a held ``initial_current_ma`` (up or down)."""
    with state.db.read() as session:
        vt = state.types.resolve(session, body.valve_type)
    return simulation.step_response(
        state,
        vt,
        clearance_um=body.clearance_um,
        current_ma=body.current_ma,
        pulse_width_s=body.pulse_width_s,
        duration_s=body.duration_s,
        points=body.points,
        initial_current_ma=body.initial_current_ma,
    )


@router.post(
    "/pressure-current",
    response_model=PressureCurrentPublic,
    summary="Static pressure-current characteristic",
    responses=error_responses(404, 413, 422),
)
def pressure_current(body: PressureCurrentRequest, state: StateDep) -> Any:
    """Rising and falling branches, dead zone, hysteresis, linearity."""
    with state.db.read() as session:
        vt = state.types.resolve(session, body.valve_type)
    return simulation.pressure_current(
        state,
        vt,
        clearance_um=body.clearance_um,
        max_current_ma=body.max_current_ma,
        points=body.points,
    )
