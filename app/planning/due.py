"""The due list: what to replace, by when, on which aircraft (``GET /fleet/due``).

For every valve with samples: remaining flight cycles (deterministic and the
fleet Monte Carlo's p05/p50/p95, :func:`engine.fleet.fleet_life_distribution`, one
vectorised pass per valve type; a valve whose own answer is weighed by its
measurements takes that answer's p05/p50/p95 and its posterior's quantile grid,
so its row is its own ``GET /valves/{id}/remaining-life``), the count at
failure on the planning basis (p05 by default: plan on the cautious side), the
date it is reached at the aircraft's utilisation
(:mod:`app.records.utilisation`; until aircraft carry a counter history, from
the dates and counts of the oil samples of the valves on the aircraft), and the
probability of failure before a date. Rows are grouped by aircraft as work
packages.

The fleet's forecast is computed once per fleet state and scenario: the key is
the number of valves and the sum of their revisions (every change to a valve or
its samples raises its revision), read in one aggregate query; filters, basis and
dates are applied to the memoised forecast.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import typing
from dataclasses import dataclass
from datetime import date, datetime
from typing import Any, Literal

import numpy as np
import pydantic_core
from sqlalchemy import false, func, select

from app.core.csv_guard import guard_text
from app.core.errors import AppError, NoSamples
from app.models import (
    CounterReading,
    Installation,
    Measurement,
    OilSample,
    ShopVisit,
    TypePopulation,
    Valve,
)
from app.prognosis import duty_wear, inputs, life
from app.prognosis.engine_errors import api_fields
from app.prognosis.thresholds import monte_carlo_settings
from app.prognosis.wear import depth_per_cycle, threshold_m
from app.records import aircraft_duty, measurement_rows, population, valve_history
from app.records.state import ServiceState
from app.records.utilisation import Utilisation, utilisation
from app.schemas.due import DueSort
from engine import fleet as engine_fleet
from engine.forecast import Forecast
from engine.units import MICROMETRE

Basis = Literal["p05", "p50", "deterministic"]
_INT_CAP = 2_000_000_000
_POPULATIONS = TypePopulation.__table__
_VALVES = Valve.__table__
_SAMPLES = OilSample.__table__
_READINGS = CounterReading.__table__
_INSTALLS = Installation.__table__
_MEASUREMENTS = Measurement.__table__
_VISITS = ShopVisit.__table__


def _whole(value: float) -> int:
    if not math.isfinite(value):
        return _INT_CAP
    return int(min(max(math.floor(value), 0), _INT_CAP))


@dataclass(slots=True)
class _TypeForecast:
    type_id: str
    index: list[int]  # positions in the fleet's valve list
    dist: engine_fleet.FleetLifeDistribution
    threshold_um: float


@dataclass(slots=True)
class FleetForecast:
    """The memoised forecast of the whole fleet for one scenario."""

    valves: list[Any]
    groups: list[_TypeForecast]
    utilisation: dict[str, Utilisation | None]
    without_samples: int
    not_evaluated: list[dict[str, Any]]
    as_of: dict[str, int]
    counter_offset: dict[str, int]
    """Per valve: its count minus its aircraft's, where the aircraft's dated
    counter readings give the utilisation (in aircraft counts); else absent."""
    off_wing: frozenset[str] = frozenset()
    """Valves removed from their last aircraft and not installed on another."""


def fleet_key(state: ServiceState) -> tuple[int, int, int]:
    """``(valves, sum of revisions, sum of population revisions)``: changes
    whenever any valve or sample does, or a type's fleet prior."""
    with state.db.engine.connect() as conn:
        row = conn.execute(
            select(func.count(), func.coalesce(func.sum(_VALVES.c.revision), 0))
        ).one()
        pops = conn.execute(
            select(func.coalesce(func.sum(_POPULATIONS.c.revision), 0))
        ).scalar_one()
    return int(row[0]), int(row[1]), int(pops)


def _aircraft_key(valve: Any) -> str:
    reg = valve.aircraft_registration
    return reg if reg else f"valve {valve.valve_id}"


def _forecast(state: ServiceState, scenario: str, monte_carlo: bool) -> FleetForecast:
    """The fleet's valves, utilisation and (``monte_carlo``) the vectorised
    fleet Monte Carlo per valve type."""
    with state.db.engine.connect() as conn:
        valves = conn.execute(
            select(
                _VALVES.c.valve_id,
                _VALVES.c.valve_type,
                _VALVES.c.part_number,
                _VALVES.c.serial_number,
                _VALVES.c.aircraft_registration,
                _VALVES.c.position,
                _VALVES.c.flight_cycles_at_install,
                _VALVES.c.initial_clearance_um,
                _VALVES.c.flight_cycles,
            ).order_by(_VALVES.c.valve_id)
        ).all()
        rows = conn.execute(
            select(
                _SAMPLES.c.valve_id,
                _SAMPLES.c.flight_cycles,
                _SAMPLES.c.level,
                _SAMPLES.c.sampled_at,
            )
            .where(_SAMPLES.c.voided_at.is_(None))
            .order_by(_SAMPLES.c.valve_id, _SAMPLES.c.flight_cycles)
        ).all()
        counters = conn.execute(
            select(
                _READINGS.c.registration, _READINGS.c.flight_cycles, _READINGS.c.read_at
            ).where(
                _READINGS.c.read_at.is_not(None),
                _READINGS.c.read_at_estimated.is_(false()),
                _READINGS.c.voided_at.is_(None),
            )
        ).all()
        open_installs = {
            r.valve_id: int(r.flight_cycles_at_install)
            - int(r.aircraft_flight_cycles_at_install)
            for r in conn.execute(
                select(
                    _INSTALLS.c.valve_id,
                    _INSTALLS.c.flight_cycles_at_install,
                    _INSTALLS.c.aircraft_flight_cycles_at_install,
                ).where(
                    _INSTALLS.c.aircraft_registration.is_not(None),
                    _INSTALLS.c.aircraft_flight_cycles_at_removal.is_(None),
                    _INSTALLS.c.voided_at.is_(None),
                )
            )
        }
        on_aircraft = set(
            conn.execute(
                select(_INSTALLS.c.valve_id).where(
                    _INSTALLS.c.aircraft_registration.is_not(None),
                    _INSTALLS.c.voided_at.is_(None),
                )
            ).scalars()
        )
        # Valves whose path has more than their own samples (their systems'
        # samples, fluid events, overhauls): their history as the records give it.
        special = valve_history.with_records(conn)
        paths = valve_history.load_many(
            conn, [v for v in valves if v.valve_id in special]
        )
    by_valve: dict[str, list[Any]] = {}
    for r in rows:
        by_valve.setdefault(r.valve_id, []).append(r)
    # Utilisation: an aircraft's dated counter readings, else (aircraft without
    # them, valves without an aircraft) the dates and counts of the oil samples.
    by_aircraft: dict[str, list[tuple[datetime, int]]] = {}
    for r in counters:
        by_aircraft.setdefault(r.registration, []).append(
            (r.read_at, int(r.flight_cycles))
        )
    util: dict[str, Utilisation | None] = {
        reg: utilisation(points, source="flight-cycle counter")
        for reg, points in by_aircraft.items()
    }
    util = {k: u for k, u in util.items() if u is not None}
    counter_offset = {
        v.valve_id: open_installs[v.valve_id]
        for v in valves
        if v.valve_id in open_installs and _aircraft_key(v) in util
    }
    readings: dict[str, list[tuple[datetime, int]]] = {}
    for v in valves:
        if _aircraft_key(v) in util:
            continue
        for r in by_valve.get(v.valve_id, ()):
            readings.setdefault(_aircraft_key(v), []).append(
                (r.sampled_at, r.flight_cycles)
            )
    util |= {
        key: utilisation(points, source="oil samples")
        for key, points in readings.items()
    }
    off_wing = frozenset(
        v.valve_id
        for v in valves
        if v.valve_id in on_aircraft and v.valve_id not in open_installs
    )
    groups: dict[str, list[int]] = {}
    without = 0
    for i, v in enumerate(valves):
        path = paths.get(v.valve_id)
        if v.valve_id in by_valve or (path is not None and path.cycles):
            groups.setdefault(v.valve_type, []).append(i)
        else:
            without += 1
    out: list[_TypeForecast] = []
    not_evaluated: list[dict[str, Any]] = []
    as_of: dict[str, int] = {}
    with state.db.engine.connect() as conn:
        pops = {r.type_id: r for r in conn.execute(select(_POPULATIONS))}
    for type_id, index in groups.items() if monte_carlo else ():
        members = [valves[i] for i in index]
        try:
            vt = state.types.resolve(None, type_id)
            th = threshold_m(state, type_id, vt)
            settings, distribution = monte_carlo_settings(state, type_id, vt)
            type_x0 = vt.pilot.initial_clearance / MICROMETRE
            # (cycles, levels, install count, initial clearance, latest count)
            histories = []
            views: list[Any] = []  # a records path's view, for its aircraft duty
            for v in members:
                path = paths.get(v.valve_id)
                if path is not None:
                    h = path.view(None, type_x0)
                    views.append(h)
                    histories.append(
                        (
                            [float(c) for c in h.cycles],
                            [float(lv) for lv in h.levels],
                            float(h.install_cycles),
                            float(h.initial_clearance_um),
                            int(h.latest_counter),
                        )
                    )
                    continue
                views.append(None)
                own = by_valve[v.valve_id]
                histories.append(
                    (
                        [float(r.flight_cycles) for r in own],
                        [float(r.level) for r in own],
                        float(v.flight_cycles_at_install),
                        float(v.initial_clearance_um),
                        int(max(v.flight_cycles, own[-1].flight_cycles)),
                    )
                )
            # one rate per installed clearance (most valves share the type's)
            k_of = {
                x0: depth_per_cycle(state, type_id, vt, x0)
                for x0 in {h[3] for h in histories}
            }
            ks = [k_of[h[3]] for h in histories]
            # the type's fleet prior, when on (as in each valve's answer
            # without measurements): depth per cycle x median, its log-sigma
            pop = pops.get(type_id)
            factor = 1.0
            if population.is_enabled(pop):
                factor = float(pop.median)
                settings = dataclasses.replace(
                    settings, erosion_sigma_ln=float(pop.log_sigma)
                )
            # a valve on an aircraft with its own duty: that duty's rate, the
            # past beyond it in its start clearance, its threshold (as its own
            # answer, duty_wear.aircraft_wear); the members grouped by threshold
            shifts = [0.0] * len(members)
            for j, h in enumerate(views):
                wear = None
                if h is not None:
                    wear = duty_wear.aircraft_wear(
                        state, vt, h, ks[j], th, histories[j][4]
                    )
                if wear is not None:
                    ks[j] = wear.depth_per_cycle
                    shifts[j] = wear.threshold_shift_m
                    x0_on = duty_wear.on_duty(h, wear, factor).initial_clearance_um
                    histories[j] = (*histories[j][:3], x0_on, histories[j][4])
            ks = [k * factor for k in ks]
        except AppError as exc:
            not_evaluated.append(
                {"valve_type": type_id, "valves": len(members), "detail": exc.detail}
            )
            continue
        for shift in sorted(set(shifts)):
            part = [j for j, sh in enumerate(shifts) if sh == shift]
            out.append(
                _type_forecast(
                    state,
                    type_id,
                    vt,
                    [index[j] for j in part],
                    [members[j] for j in part],
                    [histories[j] for j in part],
                    [ks[j] for j in part],
                    th + shift,
                    settings,
                    aircraft_duty.shifted(distribution, shift),
                    scenario,
                    as_of,
                )
            )
    return FleetForecast(
        list(valves), out, util, without, not_evaluated, as_of, counter_offset, off_wing
    )


def _type_forecast(
    state: ServiceState,
    type_id: str,
    vt: Any,
    index: list[int],
    members: list[Any],
    histories: list[tuple[list[float], list[float], float, float, int]],
    ks: list[float],
    th: float,
    settings: Any,
    distribution: Any,
    scenario: str,
    as_of: dict[str, int],
) -> _TypeForecast:
    """The fleet Monte Carlo of valves of one type sharing a threshold (the
    type's, or a per-nozzle type's on an aircraft duty's wear path): the
    probability of failure before a date of valves whose own answer carries no
    quantile grid."""
    cycles: list[float] = []
    levels: list[float] = []
    offsets = [0]
    counts = []
    for v, (c, lv, _, _, now) in zip(members, histories, strict=True):
        cycles.extend(c)
        levels.extend(lv)
        offsets.append(len(cycles))
        counts.append(float(now))
        as_of[v.valve_id] = now
    with api_fields({}):
        dist = engine_fleet.fleet_life_distribution(
            vt,
            np.asarray(cycles),
            np.asarray(levels),
            np.asarray(offsets),
            install_cycles=np.asarray([h[2] for h in histories]),
            initial_clearance=np.asarray([h[3] * MICROMETRE for h in histories]),
            as_of_cycles=np.asarray(counts),
            forecast=Forecast(scenario=scenario),  # type: ignore[arg-type]
            threshold=th,
            depth_per_cycle=np.asarray(ks),
            valve_ids=[v.valve_id for v in members],
            uncertainty=dataclasses.replace(settings, draws=engine_fleet.FLEET_DRAWS),
            threshold_distribution=distribution,
        )
    return _TypeForecast(type_id, index, dist, th / MICROMETRE)


def fleet_forecast(
    state: ServiceState, scenario: str, monte_carlo: bool = False
) -> FleetForecast:
    """The fleet's valves and utilisation (``monte_carlo``: with the fleet
    Monte Carlo per type), memoised per fleet state and scenario."""
    key = ("fleet-forecast", *fleet_key(state), scenario, monte_carlo)
    hit: FleetForecast | None = state.answers.get(key)
    if hit is None:
        hit = _forecast(state, scenario, monte_carlo)
        state.answers.put(key, hit)
    return hit


def valve_utilisation(
    state: ServiceState, valve_id: str, scenario: str = "hold"
) -> tuple[Utilisation, int] | None:
    """The utilisation the due list dates a valve by and the valve's count
    minus its aircraft's counter (0 where the dates come from oil samples),
    or None where it is not known."""
    fc = fleet_forecast(state, scenario)
    for v in fc.valves:
        if v.valve_id == valve_id:
            u = fc.utilisation.get(_aircraft_key(v))
            if u is None or not u.cycles_per_day > 0:
                return None
            return u, fc.counter_offset.get(valve_id, 0)
    return None


@dataclass(frozen=True, slots=True)
class OwnAnswers:
    """Every valve's own remaining-life answer (``GET
    /valves/{id}/remaining-life`` at its latest count), as the due list and the
    ranking read them."""

    entries: dict[str, tuple[dict[str, Any], tuple[float, ...] | None]]
    """Valve id -> its answer and, when it has one, its posterior's quantile
    grid of remaining cycles (levels 0, 0.01, ..., 1)."""
    without_samples: frozenset[str]
    failures: dict[str, str]
    """Valve id -> why its own answer could not be given."""
    keys: dict[str, tuple[Any, ...]] = dataclasses.field(default_factory=dict)
    """Valve id -> the memo key of its answer (its revisions): an entry whose
    key is unchanged is carried into the next fleet state as it is."""


_READ_CHUNK = 2000
"""Valves whose records are read together when their answers are computed."""


def own_answers(state: ServiceState, scenario: str) -> OwnAnswers:
    """Each valve's own remaining-life answer, memoised per fleet state and
    scenario; the answers themselves are memoised per valve revision and shared
    with the valve's own ``GET``, so a change to one valve recomputes only that
    valve's answer (and, where a type's fleet prior changes, that type's)."""
    key = ("fleet-own-answers", *fleet_key(state), scenario)
    hit: OwnAnswers | None = state.answers.get(key)
    if hit is not None:
        return hit
    last: OwnAnswers | None = state.answers.get(("fleet-own-answers", scenario))
    entries: dict[str, tuple[dict[str, Any], tuple[float, ...] | None]] = {}
    keys: dict[str, tuple[Any, ...]] = {}
    without: set[str] = set()
    failures: dict[str, str] = {}
    transient = False
    with state.db.engine.connect() as conn:
        ids = list(conn.execute(select(_VALVES.c.valve_id)).scalars())
    for start in range(0, len(ids), _READ_CHUNK):
        chunk = ids[start : start + _READ_CHUNK]
        # one read per table for the valves whose answer is not memoised
        with state.db.engine.connect() as conn:
            rows = inputs.read_valves(conn, chunk)
            known = {}
            for r in rows:
                keys[r.valve_id] = life.answer_key(r, scenario)
                carried = None
                if last is not None and last.keys.get(r.valve_id) == keys[r.valve_id]:
                    carried = last.entries.get(r.valve_id)
                known[r.valve_id] = carried or life.memoised_entry(state, r, scenario)
            todo = [r for r in rows if known[r.valve_id] is None]
            records = valve_history.load_many(conn, todo)
            readings = measurement_rows.load_many(conn, [r.valve_id for r in todo])
        for row in rows:
            vid = row.valve_id
            entry = known[vid]
            if entry is None:
                try:
                    entry = life.remaining_life_entry(
                        state,
                        None,
                        vid,
                        scenario=scenario,
                        records=records[vid],
                        readings=readings[vid],
                    )
                except NoSamples:
                    without.add(vid)
                    continue
                except AppError as exc:
                    failures[vid] = exc.detail
                    transient = transient or exc.status_code == 503
                    continue
            entries[vid] = entry
    hit = OwnAnswers(entries, frozenset(without), failures, keys)
    if not transient:  # a type still computing its tables: ask again next time
        state.answers.put(key, hit)
    state.answers.put(("fleet-own-answers", scenario), hit)
    return hit


def ranking_quantiles(state: ServiceState, scenario: str) -> dict[str, dict[str, Any]]:
    """Per valve: remaining cycles p05/p50/p95, the measurements weighing them
    and its ``headline`` (clearance, deterministic remaining cycles, failure
    count, failed), all from its own remaining-life answer as the due list's
    rows give them (``GET /fleet/remaining-life`` adds them)."""
    out: dict[str, dict[str, Any]] = {}
    for vid, (answer, _) in own_answers(state, scenario).entries.items():
        out[vid] = {
            "p05": int(answer["remaining_flight_cycles_p05"]),
            "p50": int(answer["remaining_flight_cycles_p50"]),
            "p95": int(answer["remaining_flight_cycles_p95"]),
            "measurements": int(answer["basis"].get("measurements", 0)),
            "headline": {k: answer[k] for k in HEADLINE},
        }
    return out


HEADLINE = (
    "clearance_um",
    "remaining_flight_cycles",
    "predicted_failure_flight_cycles",
    "failed",
)
"""The deterministic fields of a valve's ranking entry taken from its answer."""


def _util_public(u: Utilisation | None) -> dict[str, Any] | None:
    if u is None:
        return None
    return {
        "cycles_per_day": round(u.cycles_per_day, 4),
        "window_start": u.window_start,
        "window_end": u.window_end,
        "window_days": round(u.window_days, 3),
        "readings": u.readings,
        "anchor_flight_cycles": u.anchor_flight_cycles,
        "source": u.source,
    }


def _grid_probability(grid: tuple[float, ...], failed: float, cycles: float) -> float:
    """P(remaining <= ``cycles``) off a quantile grid of remaining cycles at
    levels 0, 0.01, ..., 1 (linear between grid points; ``failed`` for a
    negative horizon). [1]"""
    if cycles < 0:
        return failed
    q = np.asarray(grid, dtype=np.float64)
    levels = np.linspace(0.0, 1.0, q.size)
    below = int(np.sum(q <= cycles))
    if below == 0:
        return 0.0
    if below >= q.size:
        return 1.0
    lo, hi = below - 1, below
    span = q[hi] - q[lo]
    frac = (cycles - q[lo]) / span if span > 0 else 0.0
    return float(levels[lo] + frac * (levels[hi] - levels[lo]))


def _fleet_probabilities(
    state: ServiceState, scenario: str, fc: FleetForecast, before: date
) -> dict[str, float]:
    """P(failure before ``before``) per valve from the fleet Monte Carlo, for
    the valves whose own answer carries no quantile grid."""
    mc = fleet_forecast(state, scenario, monte_carlo=True)
    out: dict[str, float] = {}
    for g in mc.groups:
        horizon = np.full(len(g.index), np.nan)
        for j, i in enumerate(g.index):
            v = mc.valves[i]
            u = mc.utilisation.get(_aircraft_key(v))
            if u is not None:
                off = mc.counter_offset.get(v.valve_id, 0)
                horizon[j] = u.cycles_at(before) + off - mc.as_of[v.valve_id]
        with np.errstate(invalid="ignore"):
            p = g.dist.probability_within(np.nan_to_num(horizon, nan=-1.0))
        for j, i in enumerate(g.index):
            if not math.isnan(horizon[j]):
                out[mc.valves[i].valve_id] = float(p[j])
    return out


def _matcher(
    name: str, wanted: list[str] | None, known: set[str], fold: bool
) -> set[str] | None:
    """The set of values a repeated filter accepts (any of them; casefolded
    when ``fold``), or None for no filter; a value matching nothing known is a
    404 naming it."""
    if not wanted:
        return None

    def norm(x: str) -> str:
        return x.casefold() if fold else x

    have = {norm(k) for k in known}
    unknown = [w for w in wanted if norm(w) not in have]
    if unknown:
        from app.core.errors import NotFoundRecord, ValveTypeNotFound, field_error

        what = {"aircraft_registration": "aircraft", "valve_type": "valve type"}[name]
        names = ", ".join(repr(w) for w in unknown)
        kind = ValveTypeNotFound if name == "valve_type" else NotFoundRecord
        raise kind(
            f"{name}: no {what} {names} is known; known: "
            f"{', '.join(sorted(known)[:20]) or 'none'}"
            f"{' ...' if len(known) > 20 else ''}.",
            [field_error(["query", name], f"unknown {what} {w!r}") for w in unknown],
        )
    return {norm(w) for w in wanted}


def _known_filters(state: ServiceState) -> tuple[set[str], set[str]]:
    """Aircraft registrations and valve types a filter may name."""
    from app.models import Aircraft, ValveType

    with state.db.engine.connect() as conn:
        regs = set(conn.execute(select(Aircraft.__table__.c.registration)).scalars())
        regs |= {
            r
            for r in conn.execute(
                select(_VALVES.c.aircraft_registration).distinct()
            ).scalars()
            if r
        }
        types = set(
            conn.execute(select(ValveType.__table__.c.type_id)).scalars()
        ) | set(conn.execute(select(_VALVES.c.valve_type).distinct()).scalars())
    return regs, types


def _as_list(value: str | list[str] | tuple[str, ...] | None) -> list[str] | None:
    if value is None:
        return None
    if isinstance(value, str):
        return [value]
    return list(value) or None


BASIS_OF = {
    "remaining_flight_cycles": "deterministic",
    "remaining_flight_cycles_deterministic": "deterministic",
    "remaining_flight_cycles_p05": "p05",
    "remaining_flight_cycles_p50": "p50",
    "remaining_flight_cycles_p95": "p95",
}
"""The fixed basis of the due row's quantities; the planning fields
(``planning_remaining_flight_cycles``, ``predicted_failure_flight_cycles``,
``due_date``) are on the answer's ``basis``."""


def due_list(
    state: ServiceState,
    *,
    within_flight_cycles: int | None = None,
    before: date | None = None,
    within_days: int | None = None,
    today: date | None = None,
    aircraft_registration: str | list[str] | tuple[str, ...] | None = None,
    position: str | list[str] | tuple[str, ...] | None = None,
    valve_type: str | list[str] | tuple[str, ...] | None = None,
    include_off_wing: bool = False,
    basis: Basis = "p05",
    scenario: str = "hold",
    only_due: bool | None = None,
    sort: str = "planning_remaining_flight_cycles",
    order: Literal["asc", "desc"] = "asc",
) -> dict[str, Any]:
    """``GET /fleet/due`` as a dict (see the module docstring).

    Every row is the valve's own ``GET /valves/{id}/remaining-life`` answer
    (the same memoised answer: clearance, deterministic and p05/p50/p95
    remaining cycles), dated at its aircraft's utilisation. ``today``: the
    date a due date before which is overdue (default: the server's UTC date).
    ``within_days``: due before ``today`` + that many days (as ``before``).
    Filters: a list means any of its values; registrations match whatever
    their case; an unknown aircraft or valve type is a 404. ``include_off_wing``:
    also list the valves removed from their aircraft (band ``off-wing``).
    ``only_due``: list only overdue and due valves (default: when
    ``within_flight_cycles``, ``before`` or ``within_days`` is given).
    ``sort``: one of :data:`SORT_KEYS` (ties by the planning remaining cycles,
    then valve id; empty values last either way).
    """
    from datetime import UTC, timedelta

    if today is None:
        today = datetime.now(UTC).date()
    if within_days is not None:
        if before is not None:
            from app.core.errors import UnprocessableInput, field_error

            msg = "give before or within_days, not both"
            raise UnprocessableInput(
                f"within_days: {msg}", [field_error(["query", "within_days"], msg)]
            )
        before = today + timedelta(days=within_days)
    regs, types = _known_filters(state)
    want_reg = _matcher(
        "aircraft_registration", _as_list(aircraft_registration), regs, True
    )
    want_type = _matcher("valve_type", _as_list(valve_type), types, False)
    positions = _as_list(position)
    want_pos = None if positions is None else {p.casefold() for p in positions}
    fc = fleet_forecast(state, scenario)
    own = own_answers(state, scenario)
    if only_due is None:
        only_due = within_flight_cycles is not None or before is not None
    fleet_p: dict[str, float] | None = None
    rows: list[dict[str, Any]] = []
    expected = 0.0
    off_wing_count = 0
    not_evaluated: dict[str, dict[str, Any]] = {}
    for v in fc.valves:
        if want_reg is not None and (
            (v.aircraft_registration or "").casefold() not in want_reg
        ):
            continue
        if want_pos is not None and (v.position or "").casefold() not in want_pos:
            continue
        if want_type is not None and v.valve_type not in want_type:
            continue
        vid = v.valve_id
        if vid in own.failures:
            ne = not_evaluated.setdefault(
                v.valve_type,
                {"valve_type": v.valve_type, "valves": 0, "detail": own.failures[vid]},
            )
            ne["valves"] += 1
            continue
        entry = own.entries.get(vid)
        if entry is None:
            continue
        off_wing = vid in fc.off_wing
        if off_wing:
            off_wing_count += 1
            if not include_off_wing:
                continue
        answer, grid = entry
        failed = bool(answer["failed"])
        as_of = int(answer["as_of_flight_cycles"])
        q = {
            "p05": int(answer["remaining_flight_cycles_p05"]),
            "p50": int(answer["remaining_flight_cycles_p50"]),
            "p95": int(answer["remaining_flight_cycles_p95"]),
            "deterministic": int(answer["remaining_flight_cycles"]),
        }
        planning = q[basis]
        if failed:
            failure_at = int(answer["predicted_failure_flight_cycles"])
        else:
            failure_at = min(as_of + planning, _INT_CAP)
        u = fc.utilisation.get(_aircraft_key(v))
        off = fc.counter_offset.get(vid, 0)
        due_date = u.date_at(failure_at - off) if u is not None else None
        prob = None
        if before is not None and u is not None:
            if failed:
                prob = 1.0
            elif grid is not None:
                horizon = u.cycles_at(before) + off - as_of
                prob = _grid_probability(
                    grid, float(answer["basis"]["probability_failed"]), horizon
                )
            else:
                if fleet_p is None:
                    fleet_p = _fleet_probabilities(state, scenario, fc, before)
                prob = fleet_p.get(vid)
            if prob is not None:
                prob = float(f"{prob:.4g}")
                expected += prob
        if off_wing:
            band = "off-wing"
        elif failed or planning <= 0 or (due_date is not None and due_date < today):
            band = "overdue"
        elif (
            within_flight_cycles is not None and planning <= within_flight_cycles
        ) or (before is not None and due_date is not None and due_date < before):
            band = "due"
        else:
            band = "later"
        if only_due and band in ("later", "off-wing"):
            continue
        oil_only = "oil_only" in answer["basis"]
        rows.append(
            {
                "valve_id": vid,
                "valve_type": v.valve_type,
                "part_number": v.part_number,
                "serial_number": v.serial_number,
                "aircraft_registration": v.aircraft_registration,
                "position": v.position,
                "band": band,
                "off_wing": off_wing,
                "failed": failed,
                "as_of_flight_cycles": as_of,
                "clearance_um": float(answer["clearance_um"]),
                "clearance_basis": "p50" if oil_only else "deterministic",
                "threshold_clearance_um": float(answer["threshold_clearance_um"]),
                "remaining_flight_cycles": q["deterministic"],
                "remaining_flight_cycles_deterministic": q["deterministic"],
                "remaining_flight_cycles_p05": q["p05"],
                "remaining_flight_cycles_p50": q["p50"],
                "remaining_flight_cycles_p95": q["p95"],
                "planning_remaining_flight_cycles": planning,
                "planning_basis": basis,
                "predicted_failure_flight_cycles": failure_at,
                "due_date": due_date,
                "days_to_due": (
                    (due_date - today).days if due_date is not None else None
                ),
                "probability_failure_before": prob,
                "measurements": int(answer["basis"].get("measurements", 0)),
                "cycles_per_day": (
                    round(u.cycles_per_day, 4) if u is not None else None
                ),
                "utilisation": _util_public(u),
            }
        )
    rows.sort(
        key=lambda r: (
            _BAND_ORDER[r["band"]] == _BAND_ORDER["off-wing"],
            r["planning_remaining_flight_cycles"],
            r["valve_id"],
        )
    )
    if sort != "planning_remaining_flight_cycles" or order != "asc":
        rows = sort_rows(rows, sort, order)
    fc_without = sum(1 for v in fc.valves if v.valve_id in own.without_samples)
    return {
        "basis": basis,
        "bases": {**BASIS_OF, **dict.fromkeys(PLANNED, basis)},
        "scenario": scenario,
        "today": today,
        "within_flight_cycles": within_flight_cycles,
        "before": before,
        "within_days": within_days,
        "count": len(rows),
        "data": rows,
        "work_packages": _work_packages(rows),
        "expected_failures_before": (float(f"{expected:.4g}") if before else None),
        "valves_without_samples": fc_without,
        "valves_off_wing": off_wing_count,
        "types_not_evaluated": [*fc.not_evaluated, *not_evaluated.values()],
    }


PLANNED = (
    "planning_remaining_flight_cycles",
    "predicted_failure_flight_cycles",
    "due_date",
)
"""The row fields on the answer's planning ``basis``."""


SORT_KEYS: tuple[str, ...] = typing.get_args(DueSort)
"""Row fields the due list can be sorted by."""
_BAND_ORDER = {"overdue": 0, "due": 1, "later": 2, "off-wing": 3}


def sort_rows(
    rows: list[dict[str, Any]], key: str, order: Literal["asc", "desc"]
) -> list[dict[str, Any]]:
    """Rows sorted by ``key`` (stable: ties keep the planning order); rows without
    a value come last in both orders."""
    present = [r for r in rows if r[key] is not None]
    missing = [r for r in rows if r[key] is None]

    def value(r: dict[str, Any]) -> Any:
        v = r[key]
        return _BAND_ORDER[v] if key == "band" else v

    present.sort(key=value, reverse=order == "desc")
    return present + missing


def _work_packages(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    packages: dict[str, dict[str, Any]] = {}
    for r in rows:
        reg = r["aircraft_registration"]
        key = reg if reg else f"valve {r['valve_id']}"
        p = packages.setdefault(
            key,
            {
                "aircraft_registration": reg,
                "count": 0,
                "valves": [],
                "overdue": 0,
                "earliest_due_date": None,
                "fewest_remaining_flight_cycles": None,
                "cycles_per_day": r["cycles_per_day"],
                "utilisation": r["utilisation"],
            },
        )
        p["count"] += 1
        p["valves"].append(
            {
                "valve_id": r["valve_id"],
                "position": r["position"],
                "band": r["band"],
                "due_date": r["due_date"],
                "planning_remaining_flight_cycles": r[
                    "planning_remaining_flight_cycles"
                ],
            }
        )
        p["overdue"] += r["band"] == "overdue"
        d = r["due_date"]
        if d is not None and (
            p["earliest_due_date"] is None or d < p["earliest_due_date"]
        ):
            p["earliest_due_date"] = d
        left = r["planning_remaining_flight_cycles"]
        if (
            p["fewest_remaining_flight_cycles"] is None
            or left < (p["fewest_remaining_flight_cycles"])
        ):
            p["fewest_remaining_flight_cycles"] = left
    return sorted(
        packages.values(),
        key=lambda p: (
            p["fewest_remaining_flight_cycles"],
            str(p["aircraft_registration"]),
        ),
    )


def due_body(state: ServiceState, fmt: Literal["json", "csv"], **params: Any) -> bytes:
    """The due list as JSON or CSV bytes, memoised per fleet state and query.

    ``params``: those of :func:`due_list`. The JSON is the answer as built
    (``app.schemas.due.DuePublic`` documents it; the tests check every answer
    against it): validating 10,000 rows would double the cold time.
    """
    if params.get("today") is None:  # the memo key carries the date
        from datetime import UTC

        params["today"] = datetime.now(UTC).date()
    key = ("fleet-due", *fleet_key(state), fmt, tuple(sorted(params.items())))
    hit: bytes | None = state.answers.get(key)
    if hit is not None:
        return hit
    answer = due_list(state, **params)
    if fmt == "csv":
        body = due_csv(answer).encode()
    else:
        body = pydantic_core.to_json(answer)
    if not answer["types_not_evaluated"]:  # else a type may be ready next time
        state.answers.put(key, body)
    return body


# ----------------------------------------------------------------------- CSV
CSV_COLUMNS = (
    "valve_id",
    "part_number",
    "serial_number",
    "aircraft_registration",
    "position",
    "valve_type",
    "band",
    "off_wing",
    "failed",
    "as_of_flight_cycles",
    "due_date_{basis}",
    "days_to_due_{basis}",
    "planning_remaining_flight_cycles_{basis}",
    "predicted_failure_flight_cycles_{basis}",
    "remaining_flight_cycles_deterministic",
    "remaining_flight_cycles_p05",
    "remaining_flight_cycles_p50",
    "remaining_flight_cycles_p95",
    "probability_failure_before",
    "measurements",
    "cycles_per_day",
    "utilisation_window_start",
    "utilisation_window_end",
    "utilisation_source",
    "clearance_um",
    "clearance_basis",
    "threshold_clearance_um",
)
"""The CSV's columns; ``{basis}`` is the answer's planning basis (the header
names it, e.g. ``due_date_p05``)."""
CSV_DIGITS = {"clearance_um": 3, "threshold_clearance_um": 3, "cycles_per_day": 4}
"""Decimals of the CSV's non-integer numbers: µm to the nanometre, the
utilisation as the JSON gives it (cycles are whole, probabilities 4 significant
digits already)."""


def safe_cell(value: Any) -> Any:
    """A CSV cell a spreadsheet will not run as a formula.

    Text that would start a formula gets an apostrophe before it
    (:func:`app.core.csv_guard.guard_text`: also after leading spaces and
    after ``;``, OWASP's advice for CSV injection); numbers stay
    numbers, booleans are ``true``/``false``, None is an empty cell.
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return value
    if isinstance(value, datetime):
        return value.isoformat().replace("+00:00", "Z")
    if isinstance(value, date):
        return value.isoformat()
    return guard_text(str(value))


def due_csv(answer: dict[str, Any]) -> str:
    """The due list's rows as CSV (one valve a row, ``CSV_COLUMNS``; the
    planning columns' headers name the basis)."""
    basis = answer["basis"]
    header = [c.format(basis=basis) for c in CSV_COLUMNS]
    fields = [c.replace("_{basis}", "") for c in CSV_COLUMNS]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\r\n")
    writer.writerow(header)
    for r in answer["data"]:
        u = r["utilisation"] or {}
        flat = {
            **r,
            "utilisation_window_start": u.get("window_start"),
            "utilisation_window_end": u.get("window_end"),
            "utilisation_source": u.get("source"),
        }
        for name, digits in CSV_DIGITS.items():
            if flat[name] is not None:
                flat[name] = round(float(flat[name]), digits)
        writer.writerow([safe_cell(flat[c]) for c in fields])
    return out.getvalue()


# ------------------------------------------------------------- the fleet page
PAGE_COLUMNS = (
    ("band", "Band", False),
    ("due_date", "Due date ({basis})", False),
    ("valve_id", "Valve", False),
    ("aircraft_registration", "Aircraft / position", False),
    ("remaining_flight_cycles_p05", "p05 [flight cycles]", True),
    ("remaining_flight_cycles_p50", "p50 [flight cycles]", True),
)
"""The fleet page's columns: (row field, heading, numeric); the rest of a row is
in its details."""
DETAIL_FIELDS = (
    ("valve_type", "Type", None),
    ("part_number", "Part number", None),
    ("serial_number", "Serial number", None),
    ("position", "Position", None),
    ("as_of_flight_cycles", "As of [flight cycles]", 0),
    ("clearance_um", "Clearance ({clearance_basis}) [µm]", 3),
    ("threshold_clearance_um", "Threshold [µm]", 3),
    (
        "remaining_flight_cycles",
        "Remaining (deterministic) [flight cycles]",
        0,
    ),
    ("remaining_flight_cycles_p95", "p95 [flight cycles]", 0),
    ("planning_remaining_flight_cycles", "Remaining ({basis}) [flight cycles]", 0),
    ("predicted_failure_flight_cycles", "Failure at ({basis}) [flight cycles]", 0),
    ("days_to_due", "Days to due ({basis}) [days]", 0),
    ("probability_failure_before", "P(failure before {before}) [1]", 4),
    ("cycles_per_day", "Utilisation [flight cycles/day]", 1),
    ("measurements", "Measurements", 0),
)
"""A row's details on the fleet page: (row field, label, decimals or None for
text); labels name the basis of each quantity."""


def _page_error(name: str, value: str, allowed: str) -> AppError:
    from app.core.errors import UnprocessableInput, field_error

    msg = f"{value!r} is not allowed: {allowed}"
    return UnprocessableInput(f"{name}: {msg}", [field_error(["query", name], msg)])


def _page_date(name: str, value: str) -> date | None:
    text = value.strip()
    if not text:
        return None
    try:
        if len(text) != 10:
            raise ValueError(text)
        return date.fromisoformat(text)
    except ValueError:
        raise _page_error(name, text, "a date YYYY-MM-DD") from None


def _page_count(name: str, value: str, unit: str) -> int | None:
    text = value.strip()
    if not text:
        return None
    if not (text.isdigit() and int(text) <= _INT_CAP):
        raise _page_error(name, text, f"a whole number of {unit} >= 0")
    return int(text)


def fleet_page(
    state: ServiceState,
    *,
    scenario: str = "hold",
    basis: str = "p05",
    within_flight_cycles: str = "",
    before: str = "",
    within_days: str = "",
    today: str = "",
    aircraft_registration: str = "",
    position: str = "",
    valve_type: str = "",
    include_off_wing: str = "",
    sort: str = "planning_remaining_flight_cycles",
    order: str = "asc",
) -> dict[str, Any]:
    """What ``/ui/fleet`` shows: the due list with every valve (bands overdue,
    due, later; off-wing on request), its filters, sort links and the export of
    exactly the rows shown. Text inputs as a form sends them (empty: not set); a
    bad value is a 422 naming it."""
    if scenario not in ("hold", "schedule"):
        raise _page_error("scenario", scenario, "hold or schedule")
    if basis not in ("p05", "p50", "deterministic"):
        raise _page_error("basis", basis, "p05, p50 or deterministic")
    if sort not in SORT_KEYS:
        raise _page_error("sort", sort, "a column of the table")
    if order not in ("asc", "desc"):
        raise _page_error("order", order, "asc or desc")
    if include_off_wing not in ("", "true", "false"):
        raise _page_error("include_off_wing", include_off_wing, "true or false")
    days = _page_count("within_days", within_days, "days")
    if days is not None and days > 36_500:
        raise _page_error("within_days", within_days, "at most 36500 days")
    query: dict[str, Any] = {
        "scenario": scenario,
        "basis": basis,
        "within_flight_cycles": _page_count(
            "within_flight_cycles", within_flight_cycles, "flight cycles"
        ),
        "before": _page_date("before", before),
        "within_days": days,
        "today": _page_date("today", today),
        "aircraft_registration": aircraft_registration or None,
        "position": position or None,
        "valve_type": valve_type or None,
        "include_off_wing": include_off_wing == "true",
    }
    answer = due_list(
        state,
        **query,
        only_due=False,
        sort=sort,
        order=order,  # type: ignore[arg-type]
    )
    fc = fleet_forecast(state, scenario)
    own = own_answers(state, scenario)
    with_samples = [v for v in fc.valves if v.valve_id in own.entries]
    options = {
        "aircraft_registration": sorted(
            {v.aircraft_registration for v in with_samples if v.aircraft_registration}
        ),
        "position": sorted({v.position for v in with_samples if v.position}),
        "valve_type": sorted({v.valve_type for v in with_samples}),
    }
    shown = {
        k: (v.isoformat() if isinstance(v, date) else "true" if v is True else v)
        for k, v in query.items()
        if v is not None and v is not False
    }
    sort_links = {}
    for field, _, _ in PAGE_COLUMNS:
        flip = "desc" if (field == sort and order == "asc") else "asc"
        sort_links[field] = {**shown, "sort": field, "order": flip}
    export = {**shown, "sort": sort, "order": order, "include_later": "true"}
    if "today" not in export:
        export["today"] = answer["today"].isoformat()
    bands = {b: sum(1 for r in answer["data"] if r["band"] == b) for b in _BAND_ORDER}
    heads = {"basis": basis, "before": answer["before"] or "the date asked"}
    return {
        "rows": answer["data"],
        "packages": answer["work_packages"],
        "columns": [(f, h.format(**heads), n) for f, h, n in PAGE_COLUMNS],
        "details": DETAIL_FIELDS,
        "heads": heads,
        "bands": bands,
        "today": answer["today"],
        "before": answer["before"],
        "without": answer["valves_without_samples"],
        "off_wing": answer["valves_off_wing"],
        "not_evaluated": answer["types_not_evaluated"],
        "query": query,
        "sort": sort,
        "order": order,
        "sort_links": sort_links,
        "export_query": {**export, "format": "csv"},
        "export_json_query": export,
        "options": options,
    }
