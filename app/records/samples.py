"""Oil-sample ingestion: single, JSON batch and CSV batch, all or nothing.

Rules (api.md):

- a batch is stored completely or not at all (one write transaction, which on
  SQLite starts with BEGIN IMMEDIATE and on PostgreSQL locks the valves touched);
- re-sending an identical sample (same id, same content) is a no-op
  (``unchanged``); the same id with other content is a 409;
- a sample whose date and cycle count contradict another sample of its valve (a
  later date with fewer cycles) is a 409 naming both; so are two samples at one
  cycle count with different levels; a late result for earlier cycles is fine;
- a class is validated against its standard, or derived from particle counts; a
  given class that disagrees with the counts is a 422.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import IO, Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import and_, func, insert, select
from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    SampleConflict,
    UnprocessableInput,
    ValveNotFound,
    field_error,
    validation_detail,
    validation_fields,
)
from app.models import AircraftOilSample, OilSample, Valve
from app.models.base import utcnow
from app.records import audit, batch_stream
from app.records.audit import Who
from app.records.records import (
    check_not_future,
    chunks,
    store_aircraft_sample,
    touch_valves,
    void_superseded,
)
from app.schemas.oil_sample import OilSampleBase, OilSampleBatchItem
from engine import contamination
from engine.exceptions import InputRangeError

ISO_COUNT_KEYS = {">4": "count_4um", ">6": "count_6um", ">14": "count_14um"}


@dataclass(slots=True)
class Prepared:
    """A validated sample, ready to compare and store."""

    index: int | None
    valve_id: str
    sample_id: str
    sampled_at: datetime
    flight_cycles: int
    contamination_standard: str
    contamination_class: str
    particle_counts_per_100ml: dict[str, float] | None
    level: float
    supersedes: str | None = None
    aircraft_registration: str | None = None
    system: str | None = None
    lab_metadata: dict[str, str] | None = None
    """Extra columns of a lab file, kept with the sample (never used by the model;
    not part of a re-send's identity)."""

    def content(self) -> tuple[Any, ...]:
        """What must match for a re-send to be a no-op."""
        return (
            self.valve_id,
            self.sampled_at,
            self.flight_cycles,
            self.contamination_standard,
            self.contamination_class,
            _counts_key(self.particle_counts_per_100ml),
        )

    def row(self, now: datetime) -> dict[str, Any]:
        """Column values for the insert."""
        return {
            "sample_id": self.sample_id,
            "valve_id": self.valve_id,
            "sampled_at": self.sampled_at,
            "flight_cycles": self.flight_cycles,
            "contamination_standard": self.contamination_standard,
            "contamination_class": self.contamination_class,
            "particle_counts_per_100ml": self.particle_counts_per_100ml,
            "level": self.level,
            "supersedes": self.supersedes,
            "created_by": None,
            "lab_metadata": self.lab_metadata,
            "created_at": now,
        }

    def label(self) -> str:
        """How a message names this sample."""
        where = "" if self.index is None else f" (item {self.index})"
        return (
            f"sample {self.sample_id!r}{where}: {self.flight_cycles} flight cycles, "
            f"sampled {self.sampled_at.isoformat()}"
        )


def _counts_key(counts: dict[str, Any] | None) -> Any:
    if counts is None:
        return None
    return tuple(sorted((k, float(v)) for k, v in counts.items()))


def _stored_content(s: Any) -> tuple[Any, ...]:
    return (
        s.valve_id,
        s.sampled_at,
        s.flight_cycles,
        s.contamination_standard,
        s.contamination_class,
        _counts_key(s.particle_counts_per_100ml),
    )


_CONTENT_FIELDS = (
    "valve_id",
    "sampled_at",
    "flight_cycles",
    "contamination_standard",
    "contamination_class",
    "particle_counts_per_100ml",
)


def _shown(value: Any) -> str:
    return value.isoformat() if isinstance(value, datetime) else repr(value)


def _resent_conflict(old: Any, p: Prepared) -> SampleConflict:
    """409 for a sample id re-sent with other content, naming each field that
    differs with the stored and the sent value (a change of the lab metadata
    alone included: a re-send never corrects it silently)."""
    stored = dict(zip(_CONTENT_FIELDS, _stored_content(old), strict=True))
    sent = dict(zip(_CONTENT_FIELDS, p.content(), strict=True))
    stored["lab_metadata"] = old.lab_metadata or None
    sent["lab_metadata"] = p.lab_metadata or None
    differing = [k for k in stored if stored[k] != sent[k]]
    what = "; ".join(
        f"{k}: stored {_shown(stored[k])}, sent {_shown(sent[k])}" for k in differing
    )
    return SampleConflict(
        f"Sample {p.sample_id!r} is already stored with other content ({what}); a "
        "sample id cannot be reused: void it and post the correction under a new id "
        "naming it in supersedes. Nothing was stored.",
        [
            field_error(
                _loc(p.index, k),
                f"stored {_shown(stored[k])}, sent {_shown(sent[k])}",
            )
            for k in differing
        ],
    )


# ------------------------------------------------------------------ validation
def _loc(index: int | None, field: str) -> list[str | int]:
    return [field] if index is None else [index, field]


def _bad(index: int | None, field: str, msg: str) -> UnprocessableInput:
    where = field if index is None else f"item {index} {field}"
    return UnprocessableInput(f"{where}: {msg}", [field_error(_loc(index, field), msg)])


def classify(
    standard: str,
    contamination_class: str | None,
    counts: dict[str, float] | None,
    index: int | None = None,
) -> tuple[str, float]:
    """The class name and erosion level of a sample (422 on bad input).

    With particle counts the level is the continuous one they measure
    (:func:`engine.contamination.measured_level`); with a class only, the class's
    level :math:`k`.
    """
    derived = None
    if counts is not None:
        try:
            if standard == "ISO4406":
                unknown = sorted(set(counts) - set(ISO_COUNT_KEYS))
                if unknown or ">6" not in counts or ">14" not in counts:
                    raise _bad(
                        index,
                        "particle_counts_per_100ml",
                        "ISO4406 takes cumulative counts per 100 mL at '>4' "
                        "(optional), '>6' and '>14' µm(c)",
                    )
                derived = contamination.iso4406_code(
                    counts[">4"] / 100.0 if ">4" in counts else None,
                    counts[">6"] / 100.0,
                    counts[">14"] / 100.0,
                )
            else:
                derived = contamination.class_from_counts(standard, counts)
        except InputRangeError as exc:
            msg = f"{exc.value!r} is not allowed: expected {exc.allowed} (per 100 mL)"
            raise _bad(index, "particle_counts_per_100ml", msg) from None
    given = None
    if contamination_class is not None:
        try:
            given = contamination.parse_class(standard, contamination_class)
        except InputRangeError as exc:
            raise _bad(
                index,
                "contamination_class",
                f"{contamination_class!r} is not a {standard} class: expected "
                f"{exc.allowed}",
            ) from None
    if given is not None and derived is not None:
        if given.level != derived.level or (
            standard == "ISO4406" and given.name != derived.name
        ):
            raise _bad(
                index,
                "contamination_class",
                f"class {given.name!r} disagrees with the particle counts, which give "
                f"class {derived.name!r}",
            )
    chosen = given if given is not None else derived
    assert chosen is not None  # the schema requires one of them
    if counts is not None:
        # the level as measured: continuous, within the class (model.md,
        # "Contamination as measured"); the counts were validated above
        return chosen.name, contamination.measured_level(standard, counts)
    return chosen.name, float(chosen.level)


def prepare(item: OilSampleBase, valve_id: str, index: int | None) -> Prepared:
    """Validate one sample's content against the contamination standards."""
    counts = (
        None
        if item.particle_counts_per_100ml is None
        else {k: float(v) for k, v in item.particle_counts_per_100ml.items()}
    )
    name, level = classify(
        item.contamination_standard, item.contamination_class, counts, index
    )
    return Prepared(
        index=index,
        valve_id=valve_id,
        sample_id=item.sample_id,
        sampled_at=item.sampled_at.astimezone(UTC),
        flight_cycles=item.flight_cycles,
        contamination_standard=item.contamination_standard,
        contamination_class=name,
        particle_counts_per_100ml=counts,
        level=level,
        supersedes=item.supersedes,
    )


# --------------------------------------------------------------------- parsing
def prepare_item(item: OilSampleBatchItem, index: int) -> Prepared:
    """A batch item (of a valve, or of an aircraft's system) as a Prepared."""
    if item.aircraft_registration is None:
        assert item.valve_id is not None
        return prepare(item, item.valve_id, index)
    counts = (
        None
        if item.particle_counts_per_100ml is None
        else {k: float(v) for k, v in item.particle_counts_per_100ml.items()}
    )
    name, level = classify(
        item.contamination_standard, item.contamination_class, counts, index
    )
    assert item.aircraft_flight_cycles is not None
    return Prepared(
        index=index,
        # Not a valve: a key no valve id can be (ids have no control characters),
        # so a batch's repeats compare by aircraft and system too.
        valve_id=f"{item.aircraft_registration}\x00{item.system or ''}",
        sample_id=item.sample_id,
        sampled_at=item.sampled_at.astimezone(UTC),
        flight_cycles=item.aircraft_flight_cycles,
        contamination_standard=item.contamination_standard,
        contamination_class=name,
        particle_counts_per_100ml=counts,
        level=level,
        supersedes=item.supersedes,
        aircraft_registration=item.aircraft_registration,
        system=item.system,
    )


def parse_json_batch(body: bytes | IO[bytes], max_samples: int) -> list[Prepared]:
    """Validate a JSON batch body, read as a stream (:func:`batch_stream.json_items`:
    the opening first, a 413 at item ``max_samples + 1``)."""
    stream = io.BytesIO(body) if isinstance(body, bytes | bytearray) else body
    errors: list[dict[str, Any]] = []
    prepared: list[Prepared] = []
    for index, text in batch_stream.json_items(stream, "samples", max_samples):
        try:
            item = _BATCH_ITEM.validate_json(text)
        except ValidationError as exc:
            errors.extend(
                {**e, "loc": ("body", "samples", index, *e["loc"])}
                for e in exc.errors()
            )
            continue
        if not errors:
            prepared.append(prepare_item(item, index))
    if errors:
        fields = validation_fields(errors)
        raise UnprocessableInput(validation_detail(fields), fields) from None
    if not prepared:
        fields = [field_error(["body", "samples"], "List should have at least 1 item")]
        raise UnprocessableInput(validation_detail(fields), fields)
    return prepared


_BATCH_ITEM: TypeAdapter[OilSampleBatchItem] = TypeAdapter(OilSampleBatchItem)


# ------------------------------------------------------------------- ingestion
def ingest(
    db: Database, items: Sequence[Prepared], who: Who | None = None
) -> tuple[int, int]:
    """Store the samples all or nothing. Returns ``(created, unchanged)``.

    ``who`` (the key) is recorded as the samples' author and in the audit trail.
    """
    unique, duplicates = _dedupe(items)
    for attempt in range(3):
        try:
            created = _store(db, unique, who)
            return created, len(unique) - created + duplicates
        except IntegrityError:
            # A concurrent writer stored one of these ids first (PostgreSQL);
            # the retry sees it and treats it as a re-send or a conflict.
            if attempt == 2:
                raise
        except OperationalError as exc:  # pragma: no cover - busy beyond timeout
            if "locked" not in str(exc) or attempt == 2:
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _dedupe(items: Sequence[Prepared]) -> tuple[list[Prepared], int]:
    seen: dict[str, Prepared] = {}
    duplicates = 0
    for p in items:
        first = seen.get(p.sample_id)
        if first is None:
            seen[p.sample_id] = p
        elif first.content() == p.content():
            duplicates += 1
        else:
            raise SampleConflict(
                f"The batch sends sample {p.sample_id!r} twice with different "
                f"content (items {first.index} and {p.index}).",
                [
                    field_error(_loc(first.index, "sample_id"), "sent twice"),
                    field_error(_loc(p.index, "sample_id"), "sent twice"),
                ],
            )
    return list(seen.values()), duplicates


def _store(db: Database, items: list[Prepared], who: Who | None = None) -> int:
    with db.write() as session, session.begin():
        on_aircraft = [p for p in items if p.aircraft_registration is not None]
        items = [p for p in items if p.aircraft_registration is None]
        done = _store_aircraft(session, on_aircraft, who)
        if not items:
            return done
        valve_ids = sorted({p.valve_id for p in items})
        valves = _lock_valves(session, valve_ids)
        for p in items:
            valve = valves.get(p.valve_id)
            if valve is None:
                raise ValveNotFound(
                    f"Valve {p.valve_id!r} does not exist (sample {p.sample_id!r}); "
                    "register it with POST /valves first. Nothing was stored.",
                    [field_error(_loc(p.index, "valve_id"), "unknown valve")],
                )
            check_not_future(p.sampled_at, "sampled_at", _loc(p.index, "sampled_at"))
            if p.flight_cycles < valve.flight_cycles_at_install:
                raise _bad(
                    p.index,
                    "flight_cycles",
                    f"{p.flight_cycles} is before the valve's installation at "
                    f"{valve.flight_cycles_at_install} flight cycles (sample "
                    f"{p.sample_id!r}); nothing was stored",
                )
        stored = _existing_by_id(session, [p.sample_id for p in items])
        new: list[Prepared] = []
        for p in items:
            old = stored.get(p.sample_id)
            if old is None:
                new.append(p)
            elif _stored_content(old) != p.content() or (
                (old.lab_metadata or None) != (p.lab_metadata or None)
            ):
                raise _resent_conflict(old, p)
        if not new:
            return done
        _check_aircraft_ids(session, new)
        replaced = {p.supersedes for p in new if p.supersedes is not None}
        _check_histories(session, new, replaced)
        now = utcnow()
        author = None if who is None else who.name
        session.execute(
            insert(OilSample.__table__),
            [{**p.row(now), "created_by": author} for p in new],
        )
        for p in new:
            if p.supersedes is not None:
                void_superseded(session, p.supersedes, p.sample_id, who, now)
        if len(new) == 1:
            audit.record(
                session,
                who,
                "oil_sample.create",
                "oil_sample",
                new[0].sample_id,
                valve_id=new[0].valve_id,
                changes={"level": new[0].level, "flight_cycles": new[0].flight_cycles},
            )
        else:
            audit.record(
                session,
                who,
                "oil_sample.batch",
                "oil_sample",
                "batch",
                changes={
                    "created": len(new),
                    "sample_ids": [p.sample_id for p in new],
                },
            )
        touch_valves(session, (p.valve_id for p in new), now)
        return len(new) + done


def _store_aircraft(
    session: Session, items: Sequence[Prepared], who: Who | None
) -> int:
    """Aircraft-system samples of a batch (in its transaction)."""
    created = []
    for p in sorted(items, key=lambda p: (p.aircraft_registration or "", p.index or 0)):
        assert p.aircraft_registration is not None
        _row, new = store_aircraft_sample(
            session,
            sample_id=p.sample_id,
            registration=p.aircraft_registration,
            system=p.system,
            sampled_at=p.sampled_at,
            aircraft_flight_cycles=p.flight_cycles,
            standard=p.contamination_standard,
            contamination_class=p.contamination_class,
            counts=p.particle_counts_per_100ml,
            level=p.level,
            supersedes=p.supersedes,
            who=who,
            index=p.index,
        )
        if new:
            created.append(p.sample_id)
    if created:
        audit.record(
            session,
            who,
            "aircraft_oil_sample.batch",
            "oil_sample",
            "batch",
            changes={"created": len(created), "sample_ids": created},
        )
    return len(created)


def _lock_valves(session: Session, valve_ids: Sequence[str]) -> dict[str, Valve]:
    out: dict[str, Valve] = {}
    for chunk in chunks(valve_ids):
        query = (
            select(Valve)
            .where(Valve.valve_id.in_(chunk))
            .order_by(Valve.valve_id)
            .with_for_update()
        )
        out.update((v.valve_id, v) for v in session.scalars(query))
    return out


def _existing_by_id(session: Session, sample_ids: Sequence[str]) -> dict[str, Any]:
    # Core rows, not ORM objects: a 10,000-sample re-send compares 10,000 rows.
    table = OilSample.__table__
    out: dict[str, Any] = {}
    for chunk in chunks(sample_ids):
        query = select(table).where(table.c.sample_id.in_(chunk))
        out.update((r.sample_id, r) for r in session.execute(query))
    return out


@dataclass(slots=True)
class _Entry:
    cycles: int
    at: datetime
    level: float
    new: Prepared | None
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
        return _loc(self.new.index, "flight_cycles")

    def sample_id(self) -> str:
        return self.new.sample_id if self.new is not None else self.old.sample_id


def _check_aircraft_ids(session: Session, new: Sequence[Prepared]) -> None:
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
    session: Session, new: list[Prepared], replaced: set[str] | None = None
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


def list_samples(
    session: Session, valve_id: str, *, limit: int, offset: int
) -> dict[str, Any]:
    """A valve's samples ordered by flight cycles."""
    from sqlalchemy import func

    if session.get(Valve, valve_id) is None:
        raise ValveNotFound(
            f"Valve {valve_id!r} does not exist; register it with POST /valves."
        )
    count = session.scalar(
        select(func.count())
        .select_from(OilSample)
        .where(OilSample.valve_id == valve_id)
    )
    rows = session.scalars(
        select(OilSample)
        .where(OilSample.valve_id == valve_id)
        .order_by(OilSample.flight_cycles, OilSample.sampled_at, OilSample.sample_id)
        .limit(limit)
        .offset(offset)
    )
    return {"data": [public(s) for s in rows], "count": count or 0}


def public(s: OilSample) -> dict[str, Any]:
    """The API view of a sample."""
    return {
        "sample_id": s.sample_id,
        "valve_id": s.valve_id,
        "sampled_at": s.sampled_at,
        "flight_cycles": s.flight_cycles,
        "contamination_standard": s.contamination_standard,
        "contamination_class": s.contamination_class,
        "particle_counts_per_100ml": s.particle_counts_per_100ml,
        "level": s.level,
        "supersedes": s.supersedes,
        "voided": s.voided_at is not None,
        "void_reason": s.void_reason,
        "lab_metadata": s.lab_metadata,
        "created_at": s.created_at,
    }


def get_sample(session: Session, sample_id: str) -> dict[str, Any] | None:
    """One stored sample, or None."""
    s = session.get(OilSample, sample_id)
    return None if s is None else public(s)
