"""Shared row helpers of the records: the clock check, the not-found errors and
loaders of aircraft and valves, chunked reads, raising revisions, voiding
superseded rows.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.core.errors import (
    NotFoundRecord,
    RecordConflict,
    UnprocessableInput,
    ValveNotFound,
    field_error,
)
from app.models import (
    Aircraft,
    AircraftOilSample,
    Installation,
    OilSample,
    Valve,
)
from app.models.base import utcnow
from app.records import audit
from app.records.audit import Who
from app.records.counter_readings import CounterRules
from app.records.supersedes import check_not_itself, check_supersedes

DEFAULT_RULES = CounterRules()
"""The utilisation limit when the caller has no settings at hand."""


CLOCK_TOLERANCE = timedelta(minutes=10)
"""How far in the future a sample or event date may be (clock skew)."""


def check_not_future(at: datetime, field: str, loc: Sequence[str | int]) -> None:
    """422 for a date beyond now plus :data:`CLOCK_TOLERANCE`."""
    if at > utcnow() + CLOCK_TOLERANCE:
        msg = (
            f"{at.isoformat()} is in the future (more than "
            f"{int(CLOCK_TOLERANCE.total_seconds() // 60)} minutes ahead of the "
            "service's clock); check the date"
        )
        raise UnprocessableInput(f"{field}: {msg}", [field_error(list(loc), msg)])


# --------------------------------------------------------------------- aircraft
def _aircraft_not_found(registration: str) -> NotFoundRecord:
    return NotFoundRecord(
        f"Aircraft {registration!r} does not exist; register it with POST /aircraft."
    )


def load_aircraft(session: Session, registration: str, lock: bool = False) -> Aircraft:
    """The aircraft row (404 if unknown)."""
    ac = session.get(Aircraft, registration, with_for_update=lock)
    if ac is None:
        raise _aircraft_not_found(registration)
    return ac


def open_installation(session: Session, valve_id: str) -> Installation | None:
    """The valve's open installation (real or placeholder), if any."""
    return session.scalars(
        select(Installation)
        .where(
            Installation.valve_id == valve_id,
            Installation.flight_cycles_at_removal.is_(None),
            Installation.voided_at.is_(None),
        )
        .order_by(Installation.id.desc())
        .limit(1)
    ).first()


def not_found(valve_id: str) -> ValveNotFound:
    """The 404 for an unknown valve."""
    return ValveNotFound(
        f"Valve {valve_id!r} does not exist; register it with POST /valves."
    )


def _load_valve(session: Session, valve_id: str, lock: bool = False) -> Valve:
    valve = session.get(Valve, valve_id, with_for_update=lock)
    if valve is None:
        raise not_found(valve_id)
    return valve


def _bump_system(
    session: Session, registration: str, system: str, now: datetime
) -> None:
    """Raise the revision of every valve ever installed on the system."""
    ids = select(Installation.valve_id).where(
        Installation.aircraft_registration == registration,
        Installation.system == system,
    )
    session.execute(
        update(Valve)
        .where(Valve.valve_id.in_(ids))
        .values(revision=Valve.revision + 1, updated_at=now)
        .execution_options(synchronize_session=False)
    )


# -------------------------------------------------------------------- voids
# The void of every record kind is app.records.voids; these are its parts that
# the sample writes here use too (a correction voids the sample it supersedes).
def mark_void(row: Any, reason: str, who: Who | None, now: datetime) -> None:
    """Set a record's void fields (kept, excluded from every answer)."""
    row.voided_at = now
    row.void_reason = reason
    row.voided_by = None if who is None else who.name


CHUNK = 500
"""Ids per ``IN (...)`` list of a bulk statement (well under every driver's limit)."""


def chunks(values: Sequence[Any]) -> Iterator[Sequence[Any]]:
    """``values`` in slices of :data:`CHUNK` (one bulk statement each)."""
    for start in range(0, len(values), CHUNK):
        yield values[start : start + CHUNK]


def touch_valves(session: Session, valve_ids: Iterable[str], now: datetime) -> None:
    """Raise the revision of every valve in ``valve_ids`` (a batch's writes)."""
    for chunk in chunks(sorted(set(valve_ids))):
        session.execute(
            update(Valve)
            .where(Valve.valve_id.in_(chunk))
            .values(revision=Valve.revision + 1, updated_at=now)
            .execution_options(synchronize_session=False)
        )


def touch_valve(session: Session, valve_id: str, now: datetime) -> None:
    """Raise the valve's revision (every memoised answer is recomputed)."""
    session.execute(
        update(Valve)
        .where(Valve.valve_id == valve_id)
        .values(revision=Valve.revision + 1, updated_at=now)
        .execution_options(synchronize_session=False)
    )


def find_sample(session: Session, sample_id: str, lock: bool = False) -> Any | None:
    """A valve's or an aircraft system's sample, or None."""
    row = session.get(OilSample, sample_id, with_for_update=lock)
    if row is None:
        return session.get(AircraftOilSample, sample_id, with_for_update=lock)
    return row


def touch_record(session: Session, row: Any, now: datetime) -> None:
    """Raise the revision of the valves a record applies to: its valve's (a
    valve's sample, a shop visit), or every valve of its aircraft system's (a
    system's sample, a fluid event)."""
    valve_id = getattr(row, "valve_id", None)
    if valve_id is not None:
        touch_valve(session, valve_id, now)
    else:
        _bump_system(session, row.registration, row.system, now)


def void_superseded(
    session: Session, sample_id: str, by: str, who: Who | None, now: datetime
) -> None:
    """Void the sample a correction names (404 if unknown, 409 if already voided;
    the void rules of :mod:`app.records.supersedes`)."""
    check_not_itself(by, sample_id, ["supersedes"])
    row = find_sample(session, sample_id, lock=True)
    if row is None:
        raise NotFoundRecord(
            f"Sample {by!r} supersedes {sample_id!r}, which does not exist. "
            "Nothing was stored.",
            [field_error(["supersedes"], "unknown sample")],
        )
    new = find_sample(session, by)
    if new is not None:
        check_supersedes(row, new, who)
    if row.voided_at is not None:
        raise RecordConflict(
            f"Sample {by!r} supersedes {sample_id!r}, which is already voided "
            f"({row.void_reason!r}). Nothing was stored.",
            [field_error(["supersedes"], "already voided")],
        )
    reason = f"superseded by {by}"
    mark_void(row, reason, who, now)
    touch_record(session, row, now)
    audit.record(
        session,
        who,
        "oil_sample.void",
        "oil_sample",
        sample_id,
        valve_id=getattr(row, "valve_id", None),
        changes={"reason": reason},
    )
