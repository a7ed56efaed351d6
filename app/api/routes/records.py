"""Fleet records: aircraft, counters, installations, removals, shop visits,
fluid events, voids, a valve's history and the audit trail."""

from __future__ import annotations

import io
from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Request, Response

from app.api.deps import (
    Actor,
    LabActor,
    RecordsActor,
    SettingsDep,
    ShopActor,
    StateDep,
    ValveId,
    actor_of,
    require,
    roles_doc,
    run_batch,
)
from app.core.errors import (
    Forbidden,
    UnprocessableInput,
    UnsupportedMediaType,
    field_error,
)
from app.core.limits import body_file
from app.prognosis import fleet
from app.records import (
    aircraft,
    aircraft_samples,
    audit,
    counter_import,
    counter_readings,
    installations,
    records,
    shop,
    timeline,
    voids,
)
from app.records.counter_readings import CounterRules
from app.records.retry import retry_on_lock_conflict
from app.schemas.common import ID_PATTERN
from app.schemas.errors import error_responses
from app.schemas.records import (
    AircraftCounter,
    AircraftCreate,
    AircraftDuty,
    AircraftOilSampleCreate,
    AircraftOilSamplePublic,
    AircraftPublic,
    AuditPublic,
    CounterImport,
    CounterImportResult,
    CounterReadingsPublic,
    FluidEventCreate,
    FluidEventPublic,
    InstallationCreate,
    InstallationPublic,
    InstallationsPublic,
    RemovalCreate,
    ShopVisitCreate,
    ShopVisitPublic,
    ValveHistoryPublic,
    VoidRequest,
    VoidResult,
)

router = APIRouter(tags=["records"])
Registration = Path(
    min_length=1, max_length=128, pattern=ID_PATTERN, description="Registration."
)
ISO_PATTERN = r"^[0-9]{4}-[0-9]{2}-[0-9]{2}([T ][0-9]{2}:[0-9]{2}.*)?$"
WRITE_ERRORS = error_responses(401, 403, 404, 409, 413, 422)


def _status(response: Response, created: bool) -> None:
    if not created:
        response.status_code = 200


# ------------------------------------------------------------------ aircraft
@router.post(
    "/aircraft",
    response_model=AircraftPublic,
    status_code=201,
    summary="Register an aircraft",
    openapi_extra=roles_doc("records"),
    responses={200: {"description": "Identical re-send."}} | WRITE_ERRORS,
)
def create_aircraft(
    body: AircraftCreate, state: StateDep, response: Response, who: RecordsActor
) -> Any:
    """Its hydraulic systems (default ``["brake"]``) and counter. Needs the
    'records' role; an identical re-send is a no-op (200)."""
    data, created = aircraft.create_aircraft(state.db, body, who)
    _status(response, created)
    return data


@router.get(
    "/aircraft/{registration}",
    response_model=AircraftPublic,
    summary="One aircraft, its counter readings and installed valves",
    responses=error_responses(404, 422),
)
def get_aircraft(state: StateDep, registration: str = Registration) -> Any:
    """The counter is the aircraft's own ``flight_cycles``."""
    with state.db.read() as session:
        return aircraft.aircraft_public(session, registration)


@router.patch(
    "/aircraft/{registration}",
    response_model=AircraftPublic,
    summary="A reading of the aircraft's counter",
    openapi_extra=roles_doc("records"),
    responses=WRITE_ERRORS,
)
def patch_aircraft(
    body: AircraftCounter,
    state: StateDep,
    who: RecordsActor,
    registration: str = Registration,
) -> Any:
    """Moves every valve installed on it. A counter never goes back; a reading
    below it with a ``read_at`` consistent with the other readings is stored in
    its place."""
    rules = CounterRules.of(state.settings)
    return retry_on_lock_conflict(
        lambda: aircraft.patch_aircraft(state.db, registration, body, who, rules)
    )


@router.get(
    "/aircraft/{registration}/counter-readings",
    response_model=CounterReadingsPublic,
    summary="The aircraft's counter readings, voided ones included",
    responses=error_responses(404, 422),
)
def list_counter_readings(state: StateDep, registration: str = Registration) -> Any:
    """Every reading in ``read_at`` order, with ``read_at_estimated`` (a date
    that is a guess: the registration's, or carried over from before readings
    were dated; it enters no contradiction check) and its void."""
    with state.db.read() as session:
        records.load_aircraft(session, registration)
        return counter_readings.list_readings(session, registration)


@router.put(
    "/aircraft/{registration}/duty",
    response_model=AircraftPublic,
    summary="Set the aircraft's own duty per flight cycle",
    openapi_extra=roles_doc("records"),
    responses=WRITE_ERRORS | error_responses(503),
)
def put_aircraft_duty(
    body: AircraftDuty,
    state: StateDep,
    who: RecordsActor,
    registration: str = Registration,
) -> Any:
    """Segments of pressurised time at a held current (``name``, ``current_ma``,
    ``time_s``), replacing its valves' type duty: every valve installed on it (now
    or before) erodes at this duty over its installation here. Currents within
    the rated range of the valves' types, times >= 0 s (one > 0), names unique, at
    most 86400 s in all. Needs the 'records' role; the same duty again changes
    nothing."""
    return aircraft.set_duty(state, registration, body, who)


@router.delete(
    "/aircraft/{registration}/duty",
    response_model=AircraftPublic,
    summary="Back to each valve's type duty",
    openapi_extra=roles_doc("records"),
    responses=WRITE_ERRORS,
)
def delete_aircraft_duty(
    state: StateDep, who: RecordsActor, registration: str = Registration
) -> Any:
    """Its valves erode at their type's duty again (their answers are exactly as
    without an override). Needs the 'records' role."""
    return aircraft.set_duty(state, registration, None, who)


_IMPORT_CSV = "registration,flight_cycles,read_at\nB-1234,8200,2026-03-01T00:00:00Z\n"


@router.post(
    "/aircraft-counters",
    response_model=CounterImportResult,
    summary="Import counter readings (JSON or CSV), all or nothing",
    openapi_extra=roles_doc("records")
    | {
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {
                    "schema": {"$ref": "#/components/schemas/CounterImport"}
                },
                "text/csv": {"schema": {"type": "string"}, "example": _IMPORT_CSV},
            },
        }
    },
    responses=WRITE_ERRORS | error_responses(415),
)
async def import_counters(request: Request, state: StateDep, who: RecordsActor) -> Any:
    """JSON ``{"readings": [{"registration", "flight_cycles", "read_at"?}]}`` or
    ``text/csv`` with those columns, as a flight-log export gives them."""
    body = body_file(request.scope) or io.BytesIO(await request.body())
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type not in ("text/csv", "application/csv", "application/json", ""):
        raise UnsupportedMediaType(
            f"Content-Type {content_type!r} is not accepted: send application/json "
            "or text/csv.",
            [field_error(["header", "content-type"], "unsupported")],
        )
    rules = CounterRules.of(state.settings)

    def read_and_store() -> Any:
        batch = counter_import.parse_counter_import(body, content_type)
        return retry_on_lock_conflict(
            lambda: counter_import.import_counters(state.db, batch, who, rules)
        )

    return await run_batch(state, read_and_store)


@router.post(
    "/aircraft/{registration}/oil-samples",
    response_model=AircraftOilSamplePublic,
    status_code=201,
    summary="An oil sample of an aircraft's system (applies to every valve on it)",
    openapi_extra=roles_doc("lab"),
    responses={200: {"description": "Identical re-send."}} | WRITE_ERRORS,
)
def add_aircraft_sample(
    body: AircraftOilSampleCreate,
    state: StateDep,
    response: Response,
    who: LabActor,
    registration: str = Registration,
) -> Any:
    """Post it once: every valve installed on that system at that count uses it.
    Needs the 'lab' role."""
    data, created = aircraft_samples.add_aircraft_sample(
        state.db, registration, body, who, CounterRules.of(state.settings)
    )
    _status(response, created)
    return data


@router.post(
    "/aircraft/{registration}/fluid-events",
    response_model=FluidEventPublic,
    status_code=201,
    summary="A flush, fluid change or filter change on a system",
    openapi_extra=roles_doc("records"),
    responses={200: {"description": "Identical re-send."}} | WRITE_ERRORS,
)
def add_fluid_event(
    body: FluidEventCreate,
    state: StateDep,
    response: Response,
    who: RecordsActor,
    registration: str = Registration,
) -> Any:
    """Stored with its class after (if given). Needs the 'records' role."""
    data, created = shop.add_fluid_event(state.db, registration, body, who)
    _status(response, created)
    return data


# ----------------------------------------------------- installations, removals
@router.post(
    "/valves/{valve_id}/installations",
    response_model=InstallationPublic,
    status_code=201,
    summary="Install a valve on an aircraft's system",
    openapi_extra=roles_doc("records"),
    responses={200: {"description": "Identical re-send."}} | WRITE_ERRORS,
)
def install(
    body: InstallationCreate,
    state: StateDep,
    response: Response,
    who: RecordsActor,
    valve_id: str = ValveId,
) -> Any:
    """The valve's counter continues from where it stopped; it advances with the
    aircraft's from here. A placeholder installation ends here. Needs 'records'."""
    rules = CounterRules.of(state.settings)
    data, created = retry_on_lock_conflict(
        lambda: installations.install(state.db, valve_id, body, who, rules)
    )
    _status(response, created)
    return data


@router.post(
    "/valves/{valve_id}/removals",
    response_model=InstallationPublic,
    status_code=201,
    summary="Remove a valve from its aircraft",
    openapi_extra=roles_doc("records"),
    responses={200: {"description": "Identical re-send."}} | WRITE_ERRORS,
)
def removal(
    body: RemovalCreate,
    state: StateDep,
    response: Response,
    who: RecordsActor,
    valve_id: str = ValveId,
) -> Any:
    """The valve's counter stops (it erodes only while installed). Needs
    'records'."""
    rules = CounterRules.of(state.settings)
    data, created = retry_on_lock_conflict(
        lambda: installations.remove(state.db, valve_id, body, who, rules)
    )
    if created and (body.for_cause or body.confirmed_failure):
        fleet.refresh_committed(state, [valve_id])  # the type's fit follows
    _status(response, created)
    return data


@router.get(
    "/valves/{valve_id}/installations",
    response_model=InstallationsPublic,
    summary="A valve's installations",
    responses=error_responses(404, 422),
)
def list_installations(state: StateDep, valve_id: str = ValveId) -> Any:
    """In order of the valve's counter."""
    with state.db.read() as session:
        return installations.list_installations(session, valve_id)


@router.post(
    "/valves/{valve_id}/shop-visits",
    response_model=ShopVisitPublic,
    status_code=201,
    summary="A shop visit of a removed valve",
    openapi_extra=roles_doc("shop"),
    responses={200: {"description": "Identical re-send."}} | WRITE_ERRORS,
)
def add_shop_visit(
    body: ShopVisitCreate,
    state: StateDep,
    response: Response,
    who: ShopActor,
    valve_id: str = ValveId,
) -> Any:
    """An overhaul restarts the wear state from ``clearance_after_um``; a new
    pilot stage from it or the type's initial clearance; an inspection keeps it.
    Needs the 'shop' role."""
    data, created = shop.add_shop_visit(state.db, valve_id, body, who)
    if created and body.clearance_found_um is not None:
        fleet.refresh_committed(state, [valve_id])  # an as-found teardown
    _status(response, created)
    return data


# ------------------------------------------------------------------- voids
def _record_id(name: str, description: str) -> Any:
    """The path parameter ``name``: a record id."""
    return Path(
        alias=name,
        min_length=1,
        max_length=128,
        pattern=ID_PATTERN,
        description=description,
    )


def _row_id(name: str, description: str) -> Any:
    """The path parameter ``name``: a record's integer row id."""
    return Path(alias=name, ge=1, le=2**31 - 1, description=description)


def _void_route(
    path: str,
    kind: voids.VoidKind,
    id_param: Any,
    roles: tuple[str, ...],
    *,
    name: str,
    summary: str,
    doc: str,
    id_type: type = str,
    refit: bool = False,
    on: APIRouter = router,
    openapi_extra: dict[str, Any] | None = None,
    errors: dict[int | str, dict[str, Any]] = WRITE_ERRORS,
) -> None:
    """Register ``POST <path>`` voiding a record of ``kind``: every record kind's
    void takes a reason, answers 201 (200 for an identical re-send) and needs
    one of ``roles``; only what differs is given here (``refit``: the record
    informs the fleet, so the void refits its valve's evidence and its type in
    its own transaction, :func:`app.prognosis.fleet.refresh_after_void`; ``on``:
    the router,
    another module's for its own record kind; ``openapi_extra``: default the
    roles; ``errors``: the documented error responses)."""

    def endpoint(
        body: VoidRequest,
        state: StateDep,
        response: Response,
        who: Actor,
        record_id: str = id_param,
    ) -> Any:
        then = None
        if refit:

            def then(session: Any, row: Any) -> None:
                fleet.refresh_after_void(state, session, row)

        data, created = voids.void(
            state.db, kind, str(record_id), body.reason, who, then
        )
        _status(response, created)
        return data

    endpoint.__doc__ = doc
    endpoint.__annotations__.update(
        who=Annotated[Actor, Depends(require(*roles))], record_id=id_type
    )
    on.add_api_route(
        path,
        endpoint,
        methods=["POST"],
        name=name,
        response_model=VoidResult,
        status_code=201,
        summary=summary,
        openapi_extra=roles_doc(*roles) if openapi_extra is None else openapi_extra,
        responses={200: {"description": "Already voided with that reason."}} | errors,
    )


_void_route(
    "/oil-samples/{sample_id}/void",
    voids.SAMPLE,
    _record_id("sample_id", "Sample id."),
    ("lab", "shop"),
    name="void_sample",
    summary="Void an oil sample (kept, excluded from every answer)",
    doc="A 'lab' key voids only the samples it posted; 'shop' any.",
)
_void_route(
    "/shop-visits/{visit_id}/void",
    voids.SHOP_VISIT,
    _record_id("visit_id", "Shop visit id."),
    ("shop",),
    name="void_visit",
    summary="Void a shop visit",
    doc="Needs the 'shop' role.",
    refit=True,  # its as-found clearance, its restart of the wear
)
_void_route(
    "/fluid-events/{event_id}/void",
    voids.FLUID_EVENT,
    _record_id("event_id", "Fluid event id."),
    ("shop",),
    name="void_event",
    summary="Void a fluid event",
    doc="Needs the 'shop' role.",
)
_void_route(
    "/installations/{installation_id}/void",
    voids.INSTALLATION,
    _row_id(
        "installation_id", "Installation id (GET /valves/{valve_id}/installations)."
    ),
    ("records", "shop"),
    name="void_installation",
    summary="Void an installation and its removal",
    doc="""Only the valve's latest installation, while nothing recorded after it
    counts through it (a later installation, a shop visit, the valve's own
    samples or measurements above its start count: a 409 names the record to
    void first). The
    valve is then as if it had never been recorded: its counter back at the
    installation's start, the placeholder it ended open again, else removed.
    Needs the 'records' or 'shop' role.""",
    id_type=int,
)

_void_route(
    "/counter-readings/{reading_id}/void",
    voids.COUNTER_READING,
    _row_id(
        "reading_id", "Reading id (GET /aircraft/{registration}/counter-readings)."
    ),
    ("records",),
    name="void_counter_reading",
    summary="Void a counter reading",
    doc="""Every answer is then as if it had never been posted: the aircraft's
    counter is the highest of its other readings, and every valve installed on it
    moves with it. Refused (409) for the aircraft's only reading, or when a
    valve's open installation starts above what the other readings reach.
    Needs the 'records' role.""",
    id_type=int,
)


# ---------------------------------------------------------- history, audit
@router.get(
    "/valves/{valve_id}/history",
    response_model=ValveHistoryPublic,
    summary="The valve's timeline",
    responses=error_responses(404, 422),
)
def valve_history(state: StateDep, valve_id: str = ValveId) -> Any:
    """Installations, removals, shop visits, samples (its own and its systems'
    while installed), fluid events and voids, by the valve's counter."""
    with state.db.read() as session:
        return timeline.valve_timeline(session, valve_id)


@router.get(
    "/audit",
    response_model=AuditPublic,
    summary="The audit trail (admin key when keys are configured)",
    openapi_extra=roles_doc("admin"),
    responses=error_responses(401, 403, 422),
)
def get_audit(
    request: Request,
    state: StateDep,
    settings: SettingsDep,
    resource_type: str | None = Query(default=None, max_length=64),
    resource_id: str | None = Query(default=None, max_length=128),
    valve_id: str | None = Query(default=None, max_length=128),
    since: str | None = Query(
        default=None,
        description="ISO 8601 date-time; a naive one is UTC.",
        pattern=ISO_PATTERN,
    ),
    until: str | None = Query(
        default=None,
        description="ISO 8601 date-time; a naive one is UTC.",
        pattern=ISO_PATTERN,
    ),
    limit: int = Query(default=100, ge=1, le=1000),
    offset: int = Query(default=0, ge=0, le=1_000_000_000),
) -> Any:
    """Every write: who (the key's name), when, the request id and what changed;
    oldest first."""
    if settings.api_keys:
        who = actor_of(request, settings)
        if not who.allows("admin"):
            raise Forbidden(
                f"Key {who.name!r} cannot read the audit trail: it needs the "
                "'admin' role."
            )
    since_at, until_at = _when("since", since), _when("until", until)
    with state.db.read() as session:
        return audit.list_events(
            session,
            resource_type=resource_type,
            resource_id=resource_id,
            valve_id=valve_id,
            since=since_at,
            until=until_at,
            limit=limit,
            offset=offset,
        )


def _when(name: str, value: str | None) -> datetime | None:
    if value is None:
        return None
    try:
        at = datetime.fromisoformat(value)
        at = at.astimezone(UTC) if at.tzinfo is not None else at.replace(tzinfo=UTC)
    except (ValueError, OverflowError):
        msg = f"{value!r} is not an ISO 8601 date-time"
        raise UnprocessableInput(
            f"{name}: {msg}", [field_error(["query", name], msg)]
        ) from None
    return at


# Models of hand-parsed bodies, for the OpenAPI components.
BODY_MODELS = (CounterImport,)
