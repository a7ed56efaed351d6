"""A valve's timeline (``GET /valves/{valve_id}/history``): its installations
and removals, shop visits, its own samples, its systems' samples and fluid
events while it was installed there, and the voids, by the valve's counter."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import AircraftOilSample, FluidEvent, Installation, OilSample, ShopVisit
from app.services.measurements import timeline_entries as measurement_entries
from app.services.records import _load_valve


def _entry(
    kind: str, cycles: int | None, at: Any, rid: str, /, **detail: Any
) -> dict[str, Any]:
    return {
        "kind": kind,
        "flight_cycles": cycles,
        "at": at,
        "record_id": rid,
        "detail": detail,
    }


def _window(inst: Installation, aircraft_count: int) -> int | None:
    """The valve's count for an aircraft count during the installation, or None."""
    lo = inst.aircraft_flight_cycles_at_install
    hi = inst.aircraft_flight_cycles_at_removal
    if lo is None or aircraft_count < lo or (hi is not None and aircraft_count > hi):
        return None
    return inst.flight_cycles_at_install + (aircraft_count - lo)


def valve_timeline(session: Session, valve_id: str) -> dict[str, Any]:
    """Every record of the valve, ordered by its counter then date."""
    _load_valve(session, valve_id)
    out: list[dict[str, Any]] = []
    installs = session.scalars(
        select(Installation)
        .where(Installation.valve_id == valve_id)
        .order_by(Installation.id)
    ).all()
    for i in installs:
        where = {
            "aircraft_registration": i.aircraft_registration,
            "position": i.position,
            "system": i.system,
            "placeholder": i.aircraft_registration is None,
        }
        out.append(
            _entry(
                "installed",
                i.flight_cycles_at_install,
                i.installed_at,
                str(i.id),
                aircraft_flight_cycles=i.aircraft_flight_cycles_at_install,
                **where,
            )
        )
        if i.flight_cycles_at_removal is not None:
            out.append(
                _entry(
                    "removed",
                    i.flight_cycles_at_removal,
                    i.removed_at,
                    str(i.id),
                    aircraft_flight_cycles=i.aircraft_flight_cycles_at_removal,
                    reason=i.removal_reason,
                    **where,
                )
            )
    for v in session.scalars(select(ShopVisit).where(ShopVisit.valve_id == valve_id)):
        out.append(
            _entry(
                "shop_visit",
                v.flight_cycles,
                v.performed_at,
                v.visit_id,
                work=v.work,
                clearance_found_um=v.clearance_found_um,
                clearance_after_um=v.clearance_after_um,
                findings=v.findings,
                voided=v.voided_at is not None,
                void_reason=v.void_reason,
            )
        )
        if v.voided_at is not None:
            out.append(
                _entry(
                    "void",
                    v.flight_cycles,
                    v.voided_at,
                    v.visit_id,
                    reason=v.void_reason,
                    by=v.voided_by,
                )
            )
    for s in session.scalars(select(OilSample).where(OilSample.valve_id == valve_id)):
        out.append(
            _entry(
                "oil_sample",
                s.flight_cycles,
                s.sampled_at,
                s.sample_id,
                contamination_standard=s.contamination_standard,
                contamination_class=s.contamination_class,
                level=s.level,
                supersedes=s.supersedes,
                voided=s.voided_at is not None,
                void_reason=s.void_reason,
            )
        )
        if s.voided_at is not None:
            out.append(
                _entry(
                    "void",
                    s.flight_cycles,
                    s.voided_at,
                    s.sample_id,
                    reason=s.void_reason,
                    by=s.voided_by,
                )
            )
    for i in installs:
        if i.aircraft_registration is None:
            continue
        for a in session.scalars(
            select(AircraftOilSample).where(
                AircraftOilSample.registration == i.aircraft_registration,
                AircraftOilSample.system == i.system,
            )
        ):
            count = _window(i, a.aircraft_flight_cycles)
            if count is None:
                continue
            out.append(
                _entry(
                    "system_oil_sample",
                    count,
                    a.sampled_at,
                    a.sample_id,
                    aircraft_registration=a.registration,
                    system=a.system,
                    aircraft_flight_cycles=a.aircraft_flight_cycles,
                    contamination_class=a.contamination_class,
                    level=a.level,
                    voided=a.voided_at is not None,
                    void_reason=a.void_reason,
                )
            )
            if a.voided_at is not None:
                out.append(
                    _entry(
                        "void",
                        count,
                        a.voided_at,
                        a.sample_id,
                        reason=a.void_reason,
                        by=a.voided_by,
                    )
                )
        for e in session.scalars(
            select(FluidEvent).where(
                FluidEvent.registration == i.aircraft_registration,
                FluidEvent.system == i.system,
            )
        ):
            count = _window(i, e.aircraft_flight_cycles)
            if count is None:
                continue
            out.append(
                _entry(
                    "fluid_event",
                    count,
                    e.performed_at,
                    e.event_id,
                    kind=e.kind,
                    aircraft_registration=e.registration,
                    system=e.system,
                    contamination_class_after=e.contamination_class_after,
                    voided=e.voided_at is not None,
                    void_reason=e.void_reason,
                )
            )
    out.extend(measurement_entries(session, valve_id))
    # At one count: a removal, then a shop visit, then the next installation,
    # then the samples and events, then the voids.
    order = {
        "removed": 0,
        "shop_visit": 1,
        "installed": 2,
        "oil_sample": 3,
        "system_oil_sample": 3,
        "fluid_event": 3,
        "measurement": 3,
        "void": 4,
    }
    out.sort(
        key=lambda e: (
            -1 if e["flight_cycles"] is None else e["flight_cycles"],
            order.get(e["kind"], 5),
            e["at"].isoformat() if e["at"] is not None else "",
        )
    )
    return {"valve_id": valve_id, "data": out, "count": len(out)}
