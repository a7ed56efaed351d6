"""A valve's timeline (``GET /valves/{valve_id}/history``): its installations
and removals, shop visits, its own samples, its systems' samples and fluid
events while it was installed there, and the voids, by the valve's counter."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import (
    AircraftOilSample,
    FluidEvent,
    Installation,
    Measurement,
    OilSample,
    ShopVisit,
)
from app.records.records import _load_valve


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


def _record(
    out: list[dict[str, Any]],
    kind: str,
    cycles: int | None,
    row: Any,
    at: Any,
    rid: str,
    detail: dict[str, Any],
) -> None:
    """A record's entry, with its void state, and its void's entry if voided:
    every record kind is listed so; each gives only its own details."""
    voided = row.voided_at is not None
    detail = {**detail, "voided": voided, "void_reason": row.void_reason}
    out.append(_entry(kind, cycles, at, rid, **detail))
    if voided:
        out.append(
            _entry(
                "void",
                cycles,
                row.voided_at,
                rid,
                reason=row.void_reason,
                by=row.voided_by,
            )
        )


@dataclass(frozen=True, slots=True)
class _Kind:
    """How the records of one kind show in the timeline."""

    kind: str
    model: Any
    describe: Callable[[Any], tuple[Any, str, dict[str, Any]]]
    """A record's date, id and details."""


VALVE_RECORDS = (
    _Kind(
        "shop_visit",
        ShopVisit,
        lambda v: (
            v.performed_at,
            v.visit_id,
            {
                "work": v.work,
                "clearance_found_um": v.clearance_found_um,
                "clearance_after_um": v.clearance_after_um,
                "findings": v.findings,
            },
        ),
    ),
    _Kind(
        "oil_sample",
        OilSample,
        lambda s: (
            s.sampled_at,
            s.sample_id,
            {
                "contamination_standard": s.contamination_standard,
                "contamination_class": s.contamination_class,
                "level": s.level,
                "supersedes": s.supersedes,
            },
        ),
    ),
    _Kind(
        "measurement",
        Measurement,
        lambda m: (
            m.measured_at,
            m.measurement_id,
            {
                "measurement_kind": m.kind,
                "value": m.value,
                "sigma": m.sigma,
                "source": m.source,
                "current_ma": m.current_ma,
                "supply_pressure_mpa": m.supply_pressure_mpa,
                "in_model_range": m.in_model_range,
            },
        ),
    ),
)
"""The valve's own records, at its counter (``flight_cycles``)."""

SYSTEM_RECORDS = (
    _Kind(
        "system_oil_sample",
        AircraftOilSample,
        lambda a: (
            a.sampled_at,
            a.sample_id,
            {
                "aircraft_registration": a.registration,
                "system": a.system,
                "aircraft_flight_cycles": a.aircraft_flight_cycles,
                "contamination_class": a.contamination_class,
                "level": a.level,
            },
        ),
    ),
    _Kind(
        "fluid_event",
        FluidEvent,
        lambda e: (
            e.performed_at,
            e.event_id,
            {
                "kind": e.kind,
                "aircraft_registration": e.registration,
                "system": e.system,
                "contamination_class_after": e.contamination_class_after,
            },
        ),
    ),
)
"""An aircraft system's records, at its count: the valve's count while it was
installed there."""


def valve_timeline(session: Session, valve_id: str) -> dict[str, Any]:
    """Every record of the valve in time order (date, then count)."""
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
        at_install = {"aircraft_flight_cycles": i.aircraft_flight_cycles_at_install}
        _record(
            out,
            "installed",
            i.flight_cycles_at_install,
            i,
            i.installed_at,
            str(i.id),
            at_install | where,
        )
        if i.flight_cycles_at_removal is not None:  # its void is the installation's
            out.append(
                _entry(
                    "removed",
                    i.flight_cycles_at_removal,
                    i.removed_at,
                    str(i.id),
                    aircraft_flight_cycles=i.aircraft_flight_cycles_at_removal,
                    reason=i.removal_reason,
                    for_cause=bool(i.removed_for_cause),
                    confirmed_failure=bool(i.confirmed_failure),
                    **where,
                    voided=i.voided_at is not None,
                    void_reason=i.void_reason,
                )
            )
    for k in VALVE_RECORDS:
        for row in session.scalars(select(k.model).where(k.model.valve_id == valve_id)):
            _record(out, k.kind, row.flight_cycles, row, *k.describe(row))
    for i in installs:
        # A voided installation's systems never applied to the valve.
        if i.aircraft_registration is None or i.voided_at is not None:
            continue
        for k in SYSTEM_RECORDS:
            for row in session.scalars(
                select(k.model).where(
                    k.model.registration == i.aircraft_registration,
                    k.model.system == i.system,
                )
            ):
                count = _window(i, row.aircraft_flight_cycles)
                if count is not None:
                    _record(out, k.kind, count, row, *k.describe(row))
    # In time order: by date, then count; at one date and count a removal,
    # then a shop visit, then the next installation, then the samples and
    # events, then the voids. An undated record (an installation registered
    # without a date) takes the date of the record before it by count.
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

    def count(e: dict[str, Any]) -> int:
        return -1 if e["flight_cycles"] is None else int(e["flight_cycles"])

    out.sort(
        key=lambda e: (
            count(e),
            e["at"].isoformat() if e["at"] is not None else "",
            order.get(e["kind"], 5),
        )
    )
    dated: list[str] = []
    last = ""
    for e in out:
        last = e["at"].isoformat() if e["at"] is not None else last
        dated.append(last)
    ranked = sorted(
        range(len(out)),
        key=lambda n: (dated[n], count(out[n]), order.get(out[n]["kind"], 5)),
    )
    data = [out[n] for n in ranked]
    return {"valve_id": valve_id, "data": data, "count": len(data)}
