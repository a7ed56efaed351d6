"""A valve's rows read as the engine's inputs: the valve, its installations,
its samples and the fleet factor of its type, with the revisions that key the
memoised answers.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Protocol

from sqlalchemy import Connection, bindparam, func, select
from sqlalchemy.orm import Session

from app.core.errors import (
    NoSamples,
    UnprocessableInput,
    ValveNotFound,
    field_error,
)
from app.models import Installation, TypePopulation, Valve
from app.prognosis import wear
from app.records import records as records_service
from app.records import valve_history
from app.records.state import ServiceState
from app.records.valve_history import History as _History
from app.records.valve_history import ValveRow
from engine.parameters import ValveType
from engine.population import MIN_VALVES
from engine.units import MICROMETRE

_VALVES = Valve.__table__


_POPULATIONS = TypePopulation.__table__


# The valve row and its type's population revision (fleet learning): answers are
# memoised per (valve revision, population revision).
_INSTALLATIONS = Installation.__table__


# the first failure report of the valve: a removal with a confirmed failure
_FAILURE_REPORT = (
    select(func.min(_INSTALLATIONS.c.flight_cycles_at_removal))
    .where(
        _INSTALLATIONS.c.valve_id == _VALVES.c.valve_id,
        _INSTALLATIONS.c.confirmed_failure.is_(True),
        _INSTALLATIONS.c.flight_cycles_at_removal.is_not(None),
    )
    .scalar_subquery()
)


_VALVE_ROWS = select(
    _VALVES,
    _FAILURE_REPORT.label("failure_report_flight_cycles"),
    func.coalesce(_POPULATIONS.c.revision, 0).label("population_revision"),
    _POPULATIONS.c.enabled.label("population_enabled"),
    _POPULATIONS.c.valves.label("population_valves"),
    _POPULATIONS.c.median.label("population_median"),
    _POPULATIONS.c.log_sigma.label("population_log_sigma"),
).select_from(
    _VALVES.outerjoin(_POPULATIONS, _POPULATIONS.c.type_id == _VALVES.c.valve_type)
)


_VALVE_BY_ID = _VALVE_ROWS.where(_VALVES.c.valve_id == bindparam("valve_id"))


class AnswerRow(ValveRow, Protocol):
    """The row of :func:`read_valve`: the valve's columns, its first confirmed
    failure report and its type population's columns (fleet learning; all None
    but the revision, 0, when the type has no population row: read the others
    only when ``population_median`` is set)."""

    @property
    def failure_report_flight_cycles(self) -> int | None: ...
    @property
    def population_revision(self) -> int: ...
    @property
    def population_enabled(self) -> bool | None: ...
    @property
    def population_valves(self) -> int: ...
    @property
    def population_median(self) -> float | None: ...
    @property
    def population_log_sigma(self) -> float: ...


@contextmanager
def _connection(state: ServiceState, session: Session | None) -> Iterator[Connection]:
    if session is not None:
        yield session.connection()
        return
    with state.db.engine.connect() as conn:
        yield conn


def _revisions(valve: AnswerRow) -> tuple[int, int]:
    """The memo key's revisions: the valve's and its type's population's."""
    return int(valve.revision), int(valve.population_revision)


def fleet_factor_of(pop: Any) -> tuple[float, float] | None:
    """As :func:`fleet_factor`, from a ``type_populations`` row."""
    return _switched(pop.enabled, pop.valves, pop.median, pop.log_sigma)


def fleet_factor(valve: AnswerRow) -> tuple[float, float] | None:
    """The type's fleet prior of the erosion-rate factor, ``(median, log_sigma)``,
    when its switch is on (the row of :func:`read_valve`); else None.

    A valve without measurements then erodes at ``median`` times the type's
    depth per cycle, with the Monte Carlo's factor spread ``log_sigma``
    (docs/model.md, fleet learning)."""
    if valve.population_median is None:
        return None
    return _switched(
        valve.population_enabled,
        valve.population_valves,
        valve.population_median,
        valve.population_log_sigma,
    )


def _switched(
    enabled: bool | None, valves: int, median: float, log_sigma: float
) -> tuple[float, float] | None:
    """``(median, log_sigma)`` when the switch is on, or unset and at least
    :data:`MIN_VALVES` valves inform the fit; else None."""
    if enabled is None:
        enabled = int(valves) >= MIN_VALVES
    return (float(median), float(log_sigma)) if enabled else None


def read_valve(conn: Connection, valve_id: str) -> AnswerRow:
    """The valve row (primary-key read through Core; 404 if unknown)."""
    row = conn.execute(_VALVE_BY_ID, {"valve_id": valve_id}).first()
    if row is None:
        raise ValveNotFound(
            f"Valve {valve_id!r} does not exist; register it with POST /valves."
        )
    return row


def read_valves(conn: Connection, valve_ids: list[str]) -> list[AnswerRow]:
    """The rows of :func:`read_valve` of many valves in order of id, in one
    read per :data:`app.records.records.CHUNK` ids (unknown ids left out)."""
    query = _VALVE_ROWS.where(
        _VALVES.c.valve_id.in_(bindparam("ids", expanding=True))
    ).order_by(_VALVES.c.valve_id)
    return [
        row
        for chunk in records_service.chunks(sorted(set(valve_ids)))
        for row in conn.execute(query, {"ids": list(chunk)})
    ]


def _load_records(conn: Connection, valve: ValveRow) -> valve_history.ValveRecords:
    """The valve's samples (own and its systems'), installations and restarts."""
    return valve_history.load(conn, valve)


def _view(
    state: ServiceState,
    records: valve_history.ValveRecords,
    at_flight_cycles: int | None,
    as_known: bool,
) -> _History:
    vt = state.types.resolve(None, records.valve.valve_type)
    return records.view(
        at_flight_cycles,
        vt.pilot.initial_clearance / MICROMETRE,
        as_known=as_known,
    )


def _need_samples(valve_id: str) -> NoSamples:
    return NoSamples(
        f"Valve {valve_id!r} has no oil samples yet: post at least one sample "
        f"(POST /valves/{valve_id}/oil-samples or POST /oil-samples/batch) to "
        "estimate its wear.",
    )


def _as_of(h: _History, at_flight_cycles: int | None) -> int:
    if at_flight_cycles is None:
        return h.latest_counter
    install = h.valve.flight_cycles_at_install
    if at_flight_cycles < install:
        msg = f"{at_flight_cycles} is before the valve's installation at {install}"
        raise UnprocessableInput(
            f"at_flight_cycles: {msg}",
            [field_error(["query", "at_flight_cycles"], msg)],
        )
    return at_flight_cycles


LEDGER_MEMO_MAX = 500
"""Clearance answers with longer ledgers are not memoised (bounded memory)."""


LIFE_FIELDS = {"as_of_cycles": "at_flight_cycles", "cycles": "flight_cycles"}


def _engine_inputs(state: ServiceState, h: _History) -> tuple[ValveType, float, float]:
    valve = h.valve
    vt = state.types.resolve(None, valve.valve_type)
    th = wear.threshold_m(state, valve.valve_type, vt)
    k = wear.depth_per_cycle(state, valve.valve_type, vt, h.initial_clearance_um)
    return vt, th, k
