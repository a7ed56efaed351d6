"""Valves and their oil samples."""

from __future__ import annotations

import io
from typing import IO, Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response

from app.api.deps import (
    LabActor,
    RecordsActor,
    StateDep,
    ValveId,
    roles_doc,
    run_batch,
)
from app.core.errors import AppError, UnsupportedMediaType, field_error
from app.core.limits import body_file
from app.prognosis import valves as service
from app.records import lab_intake
from app.records import samples as sample_service
from app.records.counter_readings import CounterRules
from app.records.retry import retry_on_lock_conflict
from app.schemas.errors import error_responses
from app.schemas.oil_sample import (
    BatchResult,
    OilSampleBatch,
    OilSampleCreate,
    OilSamplePublic,
    OilSamplesPublic,
)
from app.schemas.valve import ValveCreate, ValvePublic, ValvesPublic, ValveUpdate

router = APIRouter(tags=["valves"])


@router.post(
    "/valves",
    response_model=ValvePublic,
    status_code=201,
    summary="Register a valve",
    openapi_extra=roles_doc("records"),
    responses={200: {"model": ValvePublic, "description": "Identical re-send."}}
    | error_responses(401, 403, 404, 409, 413, 422),
)
def create_valve(
    body: ValveCreate, state: StateDep, response: Response, who: RecordsActor
) -> Any:
    """Registers a valve; re-sending the same valve is a no-op (200). Needs the
    'records' role."""
    valve, created = service.create(state.db, state.types, body, state, who)
    if not created:
        response.status_code = 200
    return valve


@router.get(
    "/valves",
    response_model=ValvesPublic,
    summary="List valves",
    responses=error_responses(422),
)
def list_valves(
    state: StateDep,
    aircraft_registration: str | None = Query(
        default=None,
        max_length=128,
        pattern=r"^[^\x00]*$",
        description="Only valves of this aircraft.",
    ),
    part_number: str | None = Query(
        default=None,
        max_length=128,
        pattern=r"^[^\x00]*$",
        description="Only valves of this part number.",
    ),
    serial_number: str | None = Query(
        default=None,
        max_length=128,
        pattern=r"^[^\x00]*$",
        description="Only valves of this serial number.",
    ),
    limit: int = Query(default=100, ge=1, le=1000),
    offset: int = Query(default=0, ge=0, le=1_000_000_000),
) -> Any:
    """Ordered by valve id. A valve is found by its part and serial number as well
    as by its id."""
    with state.db.read() as session:
        return service.list_valves(
            session,
            aircraft_registration=aircraft_registration,
            limit=limit,
            offset=offset,
            part_number=part_number,
            serial_number=serial_number,
        )


@router.get(
    "/valves/{valve_id}",
    response_model=ValvePublic,
    summary="One valve",
    responses=error_responses(404, 422),
)
def get_valve(state: StateDep, valve_id: str = ValveId) -> Any:
    """The valve's identity and counter."""
    return Response(service.get_json(state, valve_id), media_type="application/json")


@router.patch(
    "/valves/{valve_id}",
    response_model=ValvePublic,
    summary="Update a valve (e.g. its flight-cycle counter)",
    openapi_extra=roles_doc("records"),
    responses=error_responses(401, 403, 404, 409, 413, 422),
)
def patch_valve(
    body: ValveUpdate, state: StateDep, who: RecordsActor, valve_id: str = ValveId
) -> Any:
    """``flight_cycles`` never decreases (409); on an installed valve it is a
    reading of its aircraft's counter. Needs the 'records' role."""
    rules = CounterRules.of(state.settings)
    return retry_on_lock_conflict(
        lambda: service.patch(state.db, valve_id, body, who, rules)
    )


@router.post(
    "/valves/{valve_id}/oil-samples",
    response_model=OilSamplePublic,
    status_code=201,
    summary="Add one oil sample",
    openapi_extra=roles_doc("lab"),
    responses={200: {"model": OilSamplePublic, "description": "Identical re-send."}}
    | error_responses(401, 403, 404, 409, 413, 422),
)
def add_sample(
    body: OilSampleCreate,
    state: StateDep,
    response: Response,
    who: LabActor,
    valve_id: str = ValveId,
) -> Any:
    """One lab result for the valve in the path. Needs the 'lab' role."""
    prepared = sample_service.prepare(body, valve_id, None)
    created, _ = sample_service.ingest(state.db, [prepared], who)
    if not created:
        response.status_code = 200
    with state.db.read() as session:
        return sample_service.get_sample(session, body.sample_id)


@router.get(
    "/valves/{valve_id}/oil-samples",
    response_model=OilSamplesPublic,
    summary="A valve's oil samples, by flight cycles",
    responses=error_responses(404, 422),
)
def list_samples(
    state: StateDep,
    valve_id: str = ValveId,
    limit: int = Query(default=1000, ge=1, le=50_000),
    offset: int = Query(default=0, ge=0, le=1_000_000_000),
) -> Any:
    """Ordered by flight cycles, then date."""
    with state.db.read() as session:
        return sample_service.list_samples(
            session, valve_id, limit=limit, offset=offset
        )


_BATCH_SCHEMA = {"$ref": "#/components/schemas/OilSampleBatch"}
_CSV_EXAMPLE = (
    "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
    "contamination_class\nBV-0001,LAB-1,2026-01-05T10:00:00Z,1200,GJB420B,6\n"
)


@router.post(
    "/oil-samples/batch",
    response_model=BatchResult,
    status_code=201,
    summary="Add a lab batch (JSON or CSV), all or nothing",
    response_model_exclude_none=True,
    responses=error_responses(401, 403, 404, 409, 413, 415, 422),
    openapi_extra=roles_doc("lab")
    | {
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": _BATCH_SCHEMA},
                "text/csv": {
                    "schema": {"type": "string"},
                    "example": _CSV_EXAMPLE,
                },
            },
        }
    },
)
async def add_batch(
    request: Request,
    state: StateDep,
    who: LabActor,
    date_order: Annotated[
        Literal["iso", "day-first", "month-first"] | None,
        Query(
            description=(
                "CSV only: how dates like 05.02.2026 are read in this file "
                "(default VALVE_LIFE_LAB_DATE_ORDER; a day above 12 decides "
                "whatever the order)."
            )
        ),
    ] = None,
    timezone: Annotated[
        str | None,
        Query(
            max_length=64,
            description=(
                "CSV only: IANA zone of this file's dates written without one "
                "(default VALVE_LIFE_LAB_TIMEZONE)."
            ),
        ),
    ] = None,
) -> Any:
    """JSON ``{"samples": [...]}`` (each with ``valve_id``) or ``text/csv`` with the
    same fields as columns (counts as ``particle_counts_per_100ml.<bin>``).

    Stored all or nothing; identical re-sends count as ``unchanged``.
    """
    body = body_file(request.scope) or io.BytesIO(await request.body())
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    limit = state.settings.max_batch_samples
    if content_type in ("text/csv", "application/csv"):
        return await run_batch(
            state, lambda: _add_lab_file(state, body, who, date_order, timezone)
        )
    if content_type in ("application/json", "") or content_type.endswith("+json"):
        parse = sample_service.parse_json_batch
    else:
        raise UnsupportedMediaType(
            f"Content-Type {content_type!r} is not accepted: send application/json "
            "or text/csv.",
            [field_error(["header", "content-type"], "unsupported")],
        )
    created, unchanged = await run_batch(
        state, lambda: sample_service.ingest(state.db, parse(body, limit), who)
    )
    return {"created": created, "unchanged": unchanged}


def _add_lab_file(
    state: Any,
    body: IO[bytes],
    who: Any,
    date_order: str | None = None,
    timezone: str | None = None,
) -> dict[str, Any]:
    """A lab CSV file: parsed as labs write it (this request's date order and
    zone, else the settings'), stored all or nothing."""
    s = state.settings
    if timezone is not None:
        lab_intake.check_zone(timezone)
    lab = lab_intake.parse_lab_csv(
        body,
        lab_intake.LabSettings(
            timezone=timezone or s.lab_timezone,
            date_order=date_order or s.lab_date_order,  # type: ignore[arg-type]
            aliases=s.lab_column_aliases,
        ),
        s.max_batch_samples,
    )
    try:
        created, unchanged = sample_service.ingest(state.db, lab.items, who)
    except AppError as exc:
        raise lab.enrich_error(exc) from None
    return {"created": created, "unchanged": unchanged, **lab.answer()}


# Make the batch schema part of the OpenAPI components.
BATCH_MODELS = (OilSampleBatch,)
