"""Valves: register, read, list, update the counter."""

from __future__ import annotations

from typing import Any

from sqlalchemy import bindparam, func, select, update
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    UnprocessableInput,
    ValveConflict,
    ValveNotFound,
    field_error,
)
from app.models import OilSample, Valve
from app.models.base import utcnow
from app.schemas.valve import ValveCreate, ValvePublic, ValveUpdate
from app.services import life
from app.services.retry import retry_on_integrity_error
from app.services.state import ServiceState
from app.services.valve_types import TypeRegistry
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


def not_found(valve_id: str) -> ValveNotFound:
    """The 404 for an unknown valve."""
    return ValveNotFound(
        f"Valve {valve_id!r} does not exist; register it with POST /valves."
    )


def load(session: Session, valve_id: str) -> Valve:
    """The valve row (404 if unknown)."""
    valve = session.get(Valve, valve_id)
    if valve is None:
        raise not_found(valve_id)
    return valve


def create(
    db: Database,
    registry: TypeRegistry,
    body: ValveCreate,
    state: ServiceState | None = None,
) -> tuple[dict[str, Any], bool]:
    """Register a valve; an identical re-send is a no-op. Returns (valve, created).

    With ``state``, an initial clearance other than the type's is checked against
    the range the type's wear model covers (422 otherwise).
    """
    with db.read() as session:
        vt = registry.resolve(session, body.valve_type)
    initial = body.initial_clearance_um
    if initial is None:
        initial = vt.pilot.initial_clearance / MICROMETRE
    elif state is not None:
        # Outside the write transaction: it may compute (and persist) the type's
        # wear table once.
        life.check_installable(state, body.valve_type, vt, initial)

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
        return public(valve), True

    return retry_on_integrity_error(attempt)


_BY_ID = select(Valve.__table__).where(Valve.__table__.c.valve_id == bindparam("id"))


def get(session: Session, valve_id: str) -> dict[str, Any]:
    """One valve."""
    return public(load(session, valve_id))


def get_fast(db: Database, valve_id: str) -> dict[str, Any]:
    """One valve (a primary-key read through Core: the hot read path)."""
    with db.single_read() as conn:
        row = conn.execute(_BY_ID, {"id": valve_id}).first()
    if row is None:
        raise not_found(valve_id)
    m = row._mapping
    return {f: m[f] for f in PUBLIC_FIELDS}


def get_json(state: ServiceState, valve_id: str) -> bytes:
    """One valve as JSON bytes, validated by the response schema (hot path).

    The bytes are memoised per ``(valve_id, revision)``: a request that finds them
    costs one read of the revision (every change to the valve raises it).
    """
    revision = state.valve_revision(valve_id=valve_id)
    if revision is None:
        raise not_found(valve_id)
    hit: bytes | None = state.answers.get(("valve-json", valve_id, revision))
    if hit is not None:
        return hit
    row = get_fast(state.db, valve_id)
    data = ValvePublic.model_validate(row).model_dump_json().encode()
    state.answers.put(("valve-json", valve_id, row["revision"]), data)
    return data


def list_valves(
    session: Session, *, aircraft_registration: str | None, limit: int, offset: int
) -> dict[str, Any]:
    """A page of valves, ordered by id, optionally of one aircraft."""
    query = select(Valve)
    count_query = select(func.count()).select_from(Valve)
    if aircraft_registration is not None:
        query = query.where(Valve.aircraft_registration == aircraft_registration)
        count_query = count_query.where(
            Valve.aircraft_registration == aircraft_registration
        )
    rows = session.scalars(query.order_by(Valve.valve_id).limit(limit).offset(offset))
    return {
        "data": [public(v) for v in rows],
        "count": session.scalar(count_query) or 0,
        "limit": limit,
        "offset": offset,
    }


def patch(db: Database, valve_id: str, body: ValveUpdate) -> dict[str, Any]:
    """Update identity fields and/or the counter (which never decreases)."""
    changes = body.model_dump(exclude_unset=True)
    if "flight_cycles" in changes and changes["flight_cycles"] is None:
        raise UnprocessableInput(
            "flight_cycles cannot be null.",
            [field_error(["flight_cycles"], "must be an integer")],
        )
    with db.write() as session, session.begin():
        valve = session.get(Valve, valve_id, with_for_update=True)
        if valve is None:
            raise not_found(valve_id)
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
                .where(OilSample.valve_id == valve_id)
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
        if changed:
            if new_count is not None:
                # Guarded update: a concurrent writer can never move it backwards.
                result = session.execute(
                    update(Valve)
                    .where(Valve.valve_id == valve_id, Valve.flight_cycles <= new_count)
                    .values(
                        **changed,
                        revision=Valve.revision + 1,
                        updated_at=utcnow(),
                    )
                    .execution_options(synchronize_session=False)
                )
                if result.rowcount != 1:  # pragma: no cover - serialised above
                    raise ValveConflict("the counter moved concurrently; retry")
                session.expire(valve)
            else:
                for k, v in changed.items():
                    setattr(valve, k, v)
                valve.revision += 1
                valve.updated_at = utcnow()
        session.flush()
        session.refresh(valve)
        return public(valve)
