"""The reads behind a valve's story: the Core queries of its own samples, its
real installations and their aircraft's duty, its restarts (overhauls, new
pilot stages), its systems' samples and fluid events, one valve or many at a
time.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import (
    Select,
    String,
    bindparam,
    select,
    type_coerce,
    union,
)

from app.models import (
    Aircraft,
    AircraftOilSample,
    FluidEvent,
    Installation,
    OilSample,
    ShopVisit,
)

_SAMPLES = OilSample.__table__


_INSTALLS = Installation.__table__


_VISITS = ShopVisit.__table__


_SYSTEM = AircraftOilSample.__table__


_EVENTS = FluidEvent.__table__


_AIRCRAFT = Aircraft.__table__


_COUNTS = _SAMPLES.c.particle_counts_per_100ml


_ONE = bindparam("valve_id")


_MANY = bindparam("valve_ids", expanding=True)


def _own(valve: Any) -> Select[Any]:
    return (
        select(
            _SAMPLES.c.flight_cycles,
            _SAMPLES.c.level,
            _SAMPLES.c.sample_id,
            # Only whether there are counts (:func:`_has_counts`), so the JSON is
            # not decoded: that cost 1 µs a sample (50 ms at 50,000).
            type_coerce(_COUNTS, String).label("particle_counts_per_100ml"),
            _SAMPLES.c.valve_id,
        )
        .where(valve, _SAMPLES.c.voided_at.is_(None))
        .order_by(_SAMPLES.c.valve_id, _SAMPLES.c.flight_cycles, _SAMPLES.c.sample_id)
    )


def _real_installs(valve: Any) -> Select[Any]:
    return (
        select(
            _INSTALLS.c.aircraft_registration,
            _INSTALLS.c.system,
            _INSTALLS.c.aircraft_flight_cycles_at_install,
            _INSTALLS.c.aircraft_flight_cycles_at_removal,
            _INSTALLS.c.flight_cycles_at_install,
            _INSTALLS.c.valve_id,
        )
        .where(
            valve,
            _INSTALLS.c.aircraft_registration.is_not(None),
            _INSTALLS.c.voided_at.is_(None),
        )
        .order_by(
            _INSTALLS.c.valve_id, _INSTALLS.c.flight_cycles_at_install, _INSTALLS.c.id
        )
    )


def _duties(valve: Any) -> Select[Any]:
    # Every installation's start and its aircraft's own duty (null: the type's),
    # for the valves of aircraft with a duty of their own.
    return (
        select(
            _INSTALLS.c.flight_cycles_at_install,
            _INSTALLS.c.aircraft_registration,
            _AIRCRAFT.c.duty,
            _INSTALLS.c.valve_id,
        )
        .select_from(
            _INSTALLS.outerjoin(
                _AIRCRAFT, _AIRCRAFT.c.registration == _INSTALLS.c.aircraft_registration
            )
        )
        .where(valve, _INSTALLS.c.voided_at.is_(None))
        .order_by(
            _INSTALLS.c.valve_id, _INSTALLS.c.flight_cycles_at_install, _INSTALLS.c.id
        )
    )


def _restarts(valve: Any) -> Select[Any]:
    return (
        select(
            _VISITS.c.flight_cycles,
            _VISITS.c.clearance_after_um,
            _VISITS.c.visit_id,
            _VISITS.c.work,
            _VISITS.c.valve_id,
        )
        .where(
            valve,
            _VISITS.c.voided_at.is_(None),
            _VISITS.c.work.in_(("overhaul", "pilot_stage_replaced")),
        )
        .order_by(_VISITS.c.valve_id, _VISITS.c.flight_cycles, _VISITS.c.performed_at)
    )


# One valve's rows (``{"valve_id": ...}``) and many valves' (``{"valve_ids":
# [...]}``, :func:`load_many`), each ordered by valve, then as the path needs.
OWN = _own(_SAMPLES.c.valve_id == _ONE)


REAL_INSTALLS = _real_installs(_INSTALLS.c.valve_id == _ONE)


DUTIES = _duties(_INSTALLS.c.valve_id == _ONE)


RESTARTS = _restarts(_VISITS.c.valve_id == _ONE)


_BULK = (
    ("own", _own(_SAMPLES.c.valve_id.in_(_MANY))),
    ("installs", _real_installs(_INSTALLS.c.valve_id.in_(_MANY))),
    ("duties", _duties(_INSTALLS.c.valve_id.in_(_MANY))),
    ("restarts", _restarts(_VISITS.c.valve_id.in_(_MANY))),
)


# The samples and fluid events of aircraft systems, in one order whichever
# valves ask (at one valve count, the later row wins).
_SYSTEM_ROWS = select(
    _SYSTEM.c.registration,
    _SYSTEM.c.system,
    _SYSTEM.c.aircraft_flight_cycles,
    _SYSTEM.c.level,
    _SYSTEM.c.sample_id,
    _SYSTEM.c.particle_counts_per_100ml,
    _SYSTEM.c.sampled_at,
).order_by(
    _SYSTEM.c.registration,
    _SYSTEM.c.system,
    _SYSTEM.c.aircraft_flight_cycles,
    _SYSTEM.c.sample_id,
)


_EVENT_ROWS = select(
    _EVENTS.c.registration,
    _EVENTS.c.system,
    _EVENTS.c.aircraft_flight_cycles,
    _EVENTS.c.level_after,
    _EVENTS.c.event_id,
    _EVENTS.c.performed_at,
).order_by(
    _EVENTS.c.registration,
    _EVENTS.c.system,
    _EVENTS.c.aircraft_flight_cycles,
    _EVENTS.c.event_id,
)


_RECORDED_SYSTEMS = union(
    select(_SYSTEM.c.registration, _SYSTEM.c.system).where(
        _SYSTEM.c.voided_at.is_(None)
    ),
    select(_EVENTS.c.registration, _EVENTS.c.system).where(
        _EVENTS.c.voided_at.is_(None)
    ),
)
"""The aircraft systems with samples or fluid events (not voided)."""
