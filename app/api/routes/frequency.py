"""Frequency response of a valve against wear (reads: no key needed)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query

from app.api.deps import StateDep, ValveId
from app.prognosis import frequency
from app.schemas.errors import error_responses
from app.schemas.frequency import FrequencyResponsePublic

router = APIRouter(tags=["life"])


@router.get(
    "/valves/{valve_id}/frequency-response",
    response_model=FrequencyResponsePublic,
    summary="Frequency response (current -> brake pressure) now beside new",
    responses=error_responses(404, 422),
)
def frequency_response(
    state: StateDep,
    valve_id: str = ValveId,
    amplitude_ma: float = Query(
        6.0,
        description=(
            "Sine amplitude about the 30 mA bias, one of the tabulated 1.5, 3, 6 "
            "or 12 mA. [mA]"
        ),
    ),
) -> Any:
    """First-harmonic gain and phase of the brake pressure for a 30 mA ±
    ``amplitude_ma`` sine (the valve settled at 30 mA first), over 1-33 Hz, at
    the valve's estimated clearance (its installed one without oil samples) and
    at its installed clearance, with the -3 dB bandwidth and the -90° frequency
    of each, and both at every tabulated amplitude (``by_amplitude``): the
    figures depend on the amplitude. Read from the valve type's frequency tables
    (computed once per type and amplitude by simulation, interpolated in
    clearance)."""
    with state.db.read() as session:
        return frequency.valve_frequency_response(
            state, session, valve_id, amplitude_ma
        )
