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
from datetime import UTC, datetime
from typing import IO, Any

from pydantic import TypeAdapter
from sqlalchemy import insert, select
from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    SampleConflict,
    ValveNotFound,
    field_error,
)
from app.models import OilSample, Valve
from app.models.base import utcnow
from app.records import audit, batch_stream, sample_checks, sample_classes
from app.records.aircraft_samples import store_aircraft_sample
from app.records.audit import Who
from app.records.records import check_not_future, chunks, touch_valves, void_superseded
from app.schemas.oil_sample import OilSampleBase, OilSampleBatchItem


def _stored_content(s: Any) -> tuple[Any, ...]:
    return (
        s.valve_id,
        s.sampled_at,
        s.flight_cycles,
        s.contamination_standard,
        s.contamination_class,
        sample_classes._counts_key(s.particle_counts_per_100ml),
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


def _resent_conflict(old: Any, p: sample_classes.Prepared) -> SampleConflict:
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
                sample_classes._loc(p.index, k),
                f"stored {_shown(stored[k])}, sent {_shown(sent[k])}",
            )
            for k in differing
        ],
    )


def prepare(
    item: OilSampleBase, valve_id: str, index: int | None
) -> sample_classes.Prepared:
    """Validate one sample's content against the contamination standards."""
    counts = (
        None
        if item.particle_counts_per_100ml is None
        else {k: float(v) for k, v in item.particle_counts_per_100ml.items()}
    )
    name, level = sample_classes.classify(
        item.contamination_standard, item.contamination_class, counts, index
    )
    return sample_classes.Prepared(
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
def prepare_item(item: OilSampleBatchItem, index: int) -> sample_classes.Prepared:
    """A batch item (of a valve, or of an aircraft's system) as a Prepared."""
    if item.aircraft_registration is None:
        assert item.valve_id is not None
        return prepare(item, item.valve_id, index)
    counts = (
        None
        if item.particle_counts_per_100ml is None
        else {k: float(v) for k, v in item.particle_counts_per_100ml.items()}
    )
    name, level = sample_classes.classify(
        item.contamination_standard, item.contamination_class, counts, index
    )
    assert item.aircraft_flight_cycles is not None
    return sample_classes.Prepared(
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


def parse_json_batch(
    body: bytes | IO[bytes], max_samples: int
) -> list[sample_classes.Prepared]:
    """Validate a JSON batch body, read as a stream (:func:`batch_stream.json_items`:
    the opening first, a 413 at item ``max_samples + 1``)."""
    stream = io.BytesIO(body) if isinstance(body, bytes | bytearray) else body
    return batch_stream.validated_items(
        batch_stream.json_items(stream, "samples", max_samples),
        "samples",
        _BATCH_ITEM.validate_json,
        prepare_item,
    )


_BATCH_ITEM: TypeAdapter[OilSampleBatchItem] = TypeAdapter(OilSampleBatchItem)


# ------------------------------------------------------------------- ingestion
def ingest(
    db: Database, items: Sequence[sample_classes.Prepared], who: Who | None = None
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


def _dedupe(
    items: Sequence[sample_classes.Prepared],
) -> tuple[list[sample_classes.Prepared], int]:
    seen: dict[str, sample_classes.Prepared] = {}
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
                    field_error(
                        sample_classes._loc(first.index, "sample_id"), "sent twice"
                    ),
                    field_error(
                        sample_classes._loc(p.index, "sample_id"), "sent twice"
                    ),
                ],
            )
    return list(seen.values()), duplicates


def _store(
    db: Database, items: list[sample_classes.Prepared], who: Who | None = None
) -> int:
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
                    [
                        field_error(
                            sample_classes._loc(p.index, "valve_id"), "unknown valve"
                        )
                    ],
                )
            check_not_future(
                p.sampled_at, "sampled_at", sample_classes._loc(p.index, "sampled_at")
            )
            if p.flight_cycles < valve.flight_cycles_at_install:
                raise sample_classes._bad(
                    p.index,
                    "flight_cycles",
                    f"{p.flight_cycles} is before the valve's installation at "
                    f"{valve.flight_cycles_at_install} flight cycles (sample "
                    f"{p.sample_id!r}); nothing was stored",
                )
        stored = _existing_by_id(session, [p.sample_id for p in items])
        new: list[sample_classes.Prepared] = []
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
        sample_checks._check_aircraft_ids(session, new)
        replaced = {p.supersedes for p in new if p.supersedes is not None}
        sample_checks._check_histories(session, new, replaced)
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
    session: Session, items: Sequence[sample_classes.Prepared], who: Who | None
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
