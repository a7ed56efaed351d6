"""Stored records that break the records' rules, with what to do about each.

The rules are enforced on every write (docs/service.md, the records model);
rows written before a rule existed stay readable and are listed here
(``valve-life db check``):

- a valve is on an aircraft only through an installation: a valve whose
  ``aircraft_registration`` is not that of its open installation;
- one valve per position of a system at a time: open installations sharing an
  aircraft, system and position;
- a removal never before its installation: ``removed_at`` before ``installed_at``;
- an aircraft's counter never decreases in ``read_at`` order: a dated reading
  (neither voided nor estimated) below one read before it.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from sqlalchemy import false, select
from sqlalchemy.orm import Session

from app.models import CounterReading, Installation, Valve


@dataclass(frozen=True, slots=True)
class Finding:
    """One stored record that breaks a rule.

    Attributes
    ----------
    rule : str
        The rule's short name.
    record : str
        The record (``valve BV-1``, ``installation 12``, ``reading 7``).
    detail : str
        What is wrong, with the stored values.
    action : str
        What to do about it (the request that mends it).
    """

    rule: str
    record: str
    detail: str
    action: str

    def line(self) -> str:
        """The finding as one line of text."""
        return f"{self.rule}: {self.record}: {self.detail} -> {self.action}"


def _open_real(session: Session) -> list[Installation]:
    return list(
        session.scalars(
            select(Installation)
            .where(
                Installation.aircraft_registration.is_not(None),
                Installation.flight_cycles_at_removal.is_(None),
                Installation.voided_at.is_(None),
            )
            .order_by(Installation.id)
        )
    )


def _valve_without_installation(
    session: Session, open_real: list[Installation]
) -> list[Finding]:
    on = {i.valve_id: i.aircraft_registration for i in open_real}
    out = []
    for v in session.scalars(
        select(Valve)
        .where(Valve.aircraft_registration.is_not(None))
        .order_by(Valve.valve_id)
    ):
        if on.get(v.valve_id) != v.aircraft_registration:
            out.append(
                Finding(
                    "valve on an aircraft without an installation",
                    f"valve {v.valve_id}",
                    f"aircraft_registration {v.aircraft_registration!r}, open "
                    f"installation on {on.get(v.valve_id)!r}",
                    "POST /valves/{valve_id}/installations for the aircraft it is "
                    "on (or PATCH aircraft_registration to null if it is on none)",
                )
            )
    return out


def _shared_positions(open_real: list[Installation]) -> list[Finding]:
    at: dict[tuple[str, str, str], list[Installation]] = defaultdict(list)
    for i in open_real:
        if i.position is not None:
            assert i.aircraft_registration is not None
            at[(i.aircraft_registration, i.system or "", i.position)].append(i)
    out = []
    for (reg, system, position), rows in sorted(at.items()):
        if len(rows) > 1:
            names = ", ".join(f"installation {i.id} (valve {i.valve_id})" for i in rows)
            out.append(
                Finding(
                    "one valve per position",
                    f"aircraft {reg} {system} {position!r}",
                    f"{len(rows)} valves installed at once: {names}",
                    "record the removal of every valve no longer there (POST "
                    "/valves/{valve_id}/removals), or void a wrong installation "
                    "(POST /installations/{id}/void)",
                )
            )
    return out


def _removals_before_installations(session: Session) -> list[Finding]:
    out = []
    for i in session.scalars(
        select(Installation)
        .where(
            Installation.aircraft_registration.is_not(None),
            Installation.voided_at.is_(None),
            Installation.removed_at.is_not(None),
            Installation.installed_at.is_not(None),
            Installation.removed_at < Installation.installed_at,
        )
        .order_by(Installation.id)
    ):
        assert i.removed_at is not None
        assert i.installed_at is not None
        out.append(
            Finding(
                "removal before its installation",
                f"installation {i.id} (valve {i.valve_id})",
                f"removed {i.removed_at.isoformat()}, installed "
                f"{i.installed_at.isoformat()}",
                "void the installation (POST /installations/{id}/void) and record "
                "it again with the right dates",
            )
        )
    return out


def _readings_going_back(session: Session) -> list[Finding]:
    out = []
    last: dict[str, CounterReading] = {}
    for r in session.scalars(
        select(CounterReading)
        .where(
            CounterReading.voided_at.is_(None),
            CounterReading.read_at.is_not(None),
            CounterReading.read_at_estimated.is_(false()),
        )
        .order_by(
            CounterReading.registration, CounterReading.read_at, CounterReading.id
        )
    ):
        prev = last.get(r.registration)
        if prev is not None and r.flight_cycles < prev.flight_cycles:
            assert r.read_at is not None
            assert prev.read_at is not None
            out.append(
                Finding(
                    "counter never decreasing in read_at order",
                    f"reading {r.id} (aircraft {r.registration})",
                    f"{r.flight_cycles} flight cycles at {r.read_at.isoformat()}, "
                    f"below reading {prev.id} ({prev.flight_cycles} at "
                    f"{prev.read_at.isoformat()})",
                    "void the wrong one (POST /counter-readings/{id}/void)",
                )
            )
            continue
        last[r.registration] = r
    return out


def findings(session: Session) -> list[Finding]:
    """Every stored record that breaks one of the rules (module docstring)."""
    open_real = _open_real(session)
    return [
        *_valve_without_installation(session, open_real),
        *_shared_positions(open_real),
        *_removals_before_installations(session),
        *_readings_going_back(session),
    ]
