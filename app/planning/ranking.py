"""The fleet ranking: every valve on wing ordered by its remaining life, with
the spread the due list gives it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import (
    AppError,
    NoSamples,
)
from app.models import OilSample, Valve
from app.planning import forecast
from app.prognosis import inputs as inputs_service
from app.prognosis import life as life_service
from app.prognosis import wear
from app.prognosis.engine_errors import api_fields
from app.records import valve_history
from app.records.state import ServiceState
from engine import fleet as engine_fleet
from engine.forecast import Forecast
from engine.units import MICROMETRE


# -------------------------------------------------------------------- the fleet
def fleet(
    state: ServiceState,
    session: Session,
    *,
    scenario: str = "hold",
    below_flight_cycles: int | None = None,
    limit: int = 100,
    aircraft_registration: str | None = None,
    position: str | None = None,
    valve_type: str | None = None,
) -> dict[str, Any]:
    """Valves ranked by remaining flight cycles (vectorised per valve type).

    ``aircraft_registration``, ``position``, ``valve_type``: exact-match filters
    (the valves without samples are counted within the filter too).
    """
    query = select(Valve).order_by(Valve.valve_id)
    if aircraft_registration is not None:
        query = query.where(Valve.aircraft_registration == aircraft_registration)
    if position is not None:
        query = query.where(Valve.position == position)
    if valve_type is not None:
        query = query.where(Valve.valve_type == valve_type)
    valves = session.scalars(query).all()
    rows = session.execute(
        select(OilSample.valve_id, OilSample.flight_cycles, OilSample.level)
        .where(OilSample.voided_at.is_(None))
        .order_by(OilSample.valve_id, OilSample.flight_cycles)
    ).all()
    by_valve: dict[str, tuple[list[float], list[float]]] = {}
    for r in rows:
        c, lv = by_valve.setdefault(r.valve_id, ([], []))
        c.append(float(r.flight_cycles))
        lv.append(float(r.level))
    groups: dict[str, list[Valve]] = {}
    without = 0
    # Valves whose path has more than their own samples (their systems' samples,
    # fluid events, overhauls) take the per-valve path.
    special = valve_history.with_records(session)
    singles: list[Valve] = []
    for v in valves:
        if v.valve_id in special:
            singles.append(v)
        elif v.valve_id in by_valve:
            groups.setdefault(v.valve_type, []).append(v)
        else:
            without += 1
    inputs = []
    not_evaluated: list[dict[str, Any]] = []
    pops = {
        r.type_id: r for r in session.execute(select(inputs_service._POPULATIONS)).all()
    }
    for type_id, members in groups.items():
        try:
            vt = state.types.resolve(session, type_id)
            th = wear.threshold_m(state, type_id, vt)
            ks = [
                wear.depth_per_cycle(state, type_id, vt, v.initial_clearance_um)
                for v in members
            ]
            pop = pops.get(type_id)
            if pop is not None and inputs_service.fleet_factor_of(pop) is not None:
                ks = [k * float(pop.median) for k in ks]  # the fleet prior
        except AppError as exc:
            # One unusable type must not hide the rest of the fleet.
            not_evaluated.append(
                {"valve_type": type_id, "valves": len(members), "detail": exc.detail}
            )
            continue
        inputs.append((type_id, vt, th, ks, members))
    # the singles' answers: memoised, or from their records read at once (one
    # read per table, not one per valve)
    tail = (scenario, None, False, False)  # the ranking's: oil only
    single_rows = inputs_service.read_valves(
        session.connection(), [v.valve_id for v in singles]
    )
    known = {
        r.valve_id: state.answers.get(life_service._life_key(r, tail))
        for r in single_rows
    }
    single_records = valve_history.load_many(
        session.connection(), [r for r in single_rows if known[r.valve_id] is None]
    )
    session.close()
    entries: list[dict[str, Any]] = []
    for type_id, vt, th, ks, members in inputs:
        cycles: list[float] = []
        levels: list[float] = []
        offsets = [0]
        as_of = []
        for v in members:
            c, lv = by_valve[v.valve_id]
            cycles.extend(c)
            levels.extend(lv)
            offsets.append(len(cycles))
            as_of.append(float(max(v.flight_cycles, int(c[-1]))))
        with api_fields({}):
            res = engine_fleet.fleet_remaining_life(
                vt,
                np.asarray(cycles),
                np.asarray(levels),
                np.asarray(offsets),
                install_cycles=np.asarray(
                    [float(v.flight_cycles_at_install) for v in members]
                ),
                initial_clearance=np.asarray(
                    [v.initial_clearance_um * MICROMETRE for v in members]
                ),
                as_of_cycles=np.asarray(as_of),
                forecast=Forecast(scenario=scenario),  # type: ignore[arg-type]
                threshold=th,
                depth_per_cycle=np.asarray(ks),
                valve_ids=[v.valve_id for v in members],
            )
        for i, v in enumerate(members):
            failed = bool(res.failed[i])
            remaining = (
                0
                if failed
                else wear._cycles(float(res.remaining_flight_cycles_exact[i]))
            )
            entries.append(
                {
                    "valve_id": v.valve_id,
                    "valve_type": type_id,
                    "aircraft_registration": v.aircraft_registration,
                    "position": v.position,
                    "as_of_flight_cycles": int(as_of[i]),
                    "clearance_um": float(res.clearance[i] / MICROMETRE),
                    "threshold_clearance_um": th / MICROMETRE,
                    "remaining_flight_cycles": remaining,
                    "predicted_failure_flight_cycles": wear._cycles(
                        float(res.failure_flight_cycles[i])
                        if failed
                        else as_of[i] + remaining
                    ),
                    "failed": failed,
                }
            )
    for v in single_rows:
        try:
            # the ranking reads the deterministic fields only (oil only)
            one = (
                known[v.valve_id]
                or life_service.remaining_life_entry(
                    state,
                    None,
                    v.valve_id,
                    scenario=scenario,
                    use_measurements=False,
                    records=single_records[v.valve_id],
                    readings=[],
                )
            )[0]
        except NoSamples:
            without += 1
            continue
        except AppError as exc:
            not_evaluated.append(
                {"valve_type": v.valve_type, "valves": 1, "detail": exc.detail}
            )
            continue
        entries.append(
            {
                "valve_id": v.valve_id,
                "valve_type": v.valve_type,
                "aircraft_registration": v.aircraft_registration,
                "position": v.position,
                **{
                    k: one[k]
                    for k in (
                        "as_of_flight_cycles",
                        "clearance_um",
                        "threshold_clearance_um",
                        "remaining_flight_cycles",
                        "predicted_failure_flight_cycles",
                        "failed",
                    )
                },
            }
        )
    # p05/p50/p95 as the due list gives them: the fleet Monte Carlo, or a
    # measured valve's own posterior answer (memoised per fleet state)
    spread = forecast.ranking_quantiles(state, scenario)
    for e in entries:
        q = spread.get(e["valve_id"])
        if q is not None and q["headline"] is not None:
            e.update(q["headline"])  # a measured valve's own deterministic fields
        e["measurements"] = 0 if q is None else q["measurements"]
        for name in ("p05", "p50", "p95"):
            e[f"remaining_flight_cycles_{name}"] = None if q is None else q[name]
    entries.sort(key=lambda e: (e["remaining_flight_cycles"], e["valve_id"]))
    if below_flight_cycles is not None:
        entries = [
            e for e in entries if e["remaining_flight_cycles"] < below_flight_cycles
        ]
    data = entries[:limit]
    return {
        "data": data,
        "count": len(data),
        "valves_without_samples": without,
        "types_not_evaluated": not_evaluated,
        "scenario": scenario,
    }
