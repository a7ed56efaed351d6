"""Fleet records: aircraft and their counters, installations and removals,
aircraft oil samples, shop visits, fluid events, voids and the valve's timeline.

Counters (docs/service.md, the records model): a valve's ``flight_cycles`` is
its own counter, which advances only while it is installed: on an open
installation, ``valve count = aircraft count + offset`` with ``offset =
flight_cycles_at_install - aircraft_flight_cycles_at_install``. A new aircraft
reading moves every valve installed on it (and raises their revision, so every
memoised answer is recomputed).
"""

from __future__ import annotations

import bisect
import io
from collections.abc import Iterable, Iterator, Sequence
from datetime import UTC, datetime, timedelta
from typing import IO, Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import bindparam, insert, select, update
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    NotFoundRecord,
    RecordConflict,
    UnprocessableInput,
    field_error,
    validation_detail,
    validation_fields,
)
from app.models import (
    Aircraft,
    AircraftOilSample,
    CounterReading,
    FluidEvent,
    Installation,
    OilSample,
    ShopVisit,
    Valve,
)
from app.models.base import utcnow
from app.records import aircraft_duty, audit, batch_stream, counter_readings
from app.records.audit import Who
from app.records.counter_readings import CounterRules
from app.records.supersedes import check_not_itself, check_supersedes
from app.schemas.records import (
    MAX_IMPORT_READINGS,
    AircraftCounter,
    AircraftCreate,
    AircraftOilSampleCreate,
    CounterImport,
    CounterImportItem,
    FluidEventCreate,
    InstallationCreate,
    RemovalCreate,
    ShopVisitCreate,
)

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


def aircraft_public(session: Session, registration: str) -> dict[str, Any]:
    """``GET /aircraft/{registration}``."""
    ac = load_aircraft(session, registration)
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
    rules: CounterRules = DEFAULT_RULES,
) -> str:
    """Store one counter reading: ``"moved"``, ``"stored"`` (out of order, in its
    place) or ``"unchanged"`` (already stored); 409 if it contradicts the
    aircraft's dated readings (:mod:`app.records.counter_readings`).

    A reading without ``read_at`` is dated with the service's clock; a future
    date is a 422."""
    at_loc = [*list(loc)[:-1], "read_at"]
    if read_at is not None:
        check_not_future(read_at, "read_at", at_loc)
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
    rules: CounterRules = DEFAULT_RULES,
) -> dict[str, Any]:
    """``PATCH /aircraft/{registration}``: a counter reading (one sent without
    ``read_at`` is dated by the service's clock, and the answer's
    ``read_at_source`` says so)."""
    with db.write() as session, session.begin():
        ac = load_aircraft(session, registration, lock=True)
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


COUNTER_CSV_COLUMNS = ("registration", "flight_cycles", "read_at")


def _counter_cells(header: list[str], cells: list[str]) -> dict[str, Any]:
    """One CSV row of a counter import as the fields of a reading."""
    rec: dict[str, Any] = {}
    for name, cell in zip(header, cells, strict=False):
        if cell == "":
            continue
        rec[name] = (
            int(cell)
            if name == "flight_cycles"
            and cell.isascii()
            and cell.isdigit()
            and len(cell) <= 12
            else cell
        )
    return rec


def _counter_rows(body: IO[bytes]) -> Iterator[tuple[int, Any]]:
    """The rows of a CSV counter import, header checked before any is read."""
    rows = batch_stream.CsvRows(body, MAX_IMPORT_READINGS, "readings")
    header = rows.header
    bad = [h for h in header if h not in COUNTER_CSV_COLUMNS]
    if bad or "registration" not in header or "flight_cycles" not in header:
        msg = f"columns must be {list(COUNTER_CSV_COLUMNS)} (read_at optional)"
        raise UnprocessableInput(f"CSV header: {msg}", [field_error(["header"], msg)])
    for index, (_, cells) in enumerate(rows):
        yield index, _counter_cells(header, cells)


def parse_counter_import(body: bytes | IO[bytes], content_type: str) -> CounterImport:
    """A counter import from JSON ``{"readings": [...]}`` or CSV
    (``registration,flight_cycles[,read_at]``), read as a stream: the header (or
    the JSON object's key) is checked before any reading is read, and reading
    :data:`MAX_IMPORT_READINGS` + 1 is a 413 at once."""
    stream = io.BytesIO(body) if isinstance(body, bytes | bytearray) else body
    items: Iterable[tuple[int, Any]]
    if content_type in ("text/csv", "application/csv"):
        items = _counter_rows(stream)
        validate = _IMPORT_ITEM.validate_python
    else:
        items = batch_stream.json_items(
            stream, "readings", MAX_IMPORT_READINGS, "readings"
        )
        validate = _IMPORT_ITEM.validate_json
    errors: list[dict[str, Any]] = []
    readings: list[CounterImportItem] = []
    for index, item in items:
        try:
            reading = validate(item)
        except ValidationError as exc:
            errors.extend(
                {**e, "loc": ("body", "readings", index, *e["loc"])}
                for e in exc.errors()
            )
            continue
        if not errors:
            readings.append(reading)
    if errors:
        fields = validation_fields(errors)
        raise UnprocessableInput(validation_detail(fields), fields) from None
    if not readings:
        fields = [field_error(["body", "readings"], "List should have at least 1 item")]
        raise UnprocessableInput(validation_detail(fields), fields)
    return CounterImport(readings=readings)


_IMPORT_ITEM: TypeAdapter[CounterImportItem] = TypeAdapter(CounterImportItem)


def _bulk_readings(
    session: Session,
    batch: CounterImport,
    found: dict[str, Aircraft],
    rules: CounterRules = DEFAULT_RULES,
) -> tuple[dict[str, int], int, int]:
    """Store an import's readings with a few set-wise statements: each
    aircraft's dated readings are read once, and every reading of the import is
    checked against them and the import's earlier items in memory (the rules of
    :func:`reading`), then all are inserted at once."""
    now = utcnow()
    regs = sorted(found)
    known: dict[tuple[str, int], datetime | None] = {}
    dated: dict[str, list[counter_readings.Dated]] = {reg: [] for reg in regs}
    t = CounterReading.__table__.c
    for start in range(0, len(regs), 500):
        chunk = regs[start : start + 500]
        for r in session.execute(
            select(
                t.id, t.registration, t.flight_cycles, t.read_at, t.read_at_estimated
            ).where(t.registration.in_(chunk), t.voided_at.is_(None))
        ):
            known.setdefault((r.registration, r.flight_cycles), r.read_at)
            if r.read_at is not None and not r.read_at_estimated:
                dated[r.registration].append(
                    counter_readings.Dated(r.read_at, r.flight_cycles, r.id)
                )
    for items in dated.values():
        items.sort(key=_dated_key)
    order = sorted(
        range(len(batch.readings)),
        key=lambda i: (batch.readings[i].registration, batch.readings[i].flight_cycles),
    )
    counters = {reg: ac.flight_cycles for reg, ac in found.items()}
    rows: list[dict[str, Any]] = []
    stored = unchanged = 0
    for i in order:
        r = batch.readings[i]
        key = (r.registration, r.flight_cycles)
        if key in known and (r.read_at is None or known[key] == r.read_at):
            unchanged += 1
            continue
        if r.read_at is not None:
            check_not_future(r.read_at, "read_at", [i, "read_at"])
        elif r.flight_cycles < counters[r.registration]:
            raise RecordConflict(
                f"Item {i}: aircraft {r.registration!r} is at "
                f"{counters[r.registration]} flight cycles; the counter never goes "
                f"back (got {r.flight_cycles}). Give read_at to store an older "
                "reading in its place. Nothing was stored.",
                [field_error([i, "flight_cycles"], "below the aircraft's counter")],
            )
        new = counter_readings.Dated(
            now if r.read_at is None else r.read_at, r.flight_cycles, item=i
        )
        items = dated[r.registration]
        lo = bisect.bisect_right(items, new.read_at, key=_read_at)
        hi = bisect.bisect_left(items, new.read_at, key=_read_at)
        why = counter_readings.reading_contradiction(
            new,
            items[lo - 1] if lo else None,
            items[hi] if hi < len(items) else None,
            rules.limit(found[r.registration].aircraft_type),
        )
        if why is not None:
            raise RecordConflict(
                f"Aircraft {r.registration!r}: {why}. Nothing was stored.",
                [
                    field_error(
                        [i, "flight_cycles"],
                        "contradicts the aircraft's dated counter readings",
                    )
                ],
            )
        items.insert(lo, new)
        known[key] = new.read_at
        counters[r.registration] = max(counters[r.registration], r.flight_cycles)
        rows.append(
            {
                "registration": r.registration,
                "flight_cycles": r.flight_cycles,
                "read_at": new.read_at,
                "read_at_estimated": False,
                "created_at": now,
            }
        )
        stored += 1
    if rows:
        session.execute(insert(CounterReading.__table__), rows)
    moved = {reg: fc for reg, fc in counters.items() if fc > found[reg].flight_cycles}
    if not moved:
        return moved, stored, unchanged
    table = Aircraft.__table__
    session.execute(
        update(table)
        .where(table.c.registration == bindparam("reg"))
        .values(
            flight_cycles=bindparam("fc"),
            revision=table.c.revision + 1,
            updated_at=now,
        ),
        [{"reg": reg, "fc": counters[reg]} for reg in sorted(moved)],
    )
    for reg in moved:
        session.expire(found[reg])
    valves: list[dict[str, Any]] = []
    names = sorted(moved)
    for start in range(0, len(names), 500):
        chunk = names[start : start + 500]
        for inst in session.execute(
            select(
                Installation.valve_id,
                Installation.aircraft_registration,
                Installation.flight_cycles_at_install,
                Installation.aircraft_flight_cycles_at_install,
            ).where(
                Installation.aircraft_registration.in_(chunk),
                Installation.flight_cycles_at_removal.is_(None),
                Installation.voided_at.is_(None),
            )
        ):
            count = inst.flight_cycles_at_install + (
                counters[inst.aircraft_registration]
                - inst.aircraft_flight_cycles_at_install
            )
            valves.append({"vid": inst.valve_id, "count": count})
    if valves:
        vt = Valve.__table__
        session.execute(
            update(vt)
            .where(
                vt.c.valve_id == bindparam("vid"),
                vt.c.flight_cycles < bindparam("count"),
            )
            .values(
                flight_cycles=bindparam("count"),
                revision=vt.c.revision + 1,
                updated_at=now,
            ),
            valves,
        )
    return moved, stored, unchanged


def _read_at(d: counter_readings.Dated) -> datetime:
    return d.read_at


def _dated_key(d: counter_readings.Dated) -> tuple[datetime, int]:
    return d.read_at, d.flight_cycles


def import_counters(
    db: Database,
    batch: CounterImport,
    who: Who | None,
    rules: CounterRules = DEFAULT_RULES,
) -> dict[str, Any]:
    """Store a counter import all or nothing."""
    regs = sorted({r.registration for r in batch.readings})
    with db.write() as session, session.begin():
        found: dict[str, Aircraft] = {}
        for start in range(0, len(regs), 500):
            chunk = regs[start : start + 500]
            found.update(
                (a.registration, a)
                for a in session.scalars(
                    select(Aircraft)
                    .where(Aircraft.registration.in_(chunk))
                    .order_by(Aircraft.registration)
                    .with_for_update()
                )
            )
        missing = [
            i for i, r in enumerate(batch.readings) if r.registration not in found
        ]
        if missing:
            raise NotFoundRecord(
                f"Aircraft {batch.readings[missing[0]].registration!r} (item "
                f"{missing[0]}) does not exist; register it with POST /aircraft. "
                "Nothing was stored.",
                [
                    field_error([i, "registration"], "unknown aircraft")
                    for i in missing[:20]
                ],
            )
        moved, stored, unchanged = _bulk_readings(session, batch, found, rules)
        if stored:
            audit.record(
                session,
                who,
                "aircraft.counter_import",
                "aircraft",
                "import",
                changes={
                    "readings": stored,
                    "unchanged": unchanged,
                    "aircraft": dict(sorted(moved.items())),
                },
            )
    return {"aircraft": len(moved), "readings": stored, "unchanged": unchanged}


# ------------------------------------------------------------ installations
def installation_public(i: Installation) -> dict[str, Any]:
    """The API view of an installation."""
    return {
        "id": i.id,
        "valve_id": i.valve_id,
        "placeholder": i.aircraft_registration is None,
        "aircraft_registration": i.aircraft_registration,
        "position": i.position,
        "system": i.system,
        "installed_at": i.installed_at,
        "aircraft_flight_cycles_at_install": i.aircraft_flight_cycles_at_install,
        "flight_cycles_at_install": i.flight_cycles_at_install,
        "removed_at": i.removed_at,
        "aircraft_flight_cycles_at_removal": i.aircraft_flight_cycles_at_removal,
        "flight_cycles_at_removal": i.flight_cycles_at_removal,
        "removal_reason": i.removal_reason,
        "voided": i.voided_at is not None,
        "void_reason": i.void_reason,
        "removed_for_cause": bool(i.removed_for_cause),
        "confirmed_failure": bool(i.confirmed_failure),
    }


def list_installations(session: Session, valve_id: str) -> dict[str, Any]:
    """A valve's installations in order."""
    _load_valve(session, valve_id)
    rows = session.scalars(
        select(Installation)
        .where(Installation.valve_id == valve_id)
        .order_by(Installation.flight_cycles_at_install, Installation.id)
    ).all()
    return {"data": [installation_public(i) for i in rows], "count": len(rows)}


def _load_valve(session: Session, valve_id: str, lock: bool = False) -> Valve:
    from app.prognosis.valves import not_found

    valve = session.get(Valve, valve_id, with_for_update=lock)
    if valve is None:
        raise not_found(valve_id)
    return valve


def _system_of(ac: Aircraft, system: str | None, loc: str = "system") -> str:
    systems = list(ac.systems)
    if system is None:
        return "brake" if "brake" in systems else systems[0]
    if system not in systems:
        msg = f"aircraft {ac.registration!r} has systems {systems}, not {system!r}"
        raise UnprocessableInput(f"{loc}: {msg}", [field_error([loc], msg)])
    return system


def add_installation(
    session: Session,
    valve: Valve,
    ac: Aircraft,
    *,
    position: str | None,
    system: str,
    aircraft_flight_cycles: int,
    installed_at: datetime | None,
    offset_counter: int | None = None,
) -> Installation:
    """Open an installation at the valve's counter now (in the caller's txn)."""
    start = valve.flight_cycles if offset_counter is None else offset_counter
    inst = Installation(
        valve_id=valve.valve_id,
        aircraft_registration=ac.registration,
        position=position,
        system=system,
        installed_at=installed_at,
        aircraft_flight_cycles_at_install=aircraft_flight_cycles,
        flight_cycles_at_install=start,
        created_at=utcnow(),
    )
    session.add(inst)
    return inst


def add_placeholder(session: Session, valve: Valve) -> Installation:
    """The open placeholder installation of a valve registered without aircraft."""
    inst = Installation(
        valve_id=valve.valve_id,
        aircraft_registration=None,
        position=valve.position,
        system=None,
        installed_at=valve.installed_at,
        aircraft_flight_cycles_at_install=None,
        flight_cycles_at_install=valve.flight_cycles_at_install,
        created_at=utcnow(),
    )
    session.add(inst)
    return inst


def _position_taken(
    session: Session, ac: Aircraft, system: str, position: str | None, valve_id: str
) -> None:
    """409 when another valve is installed at that position of that system."""
    if position is None:
        return
    other = session.scalars(
        select(Installation)
        .where(
            Installation.aircraft_registration == ac.registration,
            Installation.system == system,
            Installation.position == position,
            Installation.valve_id != valve_id,
            Installation.flight_cycles_at_removal.is_(None),
            Installation.voided_at.is_(None),
        )
        .limit(1)
    ).first()
    if other is not None:
        raise RecordConflict(
            f"Valve {other.valve_id!r} is installed at {position!r} of "
            f"{ac.registration!r}'s {system} system (installation {other.id}, since "
            f"{other.aircraft_flight_cycles_at_install} aircraft flight cycles); one "
            "valve per position at a time: record its removal first (POST "
            f"/valves/{other.valve_id}/removals).",
            [field_error(["position"], f"taken by valve {other.valve_id!r}")],
        )


def _check_count(
    session: Session,
    ac: Aircraft,
    what: str,
    at: datetime,
    body: InstallationCreate | RemovalCreate,
    rules: CounterRules,
) -> None:
    """An installation's or removal's aircraft count against the readings."""
    counter_readings.check_record(
        session,
        ac.registration,
        what,
        at,
        body.aircraft_flight_cycles,
        rules.limit(ac.aircraft_type),
        ["aircraft_flight_cycles"],
    )


def _read_on(
    session: Session,
    ac: Aircraft,
    at: datetime,
    body: InstallationCreate | RemovalCreate,
    rules: CounterRules,
) -> None:
    """An installation's or removal's aircraft count above the counter is a
    reading of it, dated by the record."""
    if body.aircraft_flight_cycles > ac.flight_cycles:
        reading(
            session,
            ac,
            body.aircraft_flight_cycles,
            at,
            ("aircraft_flight_cycles",),
            rules,
        )


def install(
    db: Database,
    valve_id: str,
    body: InstallationCreate,
    who: Who | None,
    rules: CounterRules = DEFAULT_RULES,
) -> tuple[dict[str, Any], bool]:
    """``POST /valves/{valve_id}/installations``: one valve per position of a
    system at a time, at an aircraft count its dated readings allow."""
    check_not_future(body.installed_at, "installed_at", ["installed_at"])
    with db.write() as session, session.begin():
        valve = _load_valve(session, valve_id, lock=True)
        ac = load_aircraft(session, body.aircraft_registration, lock=True)
        system = _system_of(ac, body.system)
        current = open_installation(session, valve_id)
        if current is not None and current.aircraft_registration is not None:
            if (
                current.aircraft_registration == ac.registration
                and current.aircraft_flight_cycles_at_install
                == body.aircraft_flight_cycles
                and current.system == system
                and current.position == body.position
            ):
                return installation_public(current), False
            raise RecordConflict(
                f"Valve {valve_id!r} is installed on {current.aircraft_registration!r} "
                f"since {current.aircraft_flight_cycles_at_install} aircraft flight "
                "cycles; record its removal first (POST /valves/{valve_id}/removals).",
                [field_error(["aircraft_registration"], "valve already installed")],
            )
        _position_taken(session, ac, system, body.position, valve_id)
        _check_count(session, ac, "the installation", body.installed_at, body, rules)
        now = utcnow()
        if current is not None:  # the placeholder ends here
            current.flight_cycles_at_removal = valve.flight_cycles
            current.removed_at = body.installed_at
            current.removal_reason = "replaced by a real installation"
        _read_on(session, ac, body.installed_at, body, rules)
        inst = add_installation(
            session,
            valve,
            ac,
            position=body.position,
            system=system,
            aircraft_flight_cycles=body.aircraft_flight_cycles,
            installed_at=body.installed_at,
        )
        session.flush()
        count = inst.flight_cycles_at_install + (
            ac.flight_cycles - body.aircraft_flight_cycles
        )
        valve.flight_cycles = max(valve.flight_cycles, count)
        valve.aircraft_registration = ac.registration
        valve.position = body.position
        valve.revision += 1
        valve.updated_at = now
        audit.record(
            session,
            who,
            "valve.install",
            "installation",
            str(inst.id),
            valve_id=valve_id,
            changes={**body.model_dump(), "system": system},
        )
        session.flush()
        return installation_public(inst), True


def remove(
    db: Database,
    valve_id: str,
    body: RemovalCreate,
    who: Who | None,
    rules: CounterRules = DEFAULT_RULES,
) -> tuple[dict[str, Any], bool]:
    """``POST /valves/{valve_id}/removals``: never before its installation, at
    an aircraft count its dated readings allow."""
    check_not_future(body.removed_at, "removed_at", ["removed_at"])
    with db.write() as session, session.begin():
        valve = _load_valve(session, valve_id, lock=True)
        current = open_installation(session, valve_id)
        if current is None or current.aircraft_registration is None:
            last = session.scalars(
                select(Installation)
                .where(
                    Installation.valve_id == valve_id,
                    Installation.aircraft_registration.is_not(None),
                    Installation.voided_at.is_(None),
                )
                .order_by(Installation.id.desc())
                .limit(1)
            ).first()
            if (
                last is not None
                and last.aircraft_flight_cycles_at_removal
                == body.aircraft_flight_cycles
                and last.removed_at == body.removed_at
            ):
                return installation_public(last), False
            raise RecordConflict(
                f"Valve {valve_id!r} is not installed on an aircraft; record an "
                "installation first (POST /valves/{valve_id}/installations).",
                [field_error(["aircraft_flight_cycles"], "valve not installed")],
            )
        assert current.aircraft_flight_cycles_at_install is not None
        assert current.aircraft_registration is not None
        if body.aircraft_flight_cycles < current.aircraft_flight_cycles_at_install:
            msg = (
                f"{body.aircraft_flight_cycles} is before the installation at "
                f"{current.aircraft_flight_cycles_at_install} aircraft flight cycles"
            )
            raise UnprocessableInput(
                f"aircraft_flight_cycles: {msg}",
                [field_error(["aircraft_flight_cycles"], msg)],
            )
        if current.installed_at is not None and body.removed_at < current.installed_at:
            msg = (
                f"{body.removed_at.isoformat()} is before the installation on "
                f"{current.installed_at.isoformat()} (installation {current.id})"
            )
            raise RecordConflict(
                f"removed_at: {msg}; check the date.",
                [field_error(["removed_at"], msg)],
            )
        ac = load_aircraft(session, current.aircraft_registration, lock=True)
        _check_count(session, ac, "the removal", body.removed_at, body, rules)
        _read_on(session, ac, body.removed_at, body, rules)
        count = current.flight_cycles_at_install + (
            body.aircraft_flight_cycles - current.aircraft_flight_cycles_at_install
        )
        later = session.execute(
            select(OilSample.sample_id, OilSample.flight_cycles)
            .where(
                OilSample.valve_id == valve_id,
                OilSample.flight_cycles > count,
                OilSample.voided_at.is_(None),
            )
            .limit(1)
        ).first()
        if later is not None:
            raise RecordConflict(
                f"Valve {valve_id!r} has sample {later.sample_id!r} at "
                f"{later.flight_cycles} flight cycles, after this removal (the "
                f"valve's count {count}); check the removal count or void the sample.",
                [
                    field_error(
                        ["aircraft_flight_cycles"], "before a sample of the valve"
                    )
                ],
            )
        current.aircraft_flight_cycles_at_removal = body.aircraft_flight_cycles
        current.flight_cycles_at_removal = count
        current.removed_at = body.removed_at
        current.removal_reason = body.reason
        current.removed_for_cause = bool(body.for_cause or body.confirmed_failure)
        current.confirmed_failure = bool(body.confirmed_failure)
        valve.flight_cycles = max(count, valve.flight_cycles_at_install)
        valve.aircraft_registration = None
        valve.position = None
        valve.revision += 1
        valve.updated_at = utcnow()
        audit.record(
            session,
            who,
            "valve.remove",
            "installation",
            str(current.id),
            valve_id=valve_id,
            changes={**body.model_dump(), "flight_cycles_at_removal": count},
        )
        session.flush()
        return installation_public(current), True


# ------------------------------------------------------- aircraft oil samples
def aircraft_sample_public(s: AircraftOilSample) -> dict[str, Any]:
    """The API view of an aircraft oil sample."""
    return {
        "sample_id": s.sample_id,
        "aircraft_registration": s.registration,
        "system": s.system,
        "sampled_at": s.sampled_at,
        "aircraft_flight_cycles": s.aircraft_flight_cycles,
        "contamination_standard": s.contamination_standard,
        "contamination_class": s.contamination_class,
        "particle_counts_per_100ml": s.particle_counts_per_100ml,
        "level": s.level,
        "supersedes": s.supersedes,
        "voided": s.voided_at is not None,
        "void_reason": s.void_reason,
        "created_at": s.created_at,
    }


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


def add_aircraft_sample(
    db: Database,
    registration: str,
    body: AircraftOilSampleCreate,
    who: Who | None,
    rules: CounterRules = DEFAULT_RULES,
) -> tuple[dict[str, Any], bool]:
    """``POST /aircraft/{registration}/oil-samples``."""
    from app.records.samples import classify

    check_not_future(body.sampled_at, "sampled_at", ["sampled_at"])
    counts = (
        None
        if body.particle_counts_per_100ml is None
        else {k: float(v) for k, v in body.particle_counts_per_100ml.items()}
    )
    name, level = classify(
        body.contamination_standard, body.contamination_class, counts, None
    )
    sampled_at = body.sampled_at.astimezone(UTC)
    with db.write() as session, session.begin():
        row, created = store_aircraft_sample(
            session,
            sample_id=body.sample_id,
            registration=registration,
            system=body.system,
            sampled_at=sampled_at,
            aircraft_flight_cycles=body.aircraft_flight_cycles,
            standard=body.contamination_standard,
            contamination_class=name,
            counts=counts,
            level=level,
            supersedes=body.supersedes,
            who=who,
            index=None,
            rules=rules,
        )
        if created:
            audit.record(
                session,
                who,
                "aircraft_oil_sample.create",
                "oil_sample",
                body.sample_id,
                changes={**body.model_dump(), "system": row.system, "level": level},
            )
        session.flush()
        return aircraft_sample_public(row), created


def store_aircraft_sample(
    session: Session,
    *,
    sample_id: str,
    registration: str,
    system: str | None,
    sampled_at: datetime,
    aircraft_flight_cycles: int,
    standard: str,
    contamination_class: str,
    counts: dict[str, float] | None,
    level: float,
    supersedes: str | None,
    who: Who | None,
    index: int | None,
    rules: CounterRules = DEFAULT_RULES,
) -> tuple[AircraftOilSample, bool]:
    """Store one aircraft-system sample in the caller's transaction (a re-send
    is a no-op; its aircraft count within what the aircraft's dated counter
    readings allow at its date). Returns (row, created)."""

    def loc(field: str) -> list[str | int]:
        return [field] if index is None else [index, field]

    check_not_future(sampled_at, "sampled_at", loc("sampled_at"))
    ac = session.get(Aircraft, registration, with_for_update=True)
    if ac is None:
        raise NotFoundRecord(
            f"Aircraft {registration!r} (sample {sample_id!r}) does not exist; "
            "register it with POST /aircraft. Nothing was stored.",
            [field_error(loc("aircraft_registration"), "unknown aircraft")],
        )
    name = _system_of(ac, system)
    content = (
        registration,
        name,
        sampled_at,
        aircraft_flight_cycles,
        standard,
        contamination_class,
        None if counts is None else sorted(counts.items()),
    )
    old = session.get(AircraftOilSample, sample_id)
    if old is not None:
        stored = (
            old.registration,
            old.system,
            old.sampled_at,
            old.aircraft_flight_cycles,
            old.contamination_standard,
            old.contamination_class,
            None
            if old.particle_counts_per_100ml is None
            else sorted(
                (k, float(v)) for k, v in old.particle_counts_per_100ml.items()
            ),
        )
        if stored == content:
            return old, False
        raise RecordConflict(
            f"Sample {sample_id!r} is already stored with other content; a "
            "sample id cannot be reused (void it and post a correction that "
            "names it in supersedes).",
            [field_error(loc("sample_id"), "stored with other content")],
        )
    if session.get(OilSample, sample_id) is not None:
        raise RecordConflict(
            f"Sample id {sample_id!r} is already a valve's sample.",
            [field_error(loc("sample_id"), "already used")],
        )
    counter_readings.check_record(
        session,
        registration,
        f"sample {sample_id!r}",
        sampled_at,
        aircraft_flight_cycles,
        rules.limit(ac.aircraft_type),
        loc("aircraft_flight_cycles"),
    )
    same = session.scalars(
        select(AircraftOilSample).where(
            AircraftOilSample.registration == registration,
            AircraftOilSample.system == name,
            AircraftOilSample.aircraft_flight_cycles == aircraft_flight_cycles,
            AircraftOilSample.voided_at.is_(None),
            AircraftOilSample.level != level,
            AircraftOilSample.sample_id != (supersedes or ""),
        )
    ).first()
    if same is not None:
        raise RecordConflict(
            f"Aircraft {registration!r} {name}: sample {same.sample_id!r} at "
            f"{same.aircraft_flight_cycles} aircraft flight cycles gives level "
            f"{same.level:g}, {sample_id!r} {level:g}; void the wrong one.",
            [field_error(loc("aircraft_flight_cycles"), "contradicts a stored sample")],
        )
    now = utcnow()
    row = AircraftOilSample(
        sample_id=sample_id,
        registration=registration,
        system=name,
        sampled_at=sampled_at,
        aircraft_flight_cycles=aircraft_flight_cycles,
        contamination_standard=standard,
        contamination_class=contamination_class,
        particle_counts_per_100ml=counts,
        level=level,
        supersedes=supersedes,
        created_by=None if who is None else who.name,
        created_at=now,
    )
    session.add(row)
    session.flush()
    if supersedes is not None:
        void_superseded(session, supersedes, sample_id, who, now)
    _bump_system(session, registration, name, now)
    return row, True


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


# ---------------------------------------------------------------- shop visits
def shop_visit_public(v: ShopVisit) -> dict[str, Any]:
    """The API view of a shop visit."""
    return {
        "visit_id": v.visit_id,
        "valve_id": v.valve_id,
        "performed_at": v.performed_at,
        "work": v.work,
        "flight_cycles": v.flight_cycles,
        "clearance_found_um": v.clearance_found_um,
        "clearance_after_um": v.clearance_after_um,
        "findings": v.findings,
        "voided": v.voided_at is not None,
        "void_reason": v.void_reason,
    }


def add_shop_visit(
    db: Database, valve_id: str, body: ShopVisitCreate, who: Who | None
) -> tuple[dict[str, Any], bool]:
    """``POST /valves/{valve_id}/shop-visits`` (the valve must be removed)."""
    check_not_future(body.performed_at, "performed_at", ["performed_at"])
    with db.write() as session, session.begin():
        valve = _load_valve(session, valve_id, lock=True)
        old = session.get(ShopVisit, body.visit_id)
        if old is not None:
            same = (
                old.valve_id == valve_id
                and old.performed_at == body.performed_at
                and old.work == body.work
                and old.clearance_found_um == body.clearance_found_um
                and old.clearance_after_um == body.clearance_after_um
                and old.findings == body.findings
            )
            if same:
                return shop_visit_public(old), False
            raise RecordConflict(
                f"Shop visit {body.visit_id!r} is already stored with other content.",
                [field_error(["visit_id"], "stored with other content")],
            )
        current = open_installation(session, valve_id)
        if current is not None and current.aircraft_registration is not None:
            raise RecordConflict(
                f"Valve {valve_id!r} is installed on "
                f"{current.aircraft_registration!r}; a shop visit needs it removed "
                "first (POST /valves/{valve_id}/removals).",
                [field_error(["visit_id"], "valve installed")],
            )
        row = ShopVisit(
            visit_id=body.visit_id,
            valve_id=valve_id,
            performed_at=body.performed_at,
            work=body.work,
            flight_cycles=valve.flight_cycles,
            clearance_found_um=body.clearance_found_um,
            clearance_after_um=body.clearance_after_um,
            findings=body.findings,
            created_at=utcnow(),
        )
        session.add(row)
        valve.revision += 1
        valve.updated_at = utcnow()
        audit.record(
            session,
            who,
            "shop_visit.create",
            "shop_visit",
            body.visit_id,
            valve_id=valve_id,
            changes={**body.model_dump(), "flight_cycles": valve.flight_cycles},
        )
        session.flush()
        return shop_visit_public(row), True


# ---------------------------------------------------------------- fluid events
def fluid_event_public(e: FluidEvent) -> dict[str, Any]:
    """The API view of a fluid event."""
    return {
        "event_id": e.event_id,
        "aircraft_registration": e.registration,
        "system": e.system,
        "kind": e.kind,
        "aircraft_flight_cycles": e.aircraft_flight_cycles,
        "performed_at": e.performed_at,
        "contamination_standard": e.contamination_standard,
        "contamination_class_after": e.contamination_class_after,
        "level_after": e.level_after,
        "voided": e.voided_at is not None,
        "void_reason": e.void_reason,
    }


def add_fluid_event(
    db: Database, registration: str, body: FluidEventCreate, who: Who | None
) -> tuple[dict[str, Any], bool]:
    """``POST /aircraft/{registration}/fluid-events``."""
    from app.records.samples import classify

    check_not_future(body.performed_at, "performed_at", ["performed_at"])
    level = None
    name = None
    if body.contamination_standard is not None:
        name, level = classify(
            body.contamination_standard, body.contamination_class_after, None, None
        )
    with db.write() as session, session.begin():
        ac = load_aircraft(session, registration, lock=True)
        system = _system_of(ac, body.system)
        old = session.get(FluidEvent, body.event_id)
        if old is not None:
            same = (
                old.registration == registration
                and old.system == system
                and old.kind == body.kind
                and old.aircraft_flight_cycles == body.aircraft_flight_cycles
                and old.performed_at == body.performed_at
                and old.level_after == level
            )
            if same:
                return fluid_event_public(old), False
            raise RecordConflict(
                f"Fluid event {body.event_id!r} is already stored with other content.",
                [field_error(["event_id"], "stored with other content")],
            )
        now = utcnow()
        row = FluidEvent(
            event_id=body.event_id,
            registration=registration,
            system=system,
            kind=body.kind,
            aircraft_flight_cycles=body.aircraft_flight_cycles,
            performed_at=body.performed_at,
            contamination_standard=body.contamination_standard,
            contamination_class_after=name,
            level_after=level,
            created_at=now,
        )
        session.add(row)
        _bump_system(session, registration, system, now)
        audit.record(
            session,
            who,
            "fluid_event.create",
            "fluid_event",
            body.event_id,
            changes={**body.model_dump(), "system": system},
        )
        session.flush()
        return fluid_event_public(row), True
