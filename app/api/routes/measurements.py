"""Measurements of valves: bench, BITE and teardown readings."""

from __future__ import annotations

import io
from typing import Any

from fastapi import APIRouter, Depends, Path, Request, Response

from app.api.deps import StateDep, ValveId, require, roles_doc, run_batch
from app.api.routes.records import _void_route
from app.core.errors import UnsupportedMediaType, field_error
from app.core.limits import body_file
from app.prognosis import measurements as service
from app.records import measurement_rows
from app.schemas.common import ID_PATTERN
from app.schemas.errors import error_responses
from app.schemas.measurement import (
    MeasurementBatch,
    MeasurementBatchResult,
    MeasurementCreate,
    MeasurementPublic,
    MeasurementsPublic,
)

router = APIRouter(tags=["measurements"])
WRITE_ERRORS = error_responses(401, 403, 404, 409, 413, 422, 503)
# 'shop' writes every source; 'records' BITE readings only (checked per item)
MeasurementActor = Depends(require("shop", "records"))
ROLES = roles_doc("shop", "records") | {
    "x-role-notes": "'shop': every source; 'records': source 'bite' only."
}


@router.post(
    "/valves/{valve_id}/measurements",
    response_model=MeasurementPublic,
    status_code=201,
    summary="Add one measurement (bench, BITE or teardown)",
    openapi_extra=ROLES,
    responses={200: {"description": "Identical re-send."}} | WRITE_ERRORS,
)
def add_measurement(
    body: MeasurementCreate,
    state: StateDep,
    response: Response,
    valve_id: str = ValveId,
    who: Any = MeasurementActor,
) -> Any:
    """Stored with the kind's default ``sigma`` when none is given. A kind or
    condition without a table for the valve's type is a 422; a value outside
    the model's range is stored and flagged (``in_model_range: false``). An
    identical re-send is a no-op (200); the same id with other content a 409."""
    prepared = service.prepare(body, valve_id, None)
    created, _unchanged, _flagged = service.ingest(state, [prepared], who)
    if not created:
        response.status_code = 200
    with state.db.read() as session:
        listed = measurement_rows.list_for_valve(session, valve_id)
    return next(m for m in listed["data"] if m["measurement_id"] == body.measurement_id)


@router.get(
    "/valves/{valve_id}/measurements",
    response_model=MeasurementsPublic,
    summary="A valve's measurements, by flight cycles",
    responses=error_responses(404, 422),
)
def list_measurements(state: StateDep, valve_id: str = ValveId) -> Any:
    """Its measurements (voided ones with their reason) and its shop visits'
    as-found clearances (``record: shop_visit``)."""
    with state.db.read() as session:
        return measurement_rows.list_for_valve(session, valve_id)


_CSV_EXAMPLE = (
    "measurement_id,valve_id,kind,value,flight_cycles,measured_at,source,current_ma\n"
    "BT-1,BV-0042,brake_pressure_mpa,20.6,9000,2026-03-01T10:00:00Z,bench,60\n"
)


@router.post(
    "/measurements/batch",
    response_model=MeasurementBatchResult,
    status_code=201,
    summary="Add measurements (JSON or CSV), all or nothing",
    openapi_extra=ROLES
    | {
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {
                    "schema": {"$ref": "#/components/schemas/MeasurementBatch"}
                },
                "text/csv": {"schema": {"type": "string"}, "example": _CSV_EXAMPLE},
            },
        }
    },
    responses=WRITE_ERRORS | error_responses(415),
)
async def add_batch(
    request: Request, state: StateDep, who: Any = MeasurementActor
) -> Any:
    """JSON ``{"measurements": [...]}`` (each with ``valve_id``) or ``text/csv``
    with the columns ``measurement_id, valve_id, kind, value, sigma,
    flight_cycles, measured_at, source, current_ma, supply_pressure_mpa``
    (``sigma`` and the conditions may be empty). Stored all or nothing;
    identical re-sends count as ``unchanged``."""
    body = body_file(request.scope) or io.BytesIO(await request.body())
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    limit = state.settings.max_batch_samples
    if content_type in ("text/csv", "application/csv"):
        parse = service.parse_csv_batch
    elif content_type in ("application/json", "") or content_type.endswith("+json"):
        parse = service.parse_json_batch
    else:
        raise UnsupportedMediaType(
            f"Content-Type {content_type!r} is not accepted: send application/json "
            "or text/csv.",
            [field_error(["header", "content-type"], "unsupported")],
        )
    created, unchanged, flagged = await run_batch(
        state, lambda: service.ingest(state, parse(body, limit), who)
    )
    return {"created": created, "unchanged": unchanged, "out_of_model_range": flagged}


_void_route(
    "/measurements/{measurement_id}/void",
    measurement_rows.VOID,
    Path(
        alias="measurement_id",
        min_length=1,
        max_length=128,
        pattern=ID_PATTERN,
        description="Measurement id.",
    ),
    ("shop", "records"),
    name="void_measurement",
    summary="Void a measurement (kept, excluded from every answer)",
    doc="'shop' voids any measurement; a 'records' key the ones it posted.",
    refit=True,
    on=router,
    openapi_extra=ROLES,
    errors=WRITE_ERRORS,
)


# Models of hand-parsed bodies, for the OpenAPI components.
BODY_MODELS = (MeasurementBatch,)
