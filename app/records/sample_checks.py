"""The consistency checks of a batch of oil samples, against each other and the
stored ones: a later date with fewer cycles, two levels at one cycle count, a
sample id already used by an aircraft's sample (409 naming both).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import and_, func, select
from sqlalchemy.orm import Session

from app.core.errors import (
    SampleConflict,
    field_error,
)
from app.models import AircraftOilSample, OilSample
from app.records import sample_classes
from app.records.records import chunks


@dataclass(slots=True)
class _Entry:
    cycles: int
    at: datetime
    level: float
    new: sample_classes.Prepared | None
    old: Any | None

    def label(self) -> str:
        if self.new is not None:
            return self.new.label()
        return (
            f"stored sample {self.old.sample_id!r}: {self.cycles} flight cycles, "
            f"sampled {self.at.isoformat()}"
        )

    def loc(self) -> list[str | int] | None:
        if self.new is None:
            return None
        return sample_classes._loc(self.new.index, "flight_cycles")

    def sample_id(self) -> str:
        return self.new.sample_id if self.new is not None else self.old.sample_id


def _check_aircraft_ids(
    session: Session, new: Sequence[sample_classes.Prepared]
) -> None:
    """A sample id is unique across valve and aircraft samples."""
    table = AircraftOilSample.__table__
    for chunk in chunks([p.sample_id for p in new]):
        hit = session.execute(
            select(table.c.sample_id).where(table.c.sample_id.in_(chunk)).limit(1)
        ).first()
        if hit is not None:
            raise SampleConflict(
                f"Sample id {hit.sample_id!r} is already an aircraft's oil sample; "
                "a sample id cannot be reused. Nothing was stored.",
                [field_error(["sample_id"], "already used")],
            )


def _check_histories(
    session: Session,
    new: list[sample_classes.Prepared],
    replaced: set[str] | None = None,
) -> None:
    by_valve: dict[str, list[_Entry]] = {}
    for p in new:
        by_valve.setdefault(p.valve_id, []).append(
            _Entry(p.flight_cycles, p.sampled_at, p.level, p, None)
        )
    few = sorted(v for v, e in by_valve.items() if len(e) <= NEIGHBOUR_CHECK_MAX)
    for valve_id in few:
        _add_neighbours(session, valve_id, by_valve[valve_id], replaced)
    many = sorted(v for v in by_valve if v not in set(few))
    for chunk in chunks(many):
        query = select(*_ENTRY_COLUMNS).where(
            OilSample.valve_id.in_(chunk), OilSample.voided_at.is_(None)
        )
        for row in session.execute(query):
            if replaced and row.sample_id in replaced:
                continue
            by_valve[row.valve_id].append(_stored_entry(row))
    for valve_id, entries in by_valve.items():
        _check_one(valve_id, entries)


NEIGHBOUR_CHECK_MAX = 64
"""Up to this many new samples of a valve are checked against their stored
neighbours by index (three indexed reads each), more against the whole history."""


_ENTRY_COLUMNS = (
    OilSample.valve_id,
    OilSample.sample_id,
    OilSample.flight_cycles,
    OilSample.sampled_at,
    OilSample.level,
)


def _stored_entry(row: Any) -> _Entry:
    at = row.sampled_at
    if at.tzinfo is None:  # SQLite through a bare column select
        at = at.replace(tzinfo=UTC)
    return _Entry(row.flight_cycles, at, row.level, None, row)


def _add_neighbours(
    session: Session,
    valve_id: str,
    entries: list[_Entry],
    replaced: set[str] | None = None,
) -> None:
    """Add the stored samples a new one can contradict, found by the history index.

    The stored history is consistent (a later date never has fewer cycles), so
    the latest-dated sample at fewer cycles is one at the next-lower cycle count,
    the earliest-dated at more cycles one at the next-higher count, and samples
    at the same count share one level: three index reads per new sample decide,
    whatever the length of the history.
    """
    c = OilSample.flight_cycles
    # Voided samples, and those a correction in this batch replaces, are no
    # longer part of the history.
    mine = and_(
        OilSample.valve_id == valve_id,
        OilSample.voided_at.is_(None),
        OilSample.sample_id.not_in(sorted(replaced or ())),
    )
    seen: set[str] = set()
    for entry in list(entries):
        below = select(func.max(c)).where(mine, c < entry.cycles).scalar_subquery()
        above = select(func.min(c)).where(mine, c > entry.cycles).scalar_subquery()
        queries = (
            select(*_ENTRY_COLUMNS).where(mine, c == entry.cycles).limit(1),
            select(*_ENTRY_COLUMNS)
            .where(mine, c == below)
            .order_by(OilSample.sampled_at.desc())
            .limit(1),
            select(*_ENTRY_COLUMNS)
            .where(mine, c == above)
            .order_by(OilSample.sampled_at.asc())
            .limit(1),
        )
        for query in queries:
            for row in session.execute(query):
                if row.sample_id not in seen:
                    seen.add(row.sample_id)
                    entries.append(_stored_entry(row))


def _check_one(valve_id: str, entries: list[_Entry]) -> None:
    entries.sort(key=lambda e: (e.cycles, e.at))
    latest: _Entry | None = None  # latest-dated sample at fewer cycles so far
    i = 0
    while i < len(entries):
        j = i
        while j < len(entries) and entries[j].cycles == entries[i].cycles:
            j += 1
        group = entries[i:j]
        first = group[0]
        for e in group[1:]:
            if e.level != first.level:
                _conflict(
                    valve_id,
                    first,
                    e,
                    "two samples at one flight-cycle count give different "
                    f"contamination levels ({first.level:g} and {e.level:g}); resolve "
                    "which is right",
                )
        if latest is not None:
            for e in group:
                if e.at < latest.at:
                    _conflict(
                        valve_id,
                        latest,
                        e,
                        "the later-dated sample has fewer flight cycles; check the "
                        "date or the counter of one of them",
                    )
        top = max(group, key=lambda e: e.at)
        if latest is None or top.at > latest.at:
            latest = top
        i = j


def _conflict(valve_id: str, a: _Entry, b: _Entry, why: str) -> None:
    fields = [
        field_error(loc, f"contradicts sample {other.sample_id()!r}")
        for loc, other in ((a.loc(), b), (b.loc(), a))
        if loc is not None
    ]
    raise SampleConflict(
        f"Valve {valve_id!r}: {a.label()} and {b.label()} contradict: {why}. "
        "Nothing was stored.",
        fields,
    )
