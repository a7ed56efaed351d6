"""Shop visits and fluid events: what the shop did to a valve and what happened
to the hydraulic fluid of an aircraft.
"""

from __future__ import annotations

from typing import Any

from app.core.db import Database
from app.core.errors import (
    RecordConflict,
    field_error,
)
from app.models import (
    FluidEvent,
    ShopVisit,
)
from app.models.base import utcnow
from app.records import (
    audit,
    installations,
    records,
)
from app.records.audit import Who
from app.records.sample_classes import classify
from app.schemas.records import (
    FluidEventCreate,
    ShopVisitCreate,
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
    records.check_not_future(body.performed_at, "performed_at", ["performed_at"])
    with db.write() as session, session.begin():
        valve = records._load_valve(session, valve_id, lock=True)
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
        current = records.open_installation(session, valve_id)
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
    records.check_not_future(body.performed_at, "performed_at", ["performed_at"])
    level = None
    name = None
    if body.contamination_standard is not None:
        name, level = classify(
            body.contamination_standard, body.contamination_class_after, None, None
        )
    with db.write() as session, session.begin():
        ac = records.load_aircraft(session, registration, lock=True)
        system = installations._system_of(ac, body.system)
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
        records._bump_system(session, registration, system, now)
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
