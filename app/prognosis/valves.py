"""Valves: register, read, list, update the counter."""

from __future__ import annotations

from typing import Any

from sqlalchemy import bindparam, func, select, update
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    UnprocessableInput,
    ValveConflict,
    field_error,
)
from app.models import Aircraft, OilSample, Valve
from app.models.base import utcnow
from app.prognosis import wear
from app.records import aircraft, audit, installations, records
from app.records.audit import Who
from app.records.counter_readings import CounterRules
from app.records.retry import retry_on_integrity_error
from app.records.state import ServiceState
from app.records.type_registry import TypeRegistry
from app.schemas.valve import ValveCreate, ValvePublic, ValveUpdate
from engine.units import MICROMETRE

PUBLIC_FIELDS = (
    "valve_id",
    "valve_type",
    "part_number",
    "serial_number",
    "aircraft_registration",
    "position",
    "installed_at",
    "flight_cycles_at_install",
    "initial_clearance_um",
    "flight_cycles",
    "revision",
    "created_at",
    "updated_at",
)
_IDENTITY = PUBLIC_FIELDS[1:9]


def public(valve: Valve) -> dict[str, Any]:
    """The API view of a valve."""
    return {f: getattr(valve, f) for f in PUBLIC_FIELDS}


def load(session: Session, valve_id: str) -> Valve:
    """The valve row (404 if unknown)."""
    valve = session.get(Valve, valve_id)
    if valve is None:
        raise records.not_found(valve_id)
    return valve


def create(
    db: Database,
    registry: TypeRegistry,
    body: ValveCreate,
    state: ServiceState | None = None,
    who: Who | None = None,
) -> tuple[dict[str, Any], bool]:
    """Register a valve; an identical re-send is a no-op. Returns (valve, created).

    With ``state``, an initial clearance other than the type's is checked against
    the range the type's wear model covers (422 otherwise). A valve with an
    ``aircraft_registration`` gets an open installation on that aircraft (created,
    with the valve's counter, when unknown) keeping the valve's offset (its
    counter minus the aircraft's); one without gets an open placeholder
    installation.
    """
    with db.read() as session:
        vt = registry.resolve(session, body.valve_type)
    initial = body.initial_clearance_um
    if initial is None:
        initial = vt.pilot.initial_clearance / MICROMETRE
    elif state is not None:
        # Outside the write transaction: it may compute (and persist) the type's
        # wear table once.
        wear.check_installable(state, body.valve_type, vt, initial)

    def attempt() -> tuple[dict[str, Any], bool]:
        with db.write() as session, session.begin():
            counter = body.flight_cycles
            if counter is None:
                counter = body.flight_cycles_at_install
            if counter < body.flight_cycles_at_install:
                raise UnprocessableInput(
                    "flight_cycles must be at least flight_cycles_at_install "
                    f"({body.flight_cycles_at_install}).",
                    [field_error(["flight_cycles"], "below flight_cycles_at_install")],
                )
            values = {
                "valve_type": body.valve_type,
                "part_number": body.part_number,
                "serial_number": body.serial_number,
                "aircraft_registration": body.aircraft_registration,
                "position": body.position,
                "installed_at": body.installed_at,
                "flight_cycles_at_install": body.flight_cycles_at_install,
                "initial_clearance_um": float(initial),
            }
            existing = session.get(Valve, body.valve_id, with_for_update=True)
            if existing is not None:
                differing = [k for k, v in values.items() if getattr(existing, k) != v]
                if differing:
                    raise ValveConflict(
                        f"Valve {body.valve_id!r} already exists with other "
                        f"{', '.join(differing)}; use PATCH /valves/{{valve_id}} to "
                        "change the counter or identity fields.",
                        [
                            field_error([k], "differs from the stored valve")
                            for k in differing
                        ],
                    )
                return public(existing), False
            now = utcnow()
            valve = Valve(
                valve_id=body.valve_id,
                flight_cycles=counter,
                revision=0,
                created_at=now,
                updated_at=now,
                **values,
            )
            session.add(valve)
            session.flush()
            _first_installation(session, valve, body)
            audit.record(
                session,
                who,
                "valve.create",
                "valve",
                body.valve_id,
                valve_id=body.valve_id,
                changes={**values, "flight_cycles": counter},
            )
        return public(valve), True

    return retry_on_integrity_error(attempt)


def _first_installation(session: Session, valve: Valve, body: ValveCreate) -> None:
    reg = body.aircraft_registration
    if reg is None:
        installations.add_placeholder(session, valve)
        return
    ac = session.get(Aircraft, reg, with_for_update=True)
    if ac is None:
        ac = aircraft.new_aircraft(session, reg, valve.flight_cycles)
    offset = valve.flight_cycles - ac.flight_cycles
    installations.add_installation(
        session,
        valve,
        ac,
        position=valve.position,
        system="brake" if "brake" in ac.systems else ac.systems[0],
        aircraft_flight_cycles=valve.flight_cycles_at_install - offset,
        installed_at=valve.installed_at,
        offset_counter=valve.flight_cycles_at_install,
    )


_BY_ID = select(Valve.__table__).where(Valve.__table__.c.valve_id == bindparam("id"))


def get(session: Session, valve_id: str) -> dict[str, Any]:
    """One valve."""
    return public(load(session, valve_id))


def get_fast(db: Database, valve_id: str) -> dict[str, Any]:
    """One valve (a primary-key read through Core: the hot read path)."""
    with db.single_read() as conn:
        row = conn.execute(_BY_ID, {"id": valve_id}).first()
    if row is None:
        raise records.not_found(valve_id)
    m = row._mapping
    return {f: m[f] for f in PUBLIC_FIELDS}


def get_json(state: ServiceState, valve_id: str) -> bytes:
    """One valve as JSON bytes, validated by the response schema (hot path).

    The bytes are memoised per ``(valve_id, revision)``: a request that finds them
    costs one read of the revision (every change to the valve raises it).
    """
    revision = state.valve_revision(valve_id=valve_id)
    if revision is None:
        raise records.not_found(valve_id)
    hit: bytes | None = state.answers.get(("valve-json", valve_id, revision))
    if hit is not None:
        return hit
    row = get_fast(state.db, valve_id)
    data = ValvePublic.model_validate(row).model_dump_json().encode()
    state.answers.put(("valve-json", valve_id, row["revision"]), data)
    return data


def list_valves(
    session: Session,
    *,
    aircraft_registration: str | None,
    limit: int,
    offset: int,
    part_number: str | None = None,
    serial_number: str | None = None,
) -> dict[str, Any]:
    """A page of valves, ordered by id, optionally of one aircraft (installed on
    it now) and/or with a part and serial number."""
    query = select(Valve)
    count_query = select(func.count()).select_from(Valve)
    for column, value in (
        (Valve.aircraft_registration, aircraft_registration),
        (Valve.part_number, part_number),
        (Valve.serial_number, serial_number),
    ):
        if value is not None:
            query = query.where(column == value)
            count_query = count_query.where(column == value)
    rows = session.scalars(query.order_by(Valve.valve_id).limit(limit).offset(offset))
    return {
        "data": [public(v) for v in rows],
        "count": session.scalar(count_query) or 0,
        "limit": limit,
        "offset": offset,
    }


def patch(
    db: Database,
    valve_id: str,
    body: ValveUpdate,
    who: Who | None = None,
    rules: CounterRules = records.DEFAULT_RULES,
) -> dict[str, Any]:
    """Update identity fields and/or the counter (which never decreases).

    On a valve installed on an aircraft, ``flight_cycles`` is a counter reading
    for that aircraft through the valve's offset (every valve installed on it
    moves), and a changed ``aircraft_registration`` is a 409 pointing to
    removals and installations; a removed valve's counter does not advance.
    """
    changes = body.model_dump(exclude_unset=True)
    if "flight_cycles" in changes and changes["flight_cycles"] is None:
        raise UnprocessableInput(
            "flight_cycles cannot be null.",
            [field_error(["flight_cycles"], "must be an integer")],
        )
    with db.write() as session, session.begin():
        valve = session.get(Valve, valve_id, with_for_update=True)
        if valve is None:
            raise records.not_found(valve_id)
        new_count = changes.get("flight_cycles")
        if new_count is not None and new_count < valve.flight_cycles:
            raise ValveConflict(
                f"Valve {valve_id!r} is at {valve.flight_cycles} flight cycles; the "
                f"counter never goes back (got {new_count}).",
                [field_error(["flight_cycles"], "below the stored counter")],
            )
        if new_count is not None:
            # The latest known counter is also its last sample's (api.md): a
            # counter below a sample already drawn would move it backwards.
            last = session.execute(
                select(OilSample.sample_id, OilSample.flight_cycles)
                .where(OilSample.valve_id == valve_id, OilSample.voided_at.is_(None))
                .order_by(OilSample.flight_cycles.desc())
                .limit(1)
            ).first()
            if last is not None and new_count < last.flight_cycles:
                raise ValveConflict(
                    f"Valve {valve_id!r} has sample {last.sample_id!r} drawn at "
                    f"{last.flight_cycles} flight cycles; the counter never goes "
                    f"back (got {new_count}).",
                    [field_error(["flight_cycles"], "below the last sample's cycles")],
                )
        changed = {k: v for k, v in changes.items() if getattr(valve, k) != v}
        inst = records.open_installation(session, valve_id)
        installed = inst is not None and inst.aircraft_registration is not None
        if "aircraft_registration" in changed and not installed:
            raise ValveConflict(
                f"Valve {valve_id!r} is not installed on an aircraft; a valve is on "
                "an aircraft only through an installation: POST "
                "/valves/{valve_id}/installations with the aircraft_registration, "
                "position, aircraft_flight_cycles and installed_at.",
                [field_error(["aircraft_registration"], "valve not installed")],
            )
        if "aircraft_registration" in changed and installed:
            assert inst is not None
            raise ValveConflict(
                f"Valve {valve_id!r} is installed on {inst.aircraft_registration!r}; "
                "to move it, record its removal (POST /valves/{valve_id}/removals) "
                "and its new installation (POST /valves/{valve_id}/installations).",
                [field_error(["aircraft_registration"], "valve installed elsewhere")],
            )
        if "flight_cycles" in changed and inst is None:
            raise ValveConflict(
                f"Valve {valve_id!r} is removed; its counter advances only while "
                "installed (POST /valves/{valve_id}/installations).",
                [field_error(["flight_cycles"], "valve removed")],
            )
        if not changed:
            return public(valve)
        now = utcnow()
        if "flight_cycles" in changed and installed:
            assert inst is not None
            assert inst.aircraft_registration is not None
            assert inst.aircraft_flight_cycles_at_install is not None
            ac = records.load_aircraft(session, inst.aircraft_registration, lock=True)
            offset = (
                inst.flight_cycles_at_install - inst.aircraft_flight_cycles_at_install
            )
            aircraft.reading(
                session,
                ac,
                changed.pop("flight_cycles") - offset,
                None,
                rules=rules,
            )
            session.flush()
            session.refresh(valve)
        if "flight_cycles" in changed:
            # Guarded update: a concurrent writer can never move it backwards.
            result = session.execute(
                update(Valve)
                .where(Valve.valve_id == valve_id, Valve.flight_cycles <= new_count)
                .values(**changed, revision=Valve.revision + 1, updated_at=now)
                .execution_options(synchronize_session=False)
            )
            if result.rowcount != 1:  # pragma: no cover - serialised above
                raise ValveConflict("the counter moved concurrently; retry")
            session.expire(valve)
        elif changed:
            for k, v in changed.items():
                setattr(valve, k, v)
            if "flight_cycles" not in changes or not installed:
                valve.revision += 1
            valve.updated_at = now
        if inst is not None and "position" in changed:
            inst.position = changed["position"]
        audit.record(
            session,
            who,
            "valve.update",
            "valve",
            valve_id,
            valve_id=valve_id,
            changes=changes,
        )
        session.flush()
        session.refresh(valve)
        return public(valve)
