"""The fleet forecast behind the due list: each valve on wing's remaining-life
spread under its aircraft's utilisation (the fleet Monte Carlo, or a measured
valve's own posterior answer), memoised per fleet state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import false, func, select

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
from engine import fleet as engine_fleet
from engine.forecast import Forecast
from engine.units import MICROMETRE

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
