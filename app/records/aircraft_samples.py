"""Aircraft oil samples: a sample of the aircraft's hydraulic system, shared by
the valves installed on it.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    NotFoundRecord,
    RecordConflict,
    field_error,
)
from app.models import (
    Aircraft,
    AircraftOilSample,
    OilSample,
)
from app.models.base import utcnow
from app.records import (
    audit,
    counter_readings,
    installations,
    records,
)
from app.records.audit import Who
from app.records.counter_readings import CounterRules
from app.records.sample_classes import classify
from app.schemas.records import (
    AircraftOilSampleCreate,
)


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


def add_aircraft_sample(
    db: Database,
    registration: str,
    body: AircraftOilSampleCreate,
    who: Who | None,
    rules: CounterRules = records.DEFAULT_RULES,
) -> tuple[dict[str, Any], bool]:
    """``POST /aircraft/{registration}/oil-samples``."""
    records.check_not_future(body.sampled_at, "sampled_at", ["sampled_at"])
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
    rules: CounterRules = records.DEFAULT_RULES,
) -> tuple[AircraftOilSample, bool]:
    """Store one aircraft-system sample in the caller's transaction (a re-send
    is a no-op; its aircraft count within what the aircraft's dated counter
    readings allow at its date). Returns (row, created)."""

    def loc(field: str) -> list[str | int]:
        return [field] if index is None else [index, field]

    records.check_not_future(sampled_at, "sampled_at", loc("sampled_at"))
    ac = session.get(Aircraft, registration, with_for_update=True)
    if ac is None:
        raise NotFoundRecord(
            f"Aircraft {registration!r} (sample {sample_id!r}) does not exist; "
            "register it with POST /aircraft. Nothing was stored.",
            [field_error(loc("aircraft_registration"), "unknown aircraft")],
        )
    name = installations._system_of(ac, system)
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
        records.void_superseded(session, supersedes, sample_id, who, now)
    records._bump_system(session, registration, name, now)
    return row, True
