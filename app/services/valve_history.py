"""A valve's level path and wear restarts, built from its records for the engine.

The engine (:mod:`engine.history`) integrates a level path over the valve's own
counter; this module builds that path for one valve (docs/service.md, the
records model):

- the valve's own oil samples (not voided), at its own counter;
- the samples of each aircraft system it was installed on, while installed
  there (aircraft count in ``[installed, removed]``), mapped to the valve's
  counter through that installation's offset; at one count the valve's own
  sample wins;
- the overhauls and pilot-stage replacements of its shop visits (not voided):
  each restarts the wear state at the valve's count then, from the clearance
  after (or the type's initial one for a new pilot stage).

:meth:`ValveRecords.view` cuts the part the engine needs for one as-of count:
from the last restart at or before it (or the first installation), with the
samples of that stretch (``as_known``: only those at or before the count).
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import (
    Connection,
    String,
    and_,
    bindparam,
    or_,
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
OWN = (
    select(
        _SAMPLES.c.flight_cycles,
        _SAMPLES.c.level,
        _SAMPLES.c.sample_id,
        # Only whether there are counts (:func:`_has_counts`), so the JSON is not
        # decoded: that cost 1 µs a sample (50 ms at 50,000).
        type_coerce(_COUNTS, String).label("particle_counts_per_100ml"),
    )
    .where(_SAMPLES.c.valve_id == bindparam("valve_id"), _SAMPLES.c.voided_at.is_(None))
    .order_by(_SAMPLES.c.flight_cycles, _SAMPLES.c.sample_id)
)
REAL_INSTALLS = (
    select(
        _INSTALLS.c.aircraft_registration,
        _INSTALLS.c.system,
        _INSTALLS.c.aircraft_flight_cycles_at_install,
        _INSTALLS.c.aircraft_flight_cycles_at_removal,
        _INSTALLS.c.flight_cycles_at_install,
    )
    .where(
        _INSTALLS.c.valve_id == bindparam("valve_id"),
        _INSTALLS.c.aircraft_registration.is_not(None),
        _INSTALLS.c.voided_at.is_(None),
    )
    .order_by(_INSTALLS.c.flight_cycles_at_install, _INSTALLS.c.id)
)
# Every installation's start and its aircraft's own duty (null: the type's), for
# the valves of aircraft with a duty of their own (issue 11).
DUTIES = (
    select(
        _INSTALLS.c.flight_cycles_at_install,
        _INSTALLS.c.aircraft_registration,
        _AIRCRAFT.c.duty,
    )
    .select_from(
        _INSTALLS.outerjoin(
            _AIRCRAFT, _AIRCRAFT.c.registration == _INSTALLS.c.aircraft_registration
        )
    )
    .where(
        _INSTALLS.c.valve_id == bindparam("valve_id"), _INSTALLS.c.voided_at.is_(None)
    )
    .order_by(_INSTALLS.c.flight_cycles_at_install, _INSTALLS.c.id)
)
RESTARTS = (
    select(
        _VISITS.c.flight_cycles,
        _VISITS.c.clearance_after_um,
        _VISITS.c.visit_id,
        _VISITS.c.work,
    )
    .where(
        _VISITS.c.valve_id == bindparam("valve_id"),
        _VISITS.c.voided_at.is_(None),
        _VISITS.c.work.in_(("overhaul", "pilot_stage_replaced")),
    )
    .order_by(_VISITS.c.flight_cycles, _VISITS.c.performed_at)
)


def _has_counts(value: Any) -> bool:
    """Whether a sample's ``particle_counts_per_100ml`` holds counts: its JSON
    text (SQLite) or its decoded value (psycopg decodes JSON itself)."""
    if isinstance(value, str):
        return value not in ("null", "{}", "")
    return bool(value)


@dataclass(frozen=True, slots=True)
class Restart:
    """A wear restart: an overhaul or a new pilot stage at the valve's count."""

    flight_cycles: int
    clearance_um: float | None
    visit_id: str


@dataclass(slots=True)
class History:
    """What the engine needs for one answer: the valve row, the stretch's start
    and initial clearance, and its samples in the valve's counter."""

    valve: Any
    cycles: list[int]
    levels: list[float]
    ids: list[str]
    install_cycles: int
    initial_clearance_um: float
    latest: int
    level_steps: list[int] = field(default_factory=list)
    measured: list[bool] = field(default_factory=list)
    """Per sample: True when its level comes from particle counts (continuous)."""
    duties: list[tuple[int, str | None, Any]] = field(default_factory=list)
    """Per installation, ``(valve count at install, registration, the aircraft's
    own duty or None)``; empty when no aircraft of the valve has its own duty."""

    @property
    def latest_counter(self) -> int:
        """The valve's latest known counter (its counter or its last sample)."""
        return self.latest


@dataclass(slots=True)
class ValveRecords:
    """All of a valve's path records, read once (samples in order of cycles)."""

    valve: Any
    cycles: list[int]
    levels: list[float]
    ids: list[str]
    restarts: list[Restart] = field(default_factory=list)
    level_steps: list[int] = field(default_factory=list)
    measured: list[bool] = field(default_factory=list)
    """Per sample: True when its level comes from particle counts (continuous)."""
    duties: list[tuple[int, str | None, Any]] = field(default_factory=list)
    """As :attr:`History.duties`."""

    @property
    def latest_counter(self) -> int:
        """The valve's counter or its last sample's count, whichever is larger."""
        last = self.cycles[-1] if self.cycles else 0
        return int(max(self.valve.flight_cycles, last))

    def view(
        self, as_of: int | None, type_initial_um: float, *, as_known: bool = False
    ) -> History:
        """The stretch the engine integrates for an answer at ``as_of`` (default
        the latest counter)."""
        at = self.latest_counter if as_of is None else as_of
        start = int(self.valve.flight_cycles_at_install)
        x0 = float(self.valve.initial_clearance_um)
        end: int | None = None
        restarted = False
        for r in self.restarts:
            if r.flight_cycles <= at:
                start, restarted = r.flight_cycles, True
                x0 = r.clearance_um if r.clearance_um is not None else type_initial_um
            elif end is None:
                end = r.flight_cycles
        # The cycles are sorted (load reads them in order): the stretch is one
        # slice, found by bisection (not a pass over every sample).
        lo = (bisect_right if restarted else bisect_left)(self.cycles, start)
        hi = len(self.cycles) if end is None else bisect_right(self.cycles, end)
        if as_known:
            hi = min(hi, bisect_right(self.cycles, at))
        hi = max(lo, hi)
        cycles = self.cycles[lo:hi]
        levels = self.levels[lo:hi]
        ids = self.ids[lo:hi]
        measured = self.measured[lo:hi]
        if restarted and not cycles:
            # No sample since the restart yet: the oil last seen holds.
            before = [i for i, c in enumerate(self.cycles) if c <= start]
            if before:
                j = before[-1]
                cycles, levels, ids = [start], [self.levels[j]], [self.ids[j]]
                measured = [self.measured[j]]
        latest = self.latest_counter
        if as_known:
            latest = min(latest, at)
        steps = [c for c in self.level_steps if c > start and (end is None or c <= end)]
        return History(
            self.valve,
            cycles,
            levels,
            ids,
            start,
            x0,
            latest,
            steps,
            measured,
            self.duties,
        )


def load(conn: Connection, valve: Any) -> ValveRecords:
    """Read a valve's samples, its systems' samples while installed and its
    restarts (one indexed range read each)."""
    vid = valve.valve_id
    by_cycles: dict[int, tuple[float, str, bool]] = {}
    installs = conn.execute(REAL_INSTALLS, {"valve_id": vid}).all()
    if installs:
        windows = []
        for inst in installs:
            cond = and_(
                _SYSTEM.c.registration == inst.aircraft_registration,
                _SYSTEM.c.system == inst.system,
                _SYSTEM.c.aircraft_flight_cycles
                >= inst.aircraft_flight_cycles_at_install,
            )
            if inst.aircraft_flight_cycles_at_removal is not None:
                cond = and_(
                    cond,
                    _SYSTEM.c.aircraft_flight_cycles
                    <= inst.aircraft_flight_cycles_at_removal,
                )
            windows.append(cond)
        rows = conn.execute(
            select(
                _SYSTEM.c.registration,
                _SYSTEM.c.system,
                _SYSTEM.c.aircraft_flight_cycles,
                _SYSTEM.c.level,
                _SYSTEM.c.sample_id,
                _SYSTEM.c.particle_counts_per_100ml,
            ).where(_SYSTEM.c.voided_at.is_(None), or_(*windows))
        ).all()
        for r in rows:
            for inst in installs:  # later installations win at a shared count
                lo = inst.aircraft_flight_cycles_at_install
                hi = inst.aircraft_flight_cycles_at_removal
                if (
                    r.registration == inst.aircraft_registration
                    and r.system == inst.system
                    and lo <= r.aircraft_flight_cycles
                    and (hi is None or r.aircraft_flight_cycles <= hi)
                ):
                    count = inst.flight_cycles_at_install + (
                        r.aircraft_flight_cycles - lo
                    )
                    by_cycles[int(count)] = (
                        float(r.level),
                        r.sample_id,
                        bool(r.particle_counts_per_100ml),
                    )
    own = conn.execute(OWN, {"valve_id": vid}).all()
    # A move to another aircraft (or a first installation after a spell without
    # one) changes the oil: the level steps there, so the path never runs from
    # one system's samples to another's.
    moves = {
        int(inst.flight_cycles_at_install)
        for inst in installs
        if inst.flight_cycles_at_install > valve.flight_cycles_at_install
    }
    steps: set[int] = set()
    if installs:
        anchors = _fluid_events(conn, installs, steps)
        own_counts = {int(r.flight_cycles) for r in own}
        for count, value in anchors.items():
            # A real sample at the event's count is taken after it: it wins.
            if count not in own_counts and count not in by_cycles:
                by_cycles[count] = value
    if not by_cycles:
        # Column by column (one transposition, not four passes over the rows).
        own_cycles, own_levels, own_ids, own_counts_json = (
            zip(*own, strict=True) if own else ((), (), (), ())
        )
        cycles = list(own_cycles)
        levels = list(map(float, own_levels))
        ids = list(own_ids)
        measured = list(map(_has_counts, own_counts_json))
    else:
        merged: dict[int, tuple[float, str, bool]] = dict(by_cycles)
        for r in own:
            merged[int(r.flight_cycles)] = (
                float(r.level),
                r.sample_id,
                _has_counts(r.particle_counts_per_100ml),
            )
        keys = sorted(merged)
        cycles = keys
        levels = [merged[k][0] for k in keys]
        ids = [merged[k][1] for k in keys]
        measured = [merged[k][2] for k in keys]
    # A sample at the move's count was drawn before it (on the old system): the
    # step then comes one cycle later, so the new system's level holds from there.
    seen = set(cycles)
    steps |= {m + 1 if m in seen else m for m in moves}
    restarts = [
        Restart(int(r.flight_cycles), r.clearance_after_um, r.visit_id)
        for r in conn.execute(RESTARTS, {"valve_id": vid})
    ]
    duties = [
        (int(r.flight_cycles_at_install), r.aircraft_registration, r.duty)
        for r in conn.execute(DUTIES, {"valve_id": vid})
    ]
    if all(d is None for _, _, d in duties):
        duties = []  # every stretch at the type's duty: answers as before
    return ValveRecords(
        valve, cycles, levels, ids, restarts, sorted(steps), measured, duties
    )


def _fluid_events(
    conn: Connection, installs: list[Any], steps: set[int]
) -> dict[int, tuple[float, str, bool]]:
    """Level steps (valve counts) at the fluid events of the systems while the
    valve was installed there, and the stated levels after them (anchors)."""
    anchors: dict[int, tuple[float, str, bool]] = {}
    for inst in installs:
        query = select(
            _EVENTS.c.aircraft_flight_cycles, _EVENTS.c.level_after, _EVENTS.c.event_id
        ).where(
            _EVENTS.c.registration == inst.aircraft_registration,
            _EVENTS.c.system == inst.system,
            _EVENTS.c.voided_at.is_(None),
            _EVENTS.c.aircraft_flight_cycles >= inst.aircraft_flight_cycles_at_install,
        )
        if inst.aircraft_flight_cycles_at_removal is not None:
            query = query.where(
                _EVENTS.c.aircraft_flight_cycles
                <= inst.aircraft_flight_cycles_at_removal
            )
        for e in conn.execute(query):
            count = int(
                inst.flight_cycles_at_install
                + (e.aircraft_flight_cycles - inst.aircraft_flight_cycles_at_install)
            )
            steps.add(count)
            if e.level_after is not None:
                anchors[count] = (
                    float(e.level_after),
                    f"{e.event_id} (class after)",
                    False,
                )
    return anchors


def with_records(session: Any) -> set[str]:
    """Ids of the valves whose path has more than their own samples: installed
    (now or before) on a system with samples or fluid events, or on an aircraft
    with its own duty, or restarted."""
    systems = (
        select(_SYSTEM.c.registration, _SYSTEM.c.system)
        .where(_SYSTEM.c.voided_at.is_(None))
        .union(
            select(_EVENTS.c.registration, _EVENTS.c.system).where(
                _EVENTS.c.voided_at.is_(None)
            )
        )
        .subquery()
    )
    on_systems = (
        select(_INSTALLS.c.valve_id)
        .join(
            systems,
            and_(
                _INSTALLS.c.aircraft_registration == systems.c.registration,
                _INSTALLS.c.system == systems.c.system,
            ),
        )
        .where(_INSTALLS.c.voided_at.is_(None))
    )
    restarted = select(_VISITS.c.valve_id).where(
        _VISITS.c.voided_at.is_(None),
        _VISITS.c.work.in_(("overhaul", "pilot_stage_replaced")),
    )
    on_duty = (
        select(_INSTALLS.c.valve_id)
        .join(_AIRCRAFT, _AIRCRAFT.c.registration == _INSTALLS.c.aircraft_registration)
        .where(_INSTALLS.c.voided_at.is_(None), _AIRCRAFT.c.duty.is_not(None))
    )
    return {r[0] for r in session.execute(union(on_systems, restarted, on_duty))}
