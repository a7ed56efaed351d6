"""The due list: what to replace, by when, on which aircraft (``GET /fleet/due``).

For every valve with samples: remaining flight cycles (deterministic and the
fleet Monte Carlo's p05/p50/p95, :func:`engine.fleet.fleet_life_distribution`, one
vectorised pass per valve type; a valve whose own answer is weighed by its
measurements takes that answer's p05/p50/p95 and its posterior's quantile grid,
so its row is its own ``GET /valves/{id}/remaining-life``), the count at
failure on the planning basis (p05 by default: plan on the cautious side), the
date it is reached at the aircraft's utilisation
(:mod:`app.services.utilisation`; until aircraft carry a counter history, from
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

from app.core.errors import AppError
from app.models import (
    CounterReading,
    Installation,
    Measurement,
    OilSample,
    ShopVisit,
    TypePopulation,
    Valve,
)
from app.schemas.due import DueSort
from app.services import aircraft_duty, life, measurements, population, valve_history
from app.services.engine_errors import api_fields
from app.services.life import depth_per_cycle, monte_carlo_settings, threshold_m
from app.services.state import ServiceState
from app.services.utilisation import Utilisation, utilisation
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
    own: dict[int, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Rows of valves whose own answer is weighed by measurements (position in
    ``index`` -> that answer): their quantiles are the answer's, and ``dist``
    holds their posterior's quantile grid and probability already failed."""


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


def _forecast(state: ServiceState, scenario: str) -> FleetForecast:
    with state.db.engine.connect() as conn:
        valves = conn.execute(
            select(
                _VALVES.c.valve_id,
                _VALVES.c.valve_type,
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
        # Valves whose path has more than their own samples (their systems'
        # samples, fluid events, overhauls): their history as the records give it.
        special = valve_history.with_records(conn)
        paths = valve_history.load_many(
            conn, [v for v in valves if v.valve_id in special]
        )
        # Valves with readings (measurements, shop visits' as-found clearances):
        # their rows are their own answers (the posterior), not the fleet's.
        measured = set(
            conn.execute(
                select(_MEASUREMENTS.c.valve_id)
                .where(_MEASUREMENTS.c.voided_at.is_(None))
                .union(
                    select(_VISITS.c.valve_id).where(
                        _VISITS.c.voided_at.is_(None),
                        _VISITS.c.clearance_found_um.is_not(None),
                    )
                )
            ).scalars()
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
    for type_id, index in groups.items():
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
            # answer, life.aircraft_wear); the members grouped by threshold
            shifts = [0.0] * len(members)
            for j, h in enumerate(views):
                wear = None
                if h is not None:
                    wear = life.aircraft_wear(state, vt, h, ks[j], th, histories[j][4])
                if wear is not None:
                    ks[j] = wear.depth_per_cycle
                    shifts[j] = wear.threshold_shift_m
                    x0_on = life.on_duty(h, wear, factor).initial_clearance_um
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
                    measured,
                    scenario,
                    as_of,
                )
            )
    return FleetForecast(
        valves, out, util, without, not_evaluated, as_of, counter_offset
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
    measured: set[str],
    scenario: str,
    as_of: dict[str, int],
) -> _TypeForecast:
    """The fleet Monte Carlo of valves of one type sharing a threshold (the
    type's, or a per-nozzle type's on an aircraft duty's wear path), with the
    measured ones' own posterior rows."""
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
    own = _own_answers(state, members, measured, scenario)
    if own:
        dist = _with_posteriors(dist, own)
    return _TypeForecast(
        type_id,
        index,
        dist,
        th / MICROMETRE,
        {j: answer for j, (answer, _) in own.items()},
    )


def _own_answers(
    state: ServiceState, members: list[Any], measured: set[str], scenario: str
) -> dict[int, tuple[dict[str, Any], tuple[float, ...]]]:
    """The measured members' own remaining-life answers weighed by their
    measurements (position in ``members`` -> the answer and its posterior's
    quantile grid), memoised with the valve's own ``GET`` answer. A valve whose
    answer is oil only (no reading in its stretch or range, or a scenario the
    assimilation does not take) keeps the fleet's row."""
    out: dict[int, tuple[dict[str, Any], tuple[float, ...]]] = {}
    chosen = {v.valve_id: j for j, v in enumerate(members) if v.valve_id in measured}
    if not chosen:
        return out
    # All of them read at once: their valve rows, then the records and
    # readings of those whose answer is not memoised, one read per table (not
    # one per valve).
    with state.db.engine.connect() as conn:
        rows = life.read_valves(conn, list(chosen))
        known = {r.valve_id: life.memoised_entry(state, r, scenario) for r in rows}
        todo = [r for r in rows if known[r.valve_id] is None]
        records = valve_history.load_many(conn, todo)
        readings = measurements.load_many(conn, [r.valve_id for r in todo])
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
            except AppError:
                continue  # its own answer fails: the fleet's row stands
        answer, grid = entry
        if grid is not None:
            out[chosen[vid]] = (answer, grid)
    return out


def _with_posteriors(
    dist: engine_fleet.FleetLifeDistribution,
    own: dict[int, tuple[dict[str, Any], tuple[float, ...]]],
) -> engine_fleet.FleetLifeDistribution:
    """``dist`` with the rows of ``own`` replaced by their posteriors' quantile
    grids (the same 0.01 levels) and probabilities already failed, so the
    probability of failure before a date is read off the posterior."""
    quantiles = dist.quantiles.copy()
    failed = dist.probability_failed.copy()
    for j, (answer, grid) in own.items():
        quantiles[j] = grid
        failed[j] = answer["basis"]["probability_failed"]
    return dataclasses.replace(dist, quantiles=quantiles, probability_failed=failed)


def fleet_forecast(state: ServiceState, scenario: str) -> FleetForecast:
    """The fleet's forecast, memoised per fleet state and scenario."""
    key = ("fleet-forecast", *fleet_key(state), scenario)
    hit: FleetForecast | None = state.answers.get(key)
    if hit is None:
        hit = _forecast(state, scenario)
        state.answers.put(key, hit)
    return hit


def _quantiles(
    g: _TypeForecast, j: int, p05: Any, p50: Any, p95: Any
) -> dict[str, int]:
    """Row ``j`` of a type's forecast: remaining cycles p05/p50/p95 (the
    fleet Monte Carlo's, or a measured valve's own posterior answer) and
    deterministic (0 once failed)."""
    det = g.dist.deterministic
    failed = bool(det.failed[j])
    own = g.own.get(j)
    if own is not None:  # its posterior: the valve's own answer
        q = {
            name: int(own[f"remaining_flight_cycles_{name}"])
            for name in ("p05", "p50", "p95")
        }
    else:
        q = {
            "p05": 0 if failed else _whole(p05[j]),
            "p50": 0 if failed else _whole(p50[j]),
            "p95": 0 if failed else _whole(p95[j]),
        }
    q["deterministic"] = 0 if failed else _whole(det.remaining_flight_cycles_exact[j])
    q["measurements"] = 0 if own is None else int(own["basis"]["measurements"])
    if own is not None:  # its headline too (docs/model.md, a measured valve's)
        q["deterministic"] = int(own["remaining_flight_cycles"])
    return q


HEADLINE = (
    "clearance_um",
    "remaining_flight_cycles",
    "predicted_failure_flight_cycles",
    "failed",
)
"""The deterministic fields a measured valve's row takes from its own answer."""


def own_headline(g: _TypeForecast, j: int) -> dict[str, Any] | None:
    """Row ``j``'s deterministic fields from its own answer when measurements
    weigh it (the posterior medians), else None (the fleet forecast's)."""
    own = g.own.get(j)
    return None if own is None else {k: own[k] for k in HEADLINE}


def ranking_quantiles(state: ServiceState, scenario: str) -> dict[str, dict[str, Any]]:
    """Per valve of the memoised fleet forecast: remaining cycles p05/p50/p95
    and the measurements weighing them (0: the fleet Monte Carlo), as the due
    list's rows give them (``GET /fleet/remaining-life`` adds them), and a
    measured valve's ``headline`` (:func:`own_headline`, None otherwise)."""
    fc = fleet_forecast(state, scenario)
    out: dict[str, dict[str, Any]] = {}
    for g in fc.groups:
        dist = g.dist
        p05, p50, p95 = dist.quantile(0.05), dist.quantile(0.5), dist.quantile(0.95)
        for j, i in enumerate(g.index):
            q: dict[str, Any] = dict(_quantiles(g, j, p05, p50, p95))
            q["headline"] = own_headline(g, j)
            out[fc.valves[i].valve_id] = q
    return out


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


def due_list(
    state: ServiceState,
    *,
    within_flight_cycles: int | None = None,
    before: date | None = None,
    aircraft_registration: str | None = None,
    position: str | None = None,
    valve_type: str | None = None,
    basis: Basis = "p05",
    scenario: str = "hold",
    only_due: bool | None = None,
    sort: str = "planning_remaining_flight_cycles",
    order: Literal["asc", "desc"] = "asc",
) -> dict[str, Any]:
    """``GET /fleet/due`` as a dict (see the module docstring).

    ``only_due``: list only overdue and due valves (default: when
    ``within_flight_cycles`` or ``before`` is given). ``sort``: one of
    :data:`SORT_KEYS` (ties by the planning remaining cycles, then valve id;
    empty values last either way).
    """
    fc = fleet_forecast(state, scenario)
    if only_due is None:
        only_due = within_flight_cycles is not None or before is not None
    rows: list[dict[str, Any]] = []
    expected = 0.0
    for g in fc.groups:
        dist = g.dist
        det = dist.deterministic
        p05, p50, p95 = dist.quantile(0.05), dist.quantile(0.5), dist.quantile(0.95)
        horizon = None
        if before is not None:
            horizon = np.full(len(g.index), np.nan)
            for j, i in enumerate(g.index):
                u = fc.utilisation.get(_aircraft_key(fc.valves[i]))
                if u is not None:
                    v = fc.valves[i]
                    off = fc.counter_offset.get(v.valve_id, 0)
                    horizon[j] = u.cycles_at(before) + off - fc.as_of[v.valve_id]
            with np.errstate(invalid="ignore"):
                p_before = dist.probability_within(np.nan_to_num(horizon, nan=-1.0))
            p_before = np.where(np.isnan(horizon), np.nan, p_before)
        for j, i in enumerate(g.index):
            v = fc.valves[i]
            if aircraft_registration is not None and (
                v.aircraft_registration != aircraft_registration
            ):
                continue
            if position is not None and v.position != position:
                continue
            if valve_type is not None and v.valve_type != valve_type:
                continue
            failed = bool(det.failed[j])
            clearance_um = float(det.clearance[j] / MICROMETRE)
            as_of = fc.as_of[v.valve_id]
            q = _quantiles(g, j, p05, p50, p95)
            det_left = q["deterministic"]
            planning = q[basis]
            if failed:
                failure_at = _whole(det.failure_flight_cycles[j])
            head = own_headline(g, j)
            if head is not None:  # a measured valve: its own answer's
                failed, clearance_um = head["failed"], head["clearance_um"]
                if failed:
                    failure_at = head["predicted_failure_flight_cycles"]
            if not failed:
                failure_at = min(as_of + planning, _INT_CAP)
            u = fc.utilisation.get(_aircraft_key(v))
            off = fc.counter_offset.get(v.valve_id, 0)
            due_date = u.date_at(failure_at - off) if u is not None else None
            prob = None
            if before is not None and not math.isnan(float(p_before[j])):
                prob = 1.0 if failed else round(float(p_before[j]), 4)
                expected += prob
            if failed or planning <= 0:
                band = "overdue"
            elif (
                within_flight_cycles is not None and planning <= within_flight_cycles
            ) or (before is not None and due_date is not None and due_date < before):
                band = "due"
            else:
                band = "later"
            if only_due and band == "later":
                continue
            rows.append(
                {
                    "valve_id": v.valve_id,
                    "valve_type": v.valve_type,
                    "aircraft_registration": v.aircraft_registration,
                    "position": v.position,
                    "band": band,
                    "failed": failed,
                    "as_of_flight_cycles": as_of,
                    "clearance_um": clearance_um,
                    "threshold_clearance_um": g.threshold_um,
                    "remaining_flight_cycles": det_left,
                    "remaining_flight_cycles_p05": q["p05"],
                    "remaining_flight_cycles_p50": q["p50"],
                    "remaining_flight_cycles_p95": q["p95"],
                    "planning_remaining_flight_cycles": planning,
                    "predicted_failure_flight_cycles": failure_at,
                    "due_date": due_date,
                    "probability_failure_before": prob,
                    "cycles_per_day": (
                        round(u.cycles_per_day, 4) if u is not None else None
                    ),
                    "utilisation": _util_public(u),
                }
            )
    rows.sort(key=lambda r: (r["planning_remaining_flight_cycles"], r["valve_id"]))
    if sort != "planning_remaining_flight_cycles" or order != "asc":
        rows = sort_rows(rows, sort, order)
    return {
        "basis": basis,
        "scenario": scenario,
        "within_flight_cycles": within_flight_cycles,
        "before": before,
        "count": len(rows),
        "data": rows,
        "work_packages": _work_packages(rows),
        "expected_failures_before": round(expected, 4) if before else None,
        "valves_without_samples": fc.without_samples,
        "types_not_evaluated": fc.not_evaluated,
    }


SORT_KEYS: tuple[str, ...] = typing.get_args(DueSort)
"""Row fields the due list can be sorted by."""
_BAND_ORDER = {"overdue": 0, "due": 1, "later": 2}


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
    key = ("fleet-due", *fleet_key(state), fmt, tuple(sorted(params.items())))
    hit: bytes | None = state.answers.get(key)
    if hit is not None:
        return hit
    answer = due_list(state, **params)
    if fmt == "csv":
        body = due_csv(answer).encode()
    else:
        body = pydantic_core.to_json(answer)
    state.answers.put(key, body)
    return body


# ----------------------------------------------------------------------- CSV
CSV_COLUMNS = (
    "valve_id",
    "aircraft_registration",
    "position",
    "valve_type",
    "band",
    "failed",
    "as_of_flight_cycles",
    "remaining_flight_cycles",
    "remaining_flight_cycles_p05",
    "remaining_flight_cycles_p50",
    "remaining_flight_cycles_p95",
    "planning_remaining_flight_cycles",
    "predicted_failure_flight_cycles",
    "due_date",
    "probability_failure_before",
    "cycles_per_day",
    "utilisation_window_start",
    "utilisation_window_end",
    "utilisation_source",
    "clearance_um",
    "threshold_clearance_um",
)
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def safe_cell(value: Any) -> Any:
    """A CSV cell a spreadsheet will not run as a formula.

    Text beginning with ``=``, ``+``, ``-``, ``@`` (or a tab or carriage return)
    gets a leading apostrophe (OWASP's advice for CSV injection); numbers stay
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
    text = str(value)
    if text.startswith(_FORMULA_START):
        return "'" + text
    return text


def due_csv(answer: dict[str, Any]) -> str:
    """The due list's rows as CSV (one valve a row, ``CSV_COLUMNS``)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\r\n")
    writer.writerow(CSV_COLUMNS)
    for r in answer["data"]:
        u = r["utilisation"] or {}
        flat = {
            **r,
            "utilisation_window_start": u.get("window_start"),
            "utilisation_window_end": u.get("window_end"),
            "utilisation_source": u.get("source"),
        }
        writer.writerow([safe_cell(flat[c]) for c in CSV_COLUMNS])
    return out.getvalue()


# ------------------------------------------------------------- the fleet page
PAGE_COLUMNS = (
    ("band", "Band", False),
    ("valve_id", "Valve", False),
    ("valve_type", "Type", False),
    ("aircraft_registration", "Aircraft", False),
    ("position", "Position", False),
    ("as_of_flight_cycles", "As of [flight cycles]", True),
    ("clearance_um", "Clearance [µm]", True),
    ("remaining_flight_cycles", "Remaining [flight cycles]", True),
    ("remaining_flight_cycles_p05", "p05 [flight cycles]", True),
    ("remaining_flight_cycles_p50", "p50 [flight cycles]", True),
    ("predicted_failure_flight_cycles", "Failure at [flight cycles]", True),
    ("due_date", "Due date", False),
    ("cycles_per_day", "Utilisation [cycles/day]", True),
)
"""The fleet page's columns: (row field, heading, numeric)."""


def _page_error(name: str, value: str, allowed: str) -> AppError:
    from app.core.errors import UnprocessableInput, field_error

    msg = f"{value!r} is not allowed: {allowed}"
    return UnprocessableInput(f"{name}: {msg}", [field_error(["query", name], msg)])


def fleet_page(
    state: ServiceState,
    *,
    scenario: str = "hold",
    basis: str = "p05",
    within_flight_cycles: str = "",
    aircraft_registration: str = "",
    position: str = "",
    valve_type: str = "",
    sort: str = "planning_remaining_flight_cycles",
    order: str = "asc",
) -> dict[str, Any]:
    """What ``/ui/fleet`` shows: the due list with every valve (bands overdue,
    due within N, later), its filters, sort links and the export of exactly the
    rows shown. Text inputs as a form sends them (empty: not set); a bad value is
    a 422 naming it."""
    if scenario not in ("hold", "schedule"):
        raise _page_error("scenario", scenario, "hold or schedule")
    if basis not in ("p05", "p50", "deterministic"):
        raise _page_error("basis", basis, "p05, p50 or deterministic")
    if sort not in SORT_KEYS:
        raise _page_error("sort", sort, "a column of the table")
    if order not in ("asc", "desc"):
        raise _page_error("order", order, "asc or desc")
    within = within_flight_cycles.strip()
    if within and not (within.isdigit() and int(within) <= _INT_CAP):
        raise _page_error(
            "within_flight_cycles", within, "a whole number of flight cycles >= 0"
        )
    query: dict[str, Any] = {
        "scenario": scenario,
        "basis": basis,
        "within_flight_cycles": int(within) if within else None,
        "aircraft_registration": aircraft_registration or None,
        "position": position or None,
        "valve_type": valve_type or None,
    }
    answer = due_list(
        state,
        **query,
        only_due=False,
        sort=sort,
        order=order,  # type: ignore[arg-type]
    )
    fc = fleet_forecast(state, scenario)
    with_samples = [fc.valves[i] for g in fc.groups for i in g.index]
    options = {
        "aircraft_registration": sorted(
            {v.aircraft_registration for v in with_samples if v.aircraft_registration}
        ),
        "position": sorted({v.position for v in with_samples if v.position}),
        "valve_type": sorted({v.valve_type for v in with_samples}),
    }
    shown = {k: v for k, v in query.items() if v is not None}
    sort_links = {}
    for field, _, _ in PAGE_COLUMNS:
        flip = "desc" if (field == sort and order == "asc") else "asc"
        sort_links[field] = {**shown, "sort": field, "order": flip}
    export = {**shown, "sort": sort, "order": order, "include_later": "true"}
    bands = {b: sum(1 for r in answer["data"] if r["band"] == b) for b in _BAND_ORDER}
    return {
        "rows": answer["data"],
        "packages": answer["work_packages"],
        "columns": PAGE_COLUMNS,
        "bands": bands,
        "without": answer["valves_without_samples"],
        "not_evaluated": answer["types_not_evaluated"],
        "query": query,
        "sort": sort,
        "order": order,
        "sort_links": sort_links,
        "export_query": {**export, "format": "csv"},
        "export_json_query": export,
        "options": options,
    }
