"""Bulk counter readings: the CSV and JSON import of an aircraft fleet's
flight-cycle counters.
"""

from __future__ import annotations

import bisect
import io
from collections.abc import Iterable, Iterator
from datetime import datetime
from typing import IO, Any

from pydantic import TypeAdapter
from sqlalchemy import bindparam, insert, select, update
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    NotFoundRecord,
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
from app.records import audit, batch_stream, counter_readings, records
from app.records.audit import Who
from app.records.counter_readings import CounterRules
from app.schemas.records import (
    MAX_IMPORT_READINGS,
    CounterImport,
    CounterImportItem,
)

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
    readings = batch_stream.validated_items(
        items, "readings", validate, lambda reading, _index: reading
    )
    return CounterImport(readings=readings)


_IMPORT_ITEM: TypeAdapter[CounterImportItem] = TypeAdapter(CounterImportItem)


def _bulk_readings(
    session: Session,
    batch: CounterImport,
    found: dict[str, Aircraft],
    rules: CounterRules = records.DEFAULT_RULES,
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
            records.check_not_future(r.read_at, "read_at", [i, "read_at"])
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
    rules: CounterRules = records.DEFAULT_RULES,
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
