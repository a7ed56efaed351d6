"""Aircraft rows: registering an aircraft, its counters and its duty, and the
aircraft as the API shows it.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    RecordConflict,
    UnprocessableInput,
    field_error,
)
from app.models import (
    Aircraft,
    CounterReading,
    Installation,
    Valve,
)
from app.models.base import utcnow
from app.records import (
    aircraft_duty,
    audit,
    counter_readings,
    records,
)
from app.records.audit import Who
from app.records.counter_readings import CounterRules
from app.schemas.records import (
    AircraftCounter,
    AircraftCreate,
    AircraftDuty,
)


def set_duty(
    state: Any, registration: str, body: AircraftDuty | None, who: Who | None
) -> dict[str, Any]:
    """``PUT /aircraft/{registration}/duty`` (``body``) and ``DELETE`` (None).

    Raises the revision of the aircraft and of every valve installed on it now
    or before (their answers integrate its duty), audits the change and starts
    the duty tables of its valves' types in the background."""
    with state.db.write() as session, session.begin():
        ac = records.load_aircraft(session, registration, lock=True)
        new = (
            None
            if body is None
            else aircraft_duty.stored(
                body, aircraft_duty.rated_currents(state, session, registration)
            )
        )
        before = ac.duty
        types = aircraft_duty.types_on(session, registration)
        if new != before:
            now = utcnow()
            ac.duty = new
            ac.revision += 1
            ac.updated_at = now
            valves = session.scalars(
                select(Installation.valve_id).where(
                    Installation.aircraft_registration == registration,
                    Installation.voided_at.is_(None),
                )
            ).all()
            records.touch_valves(session, valves, now)
            audit.record(
                session,
                who,
                "aircraft.duty" if new is not None else "aircraft.duty_cleared",
                "aircraft",
                registration,
                changes={"duty": [before, new]},
            )
        session.flush()
        out = aircraft_public(session, registration)
        vts = {t: state.types.resolve(session, t) for t in types}
    if new is not None:
        for type_id, vt in vts.items():
            aircraft_duty.start(state, type_id, vt, new)
    return out


def aircraft_public(session: Session, registration: str) -> dict[str, Any]:
    """``GET /aircraft/{registration}``."""
    ac = records.load_aircraft(session, registration)
    readings = session.scalars(
        select(CounterReading)
        .where(
            CounterReading.registration == registration,
            CounterReading.voided_at.is_(None),
        )
        .order_by(CounterReading.flight_cycles, CounterReading.id)
    )
    installed = session.scalars(
        select(Installation)
        .where(
            Installation.aircraft_registration == registration,
            Installation.flight_cycles_at_removal.is_(None),
            Installation.voided_at.is_(None),
        )
        .order_by(Installation.valve_id)
    )
    return {
        "registration": ac.registration,
        "aircraft_type": ac.aircraft_type,
        "systems": list(ac.systems),
        "flight_cycles": ac.flight_cycles,
        "readings": [
            {
                "id": r.id,
                "flight_cycles": r.flight_cycles,
                "read_at": r.read_at,
                "read_at_estimated": bool(r.read_at_estimated),
            }
            for r in readings
        ],
        "installed_valves": [
            {"valve_id": i.valve_id, "position": i.position, "system": i.system}
            for i in installed
        ],
        "duty": aircraft_duty.public(ac.duty),
        "created_at": ac.created_at,
        "updated_at": ac.updated_at,
    }


def new_aircraft(
    session: Session,
    registration: str,
    flight_cycles: int,
    *,
    aircraft_type: str | None = None,
    systems: Sequence[str] = ("brake",),
    duty: dict[str, Any] | None = None,
) -> Aircraft:
    """Add an aircraft row and its first counter reading (in the caller's txn).

    The registration's count is the counter as registered; its date is the
    registration's, an estimate (``read_at_estimated``): it enters no
    contradiction check."""
    now = utcnow()
    ac = Aircraft(
        registration=registration,
        aircraft_type=aircraft_type,
        systems=list(systems),
        flight_cycles=flight_cycles,
        revision=0,
        created_at=now,
        updated_at=now,
        duty=duty,
    )
    session.add(ac)
    session.add(
        CounterReading(
            registration=registration,
            flight_cycles=flight_cycles,
            read_at=now,
            read_at_estimated=True,
            created_at=now,
        )
    )
    session.flush()
    return ac


def create_aircraft(
    db: Database, body: AircraftCreate, who: Who | None
) -> tuple[dict[str, Any], bool]:
    """Register an aircraft; an identical re-send is a no-op (200)."""
    if len(set(body.systems)) != len(body.systems):
        raise UnprocessableInput(
            "systems: a system is named twice.",
            [field_error(["systems"], "repeated system")],
        )
    duty = (
        None
        if body.duty is None
        else aircraft_duty.stored(
            body.duty, aircraft_duty.preset_rated_currents(), ("duty",)
        )
    )
    with db.write() as session, session.begin():
        existing = session.get(Aircraft, body.registration, with_for_update=True)
        if existing is not None:
            differing = [
                k
                for k, v in (
                    ("aircraft_type", body.aircraft_type),
                    ("systems", body.systems),
                    ("flight_cycles", body.flight_cycles),
                    ("duty", duty),
                )
                if getattr(existing, k) != v
            ]
            if differing:
                raise RecordConflict(
                    f"Aircraft {body.registration!r} already exists with other "
                    f"{', '.join(differing)}; a new counter reading is PATCH "
                    "/aircraft/{registration}.",
                    [
                        field_error([k], "differs from the stored aircraft")
                        for k in differing
                    ],
                )
            return aircraft_public(session, body.registration), False
        new_aircraft(
            session,
            body.registration,
            body.flight_cycles,
            aircraft_type=body.aircraft_type,
            systems=body.systems,
            duty=duty,
        )
        audit.record(
            session,
            who,
            "aircraft.create",
            "aircraft",
            body.registration,
            changes=body.model_dump(),
        )
        return aircraft_public(session, body.registration), True


def _move_counter(
    session: Session, ac: Aircraft, flight_cycles: int, now: datetime
) -> None:
    """Set the aircraft's counter and move every valve installed on it."""
    ac.flight_cycles = flight_cycles
    ac.revision += 1
    ac.updated_at = now
    rows = session.execute(
        select(
            Installation.valve_id,
            Installation.flight_cycles_at_install,
            Installation.aircraft_flight_cycles_at_install,
        ).where(
            Installation.aircraft_registration == ac.registration,
            Installation.flight_cycles_at_removal.is_(None),
            Installation.voided_at.is_(None),
        )
    ).all()
    for r in rows:
        count = r.flight_cycles_at_install + (
            flight_cycles - r.aircraft_flight_cycles_at_install
        )
        session.execute(
            update(Valve)
            .where(Valve.valve_id == r.valve_id, Valve.flight_cycles < count)
            .values(flight_cycles=count, revision=Valve.revision + 1, updated_at=now)
            .execution_options(synchronize_session=False)
        )


def reading(
    session: Session,
    ac: Aircraft,
    flight_cycles: int,
    read_at: datetime | None,
    loc: Sequence[str | int] = ("flight_cycles",),
    rules: CounterRules = records.DEFAULT_RULES,
) -> str:
    """Store one counter reading: ``"moved"``, ``"stored"`` (out of order, in its
    place) or ``"unchanged"`` (already stored); 409 if it contradicts the
    aircraft's dated readings (:mod:`app.records.counter_readings`).

    A reading without ``read_at`` is dated with the service's clock; a future
    date is a 422."""
    at_loc = [*list(loc)[:-1], "read_at"]
    if read_at is not None:
        records.check_not_future(read_at, "read_at", at_loc)
    same = session.scalars(
        select(CounterReading).where(
            CounterReading.registration == ac.registration,
            CounterReading.flight_cycles == flight_cycles,
            CounterReading.voided_at.is_(None),
        )
    ).first()
    if same is not None and (read_at is None or same.read_at == read_at):
        return "unchanged"
    now = utcnow()
    if flight_cycles < ac.flight_cycles and read_at is None:
        raise RecordConflict(
            f"Aircraft {ac.registration!r} is at {ac.flight_cycles} flight cycles; "
            f"the counter never goes back (got {flight_cycles}). Give read_at to "
            "store an older reading in its place.",
            [field_error(list(loc), "below the aircraft's counter")],
        )
    at = now if read_at is None else read_at
    counter_readings.check_reading(
        session,
        ac.registration,
        counter_readings.Dated(at, flight_cycles),
        rules.limit(ac.aircraft_type),
        list(loc),
    )
    session.add(
        CounterReading(
            registration=ac.registration,
            flight_cycles=flight_cycles,
            read_at=at,
            read_at_estimated=False,
            created_at=now,
        )
    )
    if flight_cycles > ac.flight_cycles:
        _move_counter(session, ac, flight_cycles, now)
        return "moved"
    return "stored"


def patch_aircraft(
    db: Database,
    registration: str,
    body: AircraftCounter,
    who: Who | None,
    rules: CounterRules = records.DEFAULT_RULES,
) -> dict[str, Any]:
    """``PATCH /aircraft/{registration}``: a counter reading (one sent without
    ``read_at`` is dated by the service's clock, and the answer's
    ``read_at_source`` says so)."""
    with db.write() as session, session.begin():
        ac = records.load_aircraft(session, registration, lock=True)
        before = ac.flight_cycles
        outcome = reading(session, ac, body.flight_cycles, body.read_at, rules=rules)
        if outcome != "unchanged":
            audit.record(
                session,
                who,
                "aircraft.counter",
                "aircraft",
                registration,
                changes={
                    "flight_cycles": [before, ac.flight_cycles],
                    "reading": body.flight_cycles,
                    "read_at": body.read_at,
                    "outcome": outcome,
                },
            )
        session.flush()
        return {
            **aircraft_public(session, registration),
            "read_at_source": "given" if body.read_at is not None else "server clock",
        }
