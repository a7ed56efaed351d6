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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy import (
    Connection,
    and_,
    bindparam,
    or_,
    select,
    union,
)

from app.records import history_queries
from app.records.records import chunks


def _has_counts(value: Any) -> bool:
    """Whether a sample's ``particle_counts_per_100ml`` holds counts: its JSON
    text (SQLite) or its decoded value (psycopg decodes JSON itself)."""
    if isinstance(value, str):
        return value not in ("null", "{}", "")
    return bool(value)


class ValveRow(Protocol):
    """A valve's row as a story reads it: an ORM :class:`app.models.Valve` or a
    Core row of the ``valves`` table (with more columns, for an answer:
    :class:`app.prognosis.inputs.AnswerRow`)."""

    @property
    def valve_id(self) -> str: ...
    @property
    def valve_type(self) -> str: ...
    @property
    def flight_cycles_at_install(self) -> int: ...
    @property
    def initial_clearance_um(self) -> float: ...
    @property
    def flight_cycles(self) -> int: ...
    @property
    def revision(self) -> int: ...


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

    valve: ValveRow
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

    valve: ValveRow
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


def load(conn: Connection, valve: ValveRow) -> ValveRecords:
    """Read a valve's samples, its systems' samples while installed and its
    restarts (one indexed range read each)."""
    vid = {"valve_id": valve.valve_id}
    installs = conn.execute(history_queries.REAL_INSTALLS, vid).all()
    systems, events = _system_records(conn, installs)
    return _assemble(
        valve,
        installs,
        conn.execute(history_queries.OWN, vid).all(),
        conn.execute(history_queries.RESTARTS, vid).all(),
        conn.execute(history_queries.DUTIES, vid).all(),
        systems,
        events,
        _own_dates(conn, valve.valve_id),
    )


def load_many(conn: Connection, valves: Sequence[ValveRow]) -> dict[str, ValveRecords]:
    """:func:`load` of many valves at once: one read per table for all of them
    (in ``IN`` lists of :data:`app.records.records.CHUNK` ids), not one per
    valve; the same records, valve id -> records.

    Parameters
    ----------
    conn : Connection
        The connection to read through (one snapshot for all the valves).
    valves : sequence of rows
        The valve rows (as for :func:`load`; each record's ``valve``).

    Returns
    -------
    dict of str to ValveRecords
        Every valve's records, by valve id.
    """
    rows: dict[str, dict[str, list[Any]]] = {
        name: {} for name, _ in history_queries._BULK
    }
    ids = sorted({v.valve_id for v in valves})
    for chunk in chunks(ids):
        for name, query in history_queries._BULK:
            for r in conn.execute(query, {"valve_ids": list(chunk)}):
                rows[name].setdefault(r.valve_id, []).append(r)
    installs = rows["installs"]
    on_systems = [i for v in installs.values() for i in v]
    if on_systems:
        # only the installations on systems with records need their windows read
        recorded = {
            (r[0], r[1]) for r in conn.execute(history_queries._RECORDED_SYSTEMS)
        }
        on_systems = [
            i for i in on_systems if (i.aircraft_registration, i.system) in recorded
        ]
    systems, events = _system_records(conn, on_systems)
    return {
        v.valve_id: _assemble(
            v,
            installs.get(v.valve_id, []),
            rows["own"].get(v.valve_id, []),
            rows["restarts"].get(v.valve_id, []),
            rows["duties"].get(v.valve_id, []),
            systems,
            events,
            _own_dates(conn, v.valve_id),
        )
        for v in valves
    }


_Pair = tuple[str, str]


_OWN_DATES = select(
    history_queries._SAMPLES.c.flight_cycles, history_queries._SAMPLES.c.sampled_at
).where(
    history_queries._SAMPLES.c.valve_id == bindparam("valve_id"),
    history_queries._SAMPLES.c.voided_at.is_(None),
    history_queries._SAMPLES.c.flight_cycles.in_(bindparam("counts", expanding=True)),
)


def _own_dates(
    conn: Connection, valve_id: str
) -> Callable[[list[int]], dict[int, datetime]]:
    """When the valve's own samples at some counts were drawn (read only for
    the counts of fluid events that share a count with a sample)."""

    def at(counts: list[int]) -> dict[int, datetime]:
        rows = conn.execute(_OWN_DATES, {"valve_id": valve_id, "counts": counts})
        return {int(r.flight_cycles): r.sampled_at for r in rows}

    return at


def _system_records(
    conn: Connection, installs: Sequence[Any]
) -> tuple[dict[_Pair, list[Any]], dict[_Pair, list[Any]]]:
    """The samples and fluid events (not voided) of the aircraft systems of
    ``installs`` within their windows, by ``(registration, system)``: one read
    of each table per :data:`WINDOWS` installations (:func:`_assemble` then
    matches each row to its valve's installations)."""
    found: tuple[dict[str, Any], dict[str, Any]] = ({}, {})
    for start in range(0, len(installs), WINDOWS):
        part = installs[start : start + WINDOWS]
        for table, query, key, out in (
            (
                history_queries._SYSTEM,
                history_queries._SYSTEM_ROWS,
                "sample_id",
                found[0],
            ),
            (
                history_queries._EVENTS,
                history_queries._EVENT_ROWS,
                "event_id",
                found[1],
            ),
        ):
            windows = [_window(table, inst) for inst in part]
            where = (table.c.voided_at.is_(None), or_(*windows))
            out.update((getattr(r, key), r) for r in conn.execute(query.where(*where)))
    systems: dict[_Pair, list[Any]] = {}
    events: dict[_Pair, list[Any]] = {}
    for rows, by_pair in ((found[0], systems), (found[1], events)):
        # each row once, in the queries' order (overlapping windows of several
        # installations read some rows more than once)
        for r in sorted(rows.values(), key=lambda r: (r[0], r[1], r[2], r[4])):
            by_pair.setdefault((r.registration, r.system), []).append(r)
    return systems, events


WINDOWS = 100
"""Installations per read of the systems' records (one ``OR`` term each)."""


def _window(table: Any, inst: Any) -> Any:
    """The rows of ``table`` on the installation's system while installed."""
    cond = and_(
        table.c.registration == inst.aircraft_registration,
        table.c.system == inst.system,
        table.c.aircraft_flight_cycles >= inst.aircraft_flight_cycles_at_install,
    )
    if inst.aircraft_flight_cycles_at_removal is not None:
        cond = and_(
            cond,
            table.c.aircraft_flight_cycles <= inst.aircraft_flight_cycles_at_removal,
        )
    return cond


def _in_window(inst: Any, aircraft_flight_cycles: int) -> bool:
    """Whether an aircraft count is within an installation (ends included)."""
    hi = inst.aircraft_flight_cycles_at_removal
    return inst.aircraft_flight_cycles_at_install <= aircraft_flight_cycles and (
        hi is None or aircraft_flight_cycles <= hi
    )


def _assemble(
    valve: Any,
    installs: Sequence[Any],
    own: Sequence[Any],
    restart_rows: Sequence[Any],
    duty_rows: Sequence[Any],
    systems: dict[_Pair, list[Any]],
    events: dict[_Pair, list[Any]],
    own_dates: Callable[[list[int]], dict[int, datetime]] | None = None,
) -> ValveRecords:
    """A valve's records from its rows (:func:`load`, :func:`load_many`);
    ``own_dates``: when its own samples at given counts were drawn."""
    by_cycles: dict[int, tuple[float, str, bool]] = {}
    drawn: dict[int, datetime] = {}  # the systems' samples' dates, by valve count
    for inst in installs:  # later installations win at a shared count
        lo = inst.aircraft_flight_cycles_at_install
        for r in systems.get((inst.aircraft_registration, inst.system), ()):
            if _in_window(inst, r.aircraft_flight_cycles):
                count = inst.flight_cycles_at_install + (r.aircraft_flight_cycles - lo)
                by_cycles[int(count)] = (
                    float(r.level),
                    r.sample_id,
                    bool(r.particle_counts_per_100ml),
                )
                drawn[int(count)] = r.sampled_at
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
        at_events, anchors = _fluid_events(installs, events)
        own_counts = {int(r.flight_cycles) for r in own}
        shared = sorted(c for c in at_events if c in own_counts)
        if shared and own_dates is not None:
            drawn.update(own_dates(shared))  # the valve's own sample wins
        for count, performed_at in at_events.items():
            # A sample at the event's count is on the side its date puts it:
            # drawn before the event, or at the same time, its level holds to
            # the event and the step comes one cycle later; drawn after it, it
            # is the level after the event.
            when = drawn.get(count)
            before = when is not None and when <= performed_at
            step = count + 1 if before else count
            steps.add(step)
            if count in anchors and step not in own_counts and step not in by_cycles:
                by_cycles[step] = anchors[count]  # a real sample there wins
    if not by_cycles:
        # Column by column (one transposition, not four passes over the rows).
        own_cycles, own_levels, own_ids, own_counts_json = (
            zip(*((r[0], r[1], r[2], r[3]) for r in own), strict=True)
            if own
            else ((), (), (), ())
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
        for r in restart_rows
    ]
    duties = [
        (int(r.flight_cycles_at_install), r.aircraft_registration, r.duty)
        for r in duty_rows
    ]
    if all(d is None for _, _, d in duties):
        duties = []  # every stretch at the type's duty: answers as before
    return ValveRecords(
        valve, cycles, levels, ids, restarts, sorted(steps), measured, duties
    )


def _fluid_events(
    installs: Sequence[Any], events: dict[_Pair, list[Any]]
) -> tuple[dict[int, datetime], dict[int, tuple[float, str, bool]]]:
    """The fluid events of the systems while the valve was installed there (valve
    count -> when performed), and the stated levels after them (anchors)."""
    at: dict[int, datetime] = {}
    anchors: dict[int, tuple[float, str, bool]] = {}
    for inst in installs:
        for e in events.get((inst.aircraft_registration, inst.system), ()):
            if not _in_window(inst, e.aircraft_flight_cycles):
                continue
            count = int(
                inst.flight_cycles_at_install
                + (e.aircraft_flight_cycles - inst.aircraft_flight_cycles_at_install)
            )
            at[count] = e.performed_at
            if e.level_after is not None:
                anchors[count] = (
                    float(e.level_after),
                    f"{e.event_id} (class after)",
                    False,
                )
    return at, anchors


def with_records(session: Any) -> set[str]:
    """Ids of the valves whose path has more than their own samples: installed
    (now or before) on a system with samples or fluid events, or on an aircraft
    with its own duty, or restarted."""
    systems = (
        select(history_queries._SYSTEM.c.registration, history_queries._SYSTEM.c.system)
        .where(history_queries._SYSTEM.c.voided_at.is_(None))
        .union(
            select(
                history_queries._EVENTS.c.registration, history_queries._EVENTS.c.system
            ).where(history_queries._EVENTS.c.voided_at.is_(None))
        )
        .subquery()
    )
    on_systems = (
        select(history_queries._INSTALLS.c.valve_id)
        .join(
            systems,
            and_(
                history_queries._INSTALLS.c.aircraft_registration
                == systems.c.registration,
                history_queries._INSTALLS.c.system == systems.c.system,
            ),
        )
        .where(history_queries._INSTALLS.c.voided_at.is_(None))
    )
    restarted = select(history_queries._VISITS.c.valve_id).where(
        history_queries._VISITS.c.voided_at.is_(None),
        history_queries._VISITS.c.work.in_(("overhaul", "pilot_stage_replaced")),
    )
    on_duty = (
        select(history_queries._INSTALLS.c.valve_id)
        .join(
            history_queries._AIRCRAFT,
            history_queries._AIRCRAFT.c.registration
            == history_queries._INSTALLS.c.aircraft_registration,
        )
        .where(
            history_queries._INSTALLS.c.voided_at.is_(None),
            history_queries._AIRCRAFT.c.duty.is_not(None),
        )
    )
    return {r[0] for r in session.execute(union(on_systems, restarted, on_duty))}
