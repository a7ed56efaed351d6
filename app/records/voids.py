"""Corrections, never deletions: the void of every record kind.

One function, :func:`void`, voids a record of any kind: it finds the record (a
404 if unknown), checks the key may void it, answers an identical re-send as a
no-op (200) and another reason for a voided record as a 409, checks that the
void leaves the valve's history consistent, marks the record (kept, listed with
its reason, excluded from every answer), applies the kind's consequences, and
appends the audit row, all in one write transaction. Each kind (a
:class:`VoidKind`) declares only what differs: how its record is found, who may
void it, what must not depend on it, and what voiding it changes.

Installations (docs/service.md, the records model): only a valve's latest real
installation can be voided, and only while nothing recorded after it counts
through it: no later installation, no shop visit recorded after it, none of the
valve's own samples or measurements above its start count (409s naming the
record to void first). Its removal goes with it (one row). The valve is then as if the
installation had never been recorded: its counter back at the installation's
start count, and the placeholder that the installation ended (a valve
registered without an aircraft) open again; otherwise the valve is removed. The
aircraft's samples and fluid events stay the aircraft's and stop applying to
the valve; its counter readings stay (they are the aircraft's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import Forbidden, NotFoundRecord, RecordConflict, field_error
from app.models import FluidEvent, Installation, Measurement, OilSample, ShopVisit
from app.models.base import utcnow
from app.records import audit, counter_readings, records


def _nothing(session: Session, row: Any, who: Any) -> None:
    return None


def _touch(session: Session, row: Any, now: datetime) -> dict[str, Any]:
    records.touch_record(session, row, now)
    return {}


@dataclass(frozen=True, slots=True)
class VoidKind:
    """What differs between the record kinds a void applies to."""

    resource_type: str
    """The audit trail's resource type (and ``VoidResult.resource_type``)."""
    label: str
    """The record's name in messages ("Shop visit")."""
    find: Callable[[Session, str], Any | None]
    """The record, locked for the write (None if unknown)."""
    apply: Callable[[Session, Any, datetime], dict[str, Any]] = _touch
    """What voiding it changes (by default: the revision of the valves it
    applies to); returns what the audit row records besides the reason."""
    allow: Callable[[Session, Any, Any], None] = _nothing
    """403 if the key may not void this record."""
    check: Callable[[Session, Any, Any], None] = _nothing
    """409 if voiding it would leave the history inconsistent."""


def _locked(model: Any) -> Callable[[Session, str], Any | None]:
    """Find a record of ``model`` by its primary key, locked."""
    return lambda session, key: session.get(model, key, with_for_update=True)


def public(kind: VoidKind, record_id: str, row: Any) -> dict[str, Any]:
    """The API view of a voided record."""
    return {
        "resource_type": kind.resource_type,
        "resource_id": record_id,
        "voided": True,
        "void_reason": row.void_reason,
        "voided_by": row.voided_by,
        "voided_at": row.voided_at,
    }


def void(
    db: Database,
    kind: VoidKind,
    record_id: str,
    reason: str,
    who: Any,
    then: Callable[[Session, Any], None] | None = None,
) -> tuple[dict[str, Any], bool]:
    """Void one record of ``kind``; returns (the voided record, created).

    ``then(session, row)``: what follows the void in its transaction (the
    fleet's refit of the valve's evidence), after the void is flushed."""
    with db.write() as session, session.begin():
        row = kind.find(session, record_id)
        if row is None:
            raise NotFoundRecord(f"{kind.label} {record_id!r} does not exist.")
        kind.allow(session, row, who)
        if row.voided_at is not None:
            if row.void_reason == reason:
                return public(kind, record_id, row), False
            raise RecordConflict(
                f"{kind.label} {record_id!r} was already voided ({row.void_reason!r}).",
                [field_error(["reason"], "already voided")],
            )
        kind.check(session, row, who)
        now = utcnow()
        records.mark_void(row, reason, who, now)
        changes = kind.apply(session, row, now)
        audit.record(
            session,
            who,
            f"{kind.resource_type}.void",
            kind.resource_type,
            record_id,
            valve_id=getattr(row, "valve_id", None),
            changes={"reason": reason, **changes},
        )
        session.flush()
        if then is not None:
            then(session, row)
        return public(kind, record_id, row), True


# ------------------------------------------------------------------- samples
def _sample_allow(session: Session, row: Any, who: Any) -> None:
    if not who.allows("shop") and row.created_by != who.name:
        raise Forbidden(
            f"Key {who.name!r} may void only the samples it posted; voiding "
            f"sample {row.sample_id!r} needs the 'shop' role (or 'admin')."
        )


SAMPLE = VoidKind(
    "oil_sample",
    "Oil sample",
    lambda session, sid: records.find_sample(session, sid, lock=True),
    allow=_sample_allow,
)
"""A valve's or an aircraft system's oil sample ('lab' keys: their own)."""
SHOP_VISIT = VoidKind("shop_visit", "Shop visit", _locked(ShopVisit))
FLUID_EVENT = VoidKind("fluid_event", "Fluid event", _locked(FluidEvent))


# ------------------------------------------------------------- installations
def _installation_find(session: Session, record_id: str) -> Installation | None:
    try:
        pk = int(record_id)
    except ValueError:
        return None
    inst = session.get(Installation, pk)
    if inst is None:
        return None
    # The valve first, then the row (the order every valve write locks in).
    records._load_valve(session, inst.valve_id, lock=True)
    return session.get(Installation, pk, with_for_update=True, populate_existing=True)


def _conflict(inst: Installation, why: str) -> RecordConflict:
    return RecordConflict(
        f"Installation {inst.id} of valve {inst.valve_id!r} cannot be voided: {why}",
        [field_error(["path", "installation_id"], "records depend on it")],
    )


def _installation_check(session: Session, inst: Installation, who: Any) -> None:
    """409 unless nothing recorded on the valve after it counts through it."""
    if inst.aircraft_registration is None:
        raise _conflict(
            inst,
            "it is the placeholder that carries the valve without an aircraft, "
            "not a record of an installation (it ends at the valve's first "
            "installation).",
        )
    later = session.scalars(
        select(Installation)
        .where(
            Installation.valve_id == inst.valve_id,
            Installation.id > inst.id,
            Installation.voided_at.is_(None),
        )
        .order_by(Installation.id.desc())
        .limit(1)
    ).first()
    if later is not None:
        raise _conflict(
            inst,
            f"installation {later.id} (on {later.aircraft_registration!r} from "
            f"{later.flight_cycles_at_install} flight cycles) continues its "
            f"counter; void that one first (POST /installations/{later.id}/void).",
        )
    start = inst.flight_cycles_at_install
    visit = session.scalars(
        select(ShopVisit)
        .where(
            ShopVisit.valve_id == inst.valve_id,
            ShopVisit.voided_at.is_(None),
            or_(
                ShopVisit.flight_cycles > start,
                ShopVisit.created_at > inst.created_at,
            ),
        )
        .order_by(ShopVisit.flight_cycles, ShopVisit.visit_id)
        .limit(1)
    ).first()
    if visit is not None:
        raise _conflict(
            inst,
            f"shop visit {visit.visit_id!r} at {visit.flight_cycles} flight cycles "
            "was recorded after it; void the shop visit first (POST /shop-visits/"
            f"{visit.visit_id}/void).",
        )
    for model, key, what, path in (
        (OilSample, OilSample.sample_id, "sample", "oil-samples"),
        (Measurement, Measurement.measurement_id, "measurement", "measurements"),
    ):
        # the valve's own first record counted on the installation (above its start)
        row = session.execute(
            select(key, model.flight_cycles)
            .where(
                model.valve_id == inst.valve_id,
                model.voided_at.is_(None),
                model.flight_cycles > start,
            )
            .order_by(model.flight_cycles, key)
            .limit(1)
        ).first()
        if row is not None:
            raise _conflict(
                inst,
                f"the valve's {what} {row[0]!r} at {row[1]} flight cycles is "
                f"counted on it (it starts at {start}); void the {what} first "
                f"(POST /{path}/{row[0]}/void).",
            )


def _installation_apply(
    session: Session, inst: Installation, now: datetime
) -> dict[str, Any]:
    """Put the valve back as it was before the installation."""
    valve = records._load_valve(session, inst.valve_id, lock=True)
    before = session.scalars(
        select(Installation)
        .where(
            Installation.valve_id == inst.valve_id,
            Installation.id < inst.id,
            Installation.voided_at.is_(None),
        )
        .order_by(Installation.id.desc())
        .limit(1)
    ).first()
    reopened = None
    if before is not None and before.aircraft_registration is None:
        # The placeholder this installation ended carries the valve again.
        before.flight_cycles_at_removal = None
        before.removed_at = None
        before.removal_reason = None
        reopened = before.id
        valve.position = before.position
    else:
        valve.position = None
    counter = [valve.flight_cycles, inst.flight_cycles_at_install]
    valve.flight_cycles = inst.flight_cycles_at_install
    valve.aircraft_registration = None
    valve.revision += 1
    valve.updated_at = now
    return {"flight_cycles": counter, "reopened_placeholder": reopened}


INSTALLATION = VoidKind(
    "installation",
    "Installation",
    _installation_find,
    apply=_installation_apply,
    check=_installation_check,
)
"""An installation and its removal (the valve's latest, nothing after it)."""


COUNTER_READING = VoidKind(
    "counter_reading",
    "Counter reading",
    counter_readings.find_locked,
    apply=counter_readings.apply_void,
    check=counter_readings.check_void,
)
"""An aircraft's counter reading (its counter falls back to the others')."""
