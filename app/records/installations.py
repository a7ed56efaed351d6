"""Installations: a valve put on an aircraft position and taken off again, with
the counter readings that date them.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    RecordConflict,
    UnprocessableInput,
    field_error,
)
from app.models import (
    Aircraft,
    Installation,
    OilSample,
    Valve,
)
from app.models.base import utcnow
from app.records import (
    aircraft,
    audit,
    counter_readings,
    records,
)
from app.records.audit import Who
from app.records.counter_readings import CounterRules
from app.schemas.records import (
    InstallationCreate,
    RemovalCreate,
)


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
    records._load_valve(session, valve_id)
    rows = session.scalars(
        select(Installation)
        .where(Installation.valve_id == valve_id)
        .order_by(Installation.flight_cycles_at_install, Installation.id)
    ).all()
    return {"data": [installation_public(i) for i in rows], "count": len(rows)}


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
        aircraft.reading(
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
    rules: CounterRules = records.DEFAULT_RULES,
) -> tuple[dict[str, Any], bool]:
    """``POST /valves/{valve_id}/installations``: one valve per position of a
    system at a time, at an aircraft count its dated readings allow."""
    records.check_not_future(body.installed_at, "installed_at", ["installed_at"])
    with db.write() as session, session.begin():
        valve = records._load_valve(session, valve_id, lock=True)
        ac = records.load_aircraft(session, body.aircraft_registration, lock=True)
        system = _system_of(ac, body.system)
        current = records.open_installation(session, valve_id)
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
    rules: CounterRules = records.DEFAULT_RULES,
) -> tuple[dict[str, Any], bool]:
    """``POST /valves/{valve_id}/removals``: never before its installation, at
    an aircraft count its dated readings allow."""
    records.check_not_future(body.removed_at, "removed_at", ["removed_at"])
    with db.write() as session, session.begin():
        valve = records._load_valve(session, valve_id, lock=True)
        current = records.open_installation(session, valve_id)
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
        ac = records.load_aircraft(session, current.aircraft_registration, lock=True)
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
