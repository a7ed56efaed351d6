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

The fleet's forecast (:mod:`app.planning.forecast`) is computed once per fleet
state and scenario: the key is the number of valves and the sum of their
revisions (every change to a valve or its samples raises its revision), read in
one aggregate query; filters, basis and dates are applied to the memoised
forecast. Its JSON and CSV bodies and the fleet page are
:mod:`app.pages.due_pages`.
"""

from __future__ import annotations

import math
import typing
from datetime import date, datetime
from typing import Any, Literal

import numpy as np
from sqlalchemy import select

from app.core.errors import (
    NotFoundRecord,
    UnprocessableInput,
    ValveTypeNotFound,
    field_error,
)
from app.models import Aircraft, ValveType
from app.planning import forecast
from app.records.state import ServiceState
from app.records.utilisation import Utilisation
from app.schemas.due import DueSort

Basis = Literal["p05", "p50", "deterministic"]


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
    state: ServiceState, scenario: str, fc: forecast.FleetForecast, before: date
) -> dict[str, float]:
    """P(failure before ``before``) per valve from the fleet Monte Carlo, for
    the valves whose own answer carries no quantile grid."""
    mc = forecast.fleet_forecast(state, scenario, monte_carlo=True)
    out: dict[str, float] = {}
    for g in mc.groups:
        horizon = np.full(len(g.index), np.nan)
        for j, i in enumerate(g.index):
            v = mc.valves[i]
            u = mc.utilisation.get(forecast._aircraft_key(v))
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
    with state.db.engine.connect() as conn:
        regs = set(conn.execute(select(Aircraft.__table__.c.registration)).scalars())
        regs |= {
            r
            for r in conn.execute(
                select(forecast._VALVES.c.aircraft_registration).distinct()
            ).scalars()
            if r
        }
        types = set(
            conn.execute(select(ValveType.__table__.c.type_id)).scalars()
        ) | set(
            conn.execute(select(forecast._VALVES.c.valve_type).distinct()).scalars()
        )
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
    fc = forecast.fleet_forecast(state, scenario)
    own = forecast.own_answers(state, scenario)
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
            failure_at = min(as_of + planning, forecast._INT_CAP)
        u = fc.utilisation.get(forecast._aircraft_key(v))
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
