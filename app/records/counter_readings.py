"""An aircraft's counter readings as dated records, and the rules they obey.

A reading is a date and a count. Against the aircraft's other dated readings
(neither voided nor with an estimated date) a new reading

- never goes back: no reading at or before its date has a higher count, none at
  or after it a lower one (the counter never decreases in ``read_at`` order);
- is flown: the count gained since the reading before it (and until the one
  after it) is at most the aircraft type's limit in flight cycles per day times
  the days between them plus :data:`DATE_MARGIN`.

A record written at an aircraft count and a date (an installation, a removal, an
aircraft oil sample) lies within what the readings allow at its date: between
the reading before it and the reading after it, give or take what the aircraft
can fly in the days between plus :data:`DATE_MARGIN` (a record's date is the
day it was written down, give or take a day).

A contradiction is a 409 that names the readings.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import false, func, select, update
from sqlalchemy.orm import Session

from app.core.errors import RecordConflict, field_error
from app.models import Aircraft, CounterReading, Installation, Valve

DATE_MARGIN = timedelta(days=1)
"""How far a reading's or a record's date may be off. [days]"""
DEFAULT_MAX_CYCLES_PER_DAY = 40.0
"""Flight cycles per day no aircraft flies more than (one cycle every 36
minutes around the clock). [flight cycles / day]"""


@dataclass(frozen=True, slots=True)
class CounterRules:
    """The utilisation limit: per aircraft type, else the configured default.

    Attributes
    ----------
    max_cycles_per_day : float
        Default limit. [flight cycles / day]
    by_aircraft_type : mapping of str to float
        Limits of named aircraft types. [flight cycles / day]
    """

    max_cycles_per_day: float = DEFAULT_MAX_CYCLES_PER_DAY
    by_aircraft_type: Mapping[str, float] = field(default_factory=dict)

    def limit(self, aircraft_type: str | None) -> float:
        """The limit of an aircraft type. [flight cycles / day]"""
        if aircraft_type is not None and aircraft_type in self.by_aircraft_type:
            return float(self.by_aircraft_type[aircraft_type])
        return float(self.max_cycles_per_day)

    @classmethod
    def of(cls, settings: Any) -> CounterRules:
        """The rules of the service's settings."""
        return cls(
            max_cycles_per_day=settings.max_cycles_per_day,
            by_aircraft_type=dict(settings.max_cycles_per_day_by_aircraft_type),
        )


@dataclass(frozen=True, slots=True)
class Dated:
    """A dated count: a stored reading (``id``) or one being written."""

    read_at: datetime
    flight_cycles: int
    id: int | None = None
    item: int | None = None
    """Its index in the batch being written."""

    def describe(self) -> str:
        """How a message names it."""
        what = "this reading"
        if self.id is not None:
            what = f"reading {self.id}"
        elif self.item is not None:
            what = f"item {self.item}"
        return (
            f"{what} ({self.flight_cycles} flight cycles at {self.read_at.isoformat()})"
        )


def _days(a: datetime, b: datetime) -> float:
    return abs((b - a).total_seconds()) / 86400.0


def _margin_days() -> float:
    return DATE_MARGIN.total_seconds() / 86400.0


def reading_contradiction(
    new: Dated, before: Dated | None, after: Dated | None, limit: float
) -> str | None:
    """Why ``new`` contradicts its neighbours by date (None if it does not).

    Parameters
    ----------
    new : Dated
        The reading being written.
    before, after : Dated or None
        The latest dated reading at or before it, the earliest at or after it.
    limit : float
        The aircraft type's utilisation limit. [flight cycles / day]
    """
    m = _margin_days()
    for earlier, later in ((before, new), (new, after)):
        if earlier is None or later is None:
            continue
        if later.flight_cycles < earlier.flight_cycles:
            return (
                f"{later.describe()} is below {earlier.describe()}, read no later "
                "than it: the counter never goes back in read_at order"
            )
        gained = later.flight_cycles - earlier.flight_cycles
        days = _days(earlier.read_at, later.read_at)
        if gained > limit * (days + m):
            return (
                f"{later.describe()} is {gained} flight cycles above "
                f"{earlier.describe()}, {days:.2f} days earlier: more than the "
                f"{limit:g} flight cycles a day (plus one day's margin) an aircraft "
                "of this type flies"
            )
    return None


def allowed_range(
    at: datetime, before: Dated | None, after: Dated | None, limit: float
) -> tuple[float, float]:
    """The aircraft counts the readings allow at ``at``. [flight cycles]

    From the reading before: at least its count less a margin's flying, at most
    its count plus the limit's flying since; from the reading after: at most its
    count plus a margin's flying, at least its count less the limit's flying
    until then.
    """
    m = _margin_days()
    lo, hi = -float("inf"), float("inf")
    if before is not None:
        lo = max(lo, before.flight_cycles - limit * m)
        hi = min(hi, before.flight_cycles + limit * (_days(before.read_at, at) + m))
    if after is not None:
        hi = min(hi, after.flight_cycles + limit * m)
        lo = max(lo, after.flight_cycles - limit * (_days(at, after.read_at) + m))
    return lo, hi


_LIVE = (
    CounterReading.voided_at.is_(None),
    CounterReading.read_at.is_not(None),
    CounterReading.read_at_estimated.is_(false()),
)


def _dated(row: CounterReading | None) -> Dated | None:
    if row is None or row.read_at is None:
        return None
    return Dated(row.read_at, row.flight_cycles, row.id)


def neighbours(
    session: Session, registration: str, at: datetime
) -> tuple[Dated | None, Dated | None]:
    """The aircraft's latest dated reading at or before ``at`` and its earliest
    at or after it (voided readings and estimated dates left out)."""
    base = select(CounterReading).where(
        CounterReading.registration == registration, *_LIVE
    )
    before = session.scalars(
        base.where(CounterReading.read_at <= at)
        .order_by(CounterReading.read_at.desc(), CounterReading.flight_cycles.desc())
        .limit(1)
    ).first()
    after = session.scalars(
        base.where(CounterReading.read_at >= at)
        .order_by(CounterReading.read_at, CounterReading.flight_cycles)
        .limit(1)
    ).first()
    return _dated(before), _dated(after)


def check_reading(
    session: Session,
    registration: str,
    new: Dated,
    limit: float,
    loc: list[str | int],
) -> None:
    """409 naming both readings when ``new`` contradicts the stored ones."""
    before, after = neighbours(session, registration, new.read_at)
    why = reading_contradiction(new, before, after, limit)
    if why is not None:
        raise RecordConflict(
            f"Aircraft {registration!r}: {why}. Check the count and the date, or "
            "void the wrong reading (POST /counter-readings/{reading_id}/void).",
            [field_error(loc, "contradicts the aircraft's dated counter readings")],
        )


def check_record(
    session: Session,
    registration: str,
    what: str,
    at: datetime,
    aircraft_flight_cycles: int,
    limit: float,
    loc: list[str | int],
) -> None:
    """409 naming the readings when a record's aircraft count at ``at`` is
    outside what the aircraft's dated readings allow (:func:`allowed_range`)."""
    before, after = neighbours(session, registration, at)
    lo, hi = allowed_range(at, before, after, limit)
    if lo <= aircraft_flight_cycles <= hi:
        return
    named = " and ".join(d.describe() for d in (before, after) if d is not None)
    raise RecordConflict(
        f"Aircraft {registration!r}: {what} at {aircraft_flight_cycles} aircraft "
        f"flight cycles on {at.isoformat()} is outside what its counter readings "
        f"allow at that date ({max(lo, 0):.0f} to {hi:.0f}: {named}, with one "
        f"day's margin at {limit:g} flight cycles a day). Check the count and the "
        "date.",
        [field_error(loc, f"outside {max(lo, 0):.0f} to {hi:.0f} at that date")],
    )


def public(r: CounterReading) -> dict[str, Any]:
    """The API view of a counter reading."""
    return {
        "id": r.id,
        "registration": r.registration,
        "flight_cycles": r.flight_cycles,
        "read_at": r.read_at,
        "read_at_estimated": bool(r.read_at_estimated),
        "created_at": r.created_at,
        "voided": r.voided_at is not None,
        "void_reason": r.void_reason,
        "voided_by": r.voided_by,
        "voided_at": r.voided_at,
    }


def list_readings(session: Session, registration: str) -> dict[str, Any]:
    """``GET /aircraft/{registration}/counter-readings``: every reading, voided
    ones included, in ``read_at`` order (then count)."""
    rows = session.scalars(
        select(CounterReading)
        .where(CounterReading.registration == registration)
        .order_by(
            CounterReading.read_at, CounterReading.flight_cycles, CounterReading.id
        )
    ).all()
    return {
        "registration": registration,
        "data": [public(r) for r in rows],
        "count": len(rows),
    }


# ------------------------------------------------------------------- voids
def find_locked(session: Session, record_id: str) -> CounterReading | None:
    """The reading (its aircraft locked first, the order every counter write
    takes), or None."""
    try:
        pk = int(record_id)
    except ValueError:
        return None
    row = session.get(CounterReading, pk)
    if row is None:
        return None
    session.get(Aircraft, row.registration, with_for_update=True)
    return session.get(CounterReading, pk, with_for_update=True, populate_existing=True)


def _live_max(session: Session, registration: str, without: int) -> int | None:
    return session.scalar(
        select(func.max(CounterReading.flight_cycles)).where(
            CounterReading.registration == registration,
            CounterReading.voided_at.is_(None),
            CounterReading.id != without,
        )
    )


def check_void(session: Session, row: CounterReading, who: Any) -> None:
    """409 when the aircraft's counter cannot do without the reading: it is
    its last one, or a valve's open installation starts above what remains."""
    rest = _live_max(session, row.registration, row.id)
    if rest is None:
        raise RecordConflict(
            f"Reading {row.id} is aircraft {row.registration!r}'s only counter "
            "reading; post the right one first, then void this one.",
            [field_error(["path", "reading_id"], "the aircraft's only reading")],
        )
    inst = session.scalars(
        select(Installation)
        .where(
            Installation.aircraft_registration == row.registration,
            Installation.flight_cycles_at_removal.is_(None),
            Installation.voided_at.is_(None),
            Installation.aircraft_flight_cycles_at_install > rest,
        )
        .limit(1)
    ).first()
    if inst is not None:
        raise RecordConflict(
            f"Reading {row.id} cannot be voided: valve {inst.valve_id!r} was "
            f"installed at {inst.aircraft_flight_cycles_at_install} aircraft flight "
            f"cycles, above the {rest} the other readings reach; void or correct "
            f"that installation first (POST /installations/{inst.id}/void).",
            [field_error(["path", "reading_id"], "an installation counts on it")],
        )


def apply_void(session: Session, row: CounterReading, now: datetime) -> dict[str, Any]:
    """The counter as if the reading had never been posted: the highest of the
    others, and every valve installed on the aircraft moved with it."""
    rest = _live_max(session, row.registration, row.id)
    assert rest is not None  # check_void
    ac = session.get(Aircraft, row.registration, with_for_update=True)
    assert ac is not None
    before = ac.flight_cycles
    ac.flight_cycles = rest
    ac.revision += 1
    ac.updated_at = now
    for inst in session.scalars(
        select(Installation).where(
            Installation.aircraft_registration == row.registration,
            Installation.flight_cycles_at_removal.is_(None),
            Installation.voided_at.is_(None),
        )
    ):
        assert inst.aircraft_flight_cycles_at_install is not None
        count = inst.flight_cycles_at_install + (
            rest - inst.aircraft_flight_cycles_at_install
        )
        session.execute(
            update(Valve)
            .where(Valve.valve_id == inst.valve_id)
            .values(flight_cycles=count, revision=Valve.revision + 1, updated_at=now)
            .execution_options(synchronize_session=False)
        )
    return {
        "registration": row.registration,
        "reading": {"flight_cycles": row.flight_cycles, "read_at": row.read_at},
        "aircraft_flight_cycles": [before, rest],
    }
