"""Clearance, remaining life, simulated response, fleet, and the calculators."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response
from pydantic import StringConstraints

from app.api.deps import StateDep, ValveId
from app.pages import due_pages
from app.planning import ranking
from app.prognosis import answers, life, simulation
from app.schemas.due import Basis, DuePublic, DueSort, IsoDate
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

router = APIRouter(tags=["life"])
AtCycles = Query(
    default=None,
    ge=0,
    le=1_000_000_000,
    description=(
        "Flight-cycle count to answer at (default: the valve's latest known "
        "counter, its flight_cycles or its last sample, whichever is larger)."
    ),
)
AsKnown = Query(
    default=False,
    description=(
        "false (default): hindsight, every sample shapes the answer; true: only "
        "the samples and events at or before at_flight_cycles (as known then, "
        "with today's corrections applied)."
    ),
)


UseMeasurements = Query(
    default=True,
    description=(
        "true (default): when the valve has measurements, the p05/p50/p95 are the "
        "posterior given them (basis.measurements says how many); false: the "
        "oil-only answer."
    ),
)


ConditionOnSurvival = Query(
    default=True,
    description=(
        "true (default): where the valve's type would see an in-service failure "
        "(the brake presets: the brake control unit reports a 20 % pressure "
        "error), a valve without a failure report (a removal with "
        "confirmed_failure) has survived to its latest recorded count and the "
        "answer is conditioned on it (basis.conditioning says how); false: the "
        "unconditioned answer."
    ),
)


FilterItem = Annotated[
    str, StringConstraints(min_length=1, max_length=128, pattern=r"^[^\x00]*$")
]
"""One value of a repeatable text filter."""


def FilterList(description: str) -> Any:
    """An optional repeatable text filter of the query string (any of its
    values)."""
    return Query(default=None, max_length=100, description=description)


def FilterText(description: str) -> Any:
    """An optional exact-match text filter of the query string."""
    return Query(
        default=None,
        min_length=1,
        max_length=128,
        pattern=r"^[^\x00]*$",
        description=description,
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
    as_known: bool = AsKnown,
    use_measurements: bool = UseMeasurements,
    condition_on_survival: bool = ConditionOnSurvival,
) -> Any:
    """Erosion integrated exactly over the samples, with the ledger per interval
    and Monte Carlo quantiles (the posterior's given the valve's measurements,
    when it has any). 409 when the valve has no samples."""
    data = answers.clearance_json(
        state,
        valve_id,
        at_flight_cycles=at_flight_cycles,
        as_known=as_known,
        use_measurements=use_measurements,
        condition_on_survival=condition_on_survival,
    )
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
    as_known: bool = AsKnown,
    use_measurements: bool = UseMeasurements,
    condition_on_survival: bool = ConditionOnSurvival,
) -> Any:
    """Deterministic answer plus p05/p50/p95 (with measurements and ``hold``: the
    posterior's given them). 409 when the valve has no samples."""
    data = answers.remaining_life_json(
        state,
        valve_id,
        scenario=scenario,
        at_flight_cycles=at_flight_cycles,
        as_known=as_known,
        use_measurements=use_measurements,
        condition_on_survival=condition_on_survival,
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
    """The clearance is the valve's estimate now (its initial one without samples);
    a per-nozzle valve is simulated at both its gaps now."""
    vt, clearance_um, gaps = answers.current_gaps(state, None, valve_id)
    return simulation.step_response(
        state,
        vt,
        clearance_um=clearance_um,
        current_ma=current_ma,
        pulse_width_s=pulse_width_s,
        duration_s=duration_s,
        points=points,
        gaps_um=gaps,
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
    aircraft_registration: str | None = FilterText("Only valves of this aircraft."),
    position: str | None = FilterText("Only valves at this position."),
    valve_type: str | None = FilterText("Only valves of this type."),
) -> Any:
    """Fewest remaining cycles first; valves without samples are counted apart."""
    with state.db.read() as session:
        return ranking.fleet(
            state,
            session,
            scenario=scenario,
            below_flight_cycles=below_flight_cycles,
            limit=limit,
            aircraft_registration=aircraft_registration,
            position=position,
            valve_type=valve_type,
        )


@router.get(
    "/fleet/due",
    response_model=DuePublic,
    summary="Due list: valves to replace by flight cycles or date, per aircraft",
    responses={
        200: {
            "content": {"text/csv": {"schema": {"type": "string"}}},
            "description": "JSON, or CSV with Accept: text/csv or format=csv.",
        }
    }
    | error_responses(404, 422),
)
def fleet_due(
    request: Request,
    state: StateDep,
    within_flight_cycles: int | None = Query(
        default=None,
        ge=0,
        le=2_000_000_000,
        description="Due: at most this many cycles left on the basis. [flight cycles]",
    ),
    before: IsoDate | None = Query(
        default=None,
        description=(
            "Due: the due date falls before this date (YYYY-MM-DD); also gives each "
            "valve's probability of failure before it. With within_flight_cycles, "
            "either makes a valve due."
        ),
    ),
    within_days: int | None = Query(
        default=None,
        ge=0,
        le=36_500,
        description="Due: the due date falls within this many days of today "
        "(as before = today + within_days). [days]",
    ),
    today: IsoDate | None = Query(
        default=None,
        description=(
            "The date a due date before which is overdue (YYYY-MM-DD; default the "
            "server's UTC date): for what-ifs."
        ),
    ),
    aircraft_registration: list[FilterItem] | None = FilterList(
        "Only valves of these aircraft (repeat for any of several; any case)."
    ),
    position: list[FilterItem] | None = FilterList(
        "Only valves at these positions (repeat for any of several; any case)."
    ),
    valve_type: list[FilterItem] | None = FilterList(
        "Only valves of these types (repeat for any of several)."
    ),
    include_off_wing: bool = Query(
        default=False,
        description="Also list the valves removed from their aircraft (band "
        "'off-wing'; valves_off_wing counts them either way).",
    ),
    basis: Basis = Query(
        default="p05",
        description=(
            "Remaining cycles to plan on: p05 (default, the cautious side), p50 or "
            "deterministic."
        ),
    ),
    scenario: Scenario = Query(default="hold"),
    sort: DueSort = Query(
        default="planning_remaining_flight_cycles",
        description="Row field to sort by (empty values last).",
    ),
    order: Literal["asc", "desc"] = Query(default="asc"),
    include_later: bool = Query(
        default=False,
        description=(
            "With within_flight_cycles or before: list the valves beyond them too "
            "(band 'later')."
        ),
    ),
    format: Literal["json", "csv"] | None = Query(
        default=None, description="csv: the rows as CSV (as Accept: text/csv)."
    ),
) -> Any:
    """Without within_flight_cycles and before, every valve (band overdue or
    later); with them, the overdue and due ones. Rows grouped by aircraft in
    work_packages. Dates come from each aircraft's utilisation (window stated)."""
    wants_csv = format == "csv" or (
        format is None and "text/csv" in request.headers.get("accept", "")
    )
    body = due_pages.due_body(
        state,
        "csv" if wants_csv else "json",
        within_flight_cycles=within_flight_cycles,
        before=before,
        within_days=within_days,
        today=today,
        aircraft_registration=None
        if not aircraft_registration
        else tuple(aircraft_registration),
        position=None if not position else tuple(position),
        valve_type=None if not valve_type else tuple(valve_type),
        include_off_wing=include_off_wing,
        basis=basis,
        scenario=scenario,
        only_due=False if include_later else None,
        sort=sort,
        order=order,
    )
    if wants_csv:
        return Response(
            body,
            media_type="text/csv; charset=utf-8",
            headers={"Content-Disposition": 'attachment; filename="due-list.csv"'},
        )
    return Response(body, media_type="application/json")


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
