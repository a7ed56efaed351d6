"""A valve's answers as the API gives them: its clearance now and along its
ledger, and its remaining life and clearance as JSON bytes (memoised).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.core.errors import (
    ValveNotFound,
)
from app.prognosis import duty_wear, inputs
from app.prognosis import evidence as evidence_service
from app.prognosis import life as life_service
from app.prognosis.engine_errors import api_fields
from app.records import valve_history
from app.records.state import ServiceState
from app.schemas.life import ClearancePublic, RemainingLifePublic
from engine import history
from engine.parameters import ValveType
from engine.units import MICROMETRE

MEASUREMENT_KEYS = {
    "inconsistent_with_history": True,
    "inconsistent_measurements": True,
    "basis": {
        "measurements",
        "erosion_factor",
        "prior",
        "effective_sample_size",
        "probability_failed",
        "measurements_out_of_model_range",
        "posterior_out_of_model_range",
        "oil_only",
    },
}
"""Fields an answer has only when measurements weigh it (left out otherwise, so
the answer of a valve without measurements is the same as before)."""


def _dump(model: Any, answer: dict[str, Any]) -> bytes:
    exclude: Any = None
    if "inconsistent_with_history" not in answer:
        exclude = dict(MEASUREMENT_KEYS)
        if model is ClearancePublic:
            exclude["basis"] = True
        elif answer.get("basis", {}).get("prior") == "fleet":
            # no measurement, but the type's fleet prior is on: say so
            exclude["basis"] = MEASUREMENT_KEYS["basis"] - {"prior"}  # type: ignore[operator]
    data: bytes = model.model_validate(answer).model_dump_json(exclude=exclude).encode()
    return data


def remaining_life_json(
    state: ServiceState,
    valve_id: str,
    *,
    scenario: str = "hold",
    at_flight_cycles: int | None = None,
    as_known: bool = False,
    use_measurements: bool = True,
    condition_on_survival: bool = True,
) -> bytes:
    """The remaining-life answer as JSON bytes, memoised per valve revision.

    The hot read path: one primary-key read of the valve, then the stored bytes
    (validated by the response schema when first computed).
    """
    revision = state.answer_revision(valve_id=valve_id)
    if revision is None:
        raise ValveNotFound(
            f"Valve {valve_id!r} does not exist; register it with POST /valves."
        )
    key = (
        "remaining-life-json",
        valve_id,
        revision,
        scenario,
        at_flight_cycles,
        as_known,
        use_measurements,
        condition_on_survival,
    )
    hit: bytes | None = state.answers.get(key)
    if hit is not None:
        return hit
    answer = life_service.remaining_life(
        state,
        None,
        valve_id,
        scenario=scenario,
        at_flight_cycles=at_flight_cycles,
        as_known=as_known,
        use_measurements=use_measurements,
        condition_on_survival=condition_on_survival,
    )
    data = _dump(RemainingLifePublic, answer)
    state.answers.put(key, data)
    return data


def clearance(
    state: ServiceState,
    session: Session | None,
    valve_id: str,
    *,
    at_flight_cycles: int | None = None,
    as_known: bool = False,
    use_measurements: bool = True,
    records: valve_history.ValveRecords | None = None,
    ledger_arrays: bool = False,
    condition_on_survival: bool = True,
) -> dict[str, Any]:
    """``GET /valves/{valve_id}/clearance`` (``session``, ``as_known`` and
    ``use_measurements`` as for remaining life).

    The clearance picture passes ``records`` (the valve's records, which it has
    read already, so they are read once) and ``ledger_arrays``: the ledger as
    one array per field in the same units instead of a row per entry (no Python
    object per sample); such an answer is neither memoised nor read from the
    memo."""
    with inputs._connection(state, session) as conn:
        valve = inputs.read_valve(conn, valve_id) if records is None else records.valve
        key = (
            "clearance",
            valve_id,
            *inputs._revisions(valve),
            at_flight_cycles,
            as_known,
            use_measurements,
            condition_on_survival,
        )
        hit = None if ledger_arrays else state.answers.get(key)
        if hit is not None:
            return hit
        if records is None:
            records = inputs._load_records(conn, valve)
        # the clearance's posterior is the one of the remaining life at "hold"
        evidence = evidence_service._evidence(
            state,
            conn,
            valve,
            at_flight_cycles,
            as_known,
            "hold",
            use_measurements,
            condition=condition_on_survival,
        )
    (h, h_own, vt, th, k, k_type, as_of, wear, shift, fleet_prior, factor) = (
        duty_wear.valve_inputs(state, records, valve, at_flight_cycles, as_known)
    )
    with api_fields(inputs.LIFE_FIELDS, ("query",)):
        est = history.clearance_history(
            vt,
            np.asarray(h.cycles, dtype=np.float64),
            np.asarray(h.levels, dtype=np.float64),
            install_cycles=float(h.install_cycles),
            initial_clearance=h.initial_clearance_um * MICROMETRE,
            as_of_cycles=float(as_of),
            depth_per_cycle=k,
            sample_ids=h.ids,
            level_steps=h.level_steps or None,
        )
    surv = life_service.survival_of(state, records, h, as_of, condition_on_survival)
    post = evidence_service._posterior(
        state,
        vt,
        h,
        records,
        evidence,
        as_of,
        th,
        k_type,
        valve,
        threshold_shift=shift,
        survived_to=surv.survived_to,
    )
    # the oil-only Monte Carlo only when no posterior replaces its quantiles
    spread: Any = None if post is None else post.posterior
    health = math.nan
    if post is None:
        spread = life_service._distribution(
            state,
            vt,
            h,
            as_of,
            "hold",
            th,
            k,
            None if fleet_prior is None else fleet_prior[1],
            shift,
            surv.survived_to,
        )
        health = evidence_service._health(
            spread.deterministic.health, est.clearance, h_own, h, th
        )
    ledger = est.ledger
    columns = {
        "from_flight_cycles": np.asarray(ledger.from_flight_cycles, dtype=np.float64),
        "to_flight_cycles": np.asarray(ledger.to_flight_cycles, dtype=np.float64),
        "level_start": np.asarray(ledger.level_start, dtype=np.float64),
        "level_end": np.asarray(ledger.level_end, dtype=np.float64),
        "erosion_um": np.asarray(ledger.erosion, dtype=np.float64) / MICROMETRE,
    }
    if wear is not None and wear.row_scale is not None:
        columns["erosion_um"] = columns["erosion_um"] * wear.row_scale
    answer = {
        "valve_id": valve_id,
        "as_of_flight_cycles": as_of,
        "initial_clearance_um": h_own.initial_clearance_um,
        "erosion_um": est.clearance / MICROMETRE - h_own.initial_clearance_um
        if h is not h_own
        else est.erosion / MICROMETRE,
        "clearance_um": est.clearance / MICROMETRE,
        "clearance_by_nozzle_um": duty_wear._gaps_on_duty(
            state, vt, h_own, wear, factor, est.clearance / MICROMETRE
        ),
        "clearance_p05_um": spread.clearance_p05 / MICROMETRE,
        "clearance_p50_um": spread.clearance_p50 / MICROMETRE,
        "clearance_p95_um": spread.clearance_p95 / MICROMETRE,
        "threshold_clearance_um": th / MICROMETRE,
        "health": health,
        "samples": int(est.history.cycles.size),
        "ledger": columns if ledger_arrays else _ledger_rows(columns),
    }
    if post is not None:
        p = post.posterior
        oil_only = {
            "clearance_um": answer["clearance_um"],
            "erosion_um": answer["erosion_um"],
        }
        # the headline follows the posterior median (the ledger is the oil
        # history's integration; its oil-only total is in basis.oil_only)
        clearance_um = p.clearance_p50 / MICROMETRE
        answer["erosion_um"] += clearance_um - answer["clearance_um"]
        answer["clearance_um"] = clearance_um
        answer["clearance_by_nozzle_um"] = duty_wear._gaps_on_duty(
            state, vt, h_own, wear, factor, clearance_um
        )
        answer["health"] = evidence_service._own_health(p.clearance_p50, h_own, th)
        answer["clearance_p05_um"] = p.clearance_p05 / MICROMETRE
        answer["clearance_p50_um"] = clearance_um
        answer["clearance_p95_um"] = p.clearance_p95 / MICROMETRE
        answer["basis"] = {**post.basis(), "oil_only": oil_only}
        answer.update(post.flags())
    if not ledger_arrays and len(answer["ledger"]) <= inputs.LEDGER_MEMO_MAX:
        state.answers.put(key, answer)
    return answer


def _ledger_rows(columns: dict[str, Any]) -> list[dict[str, float]]:
    """The ledger's columns as rows (the JSON answer's ``ledger``)."""
    # Python floats column by column (tolist), not a NumPy scalar per value: a
    # third of the time at 50,000 entries.
    return [
        {
            "from_flight_cycles": a,
            "to_flight_cycles": b,
            "level_start": c,
            "level_end": d,
            "erosion_um": e,
        }
        for a, b, c, d, e in zip(
            columns["from_flight_cycles"].tolist(),
            columns["to_flight_cycles"].tolist(),
            columns["level_start"].tolist(),
            columns["level_end"].tolist(),
            columns["erosion_um"].tolist(),
            strict=True,
        )
    ]


def valve_row(state: ServiceState, session: Session | None, valve_id: str) -> Any:
    """The valve row (404 if unknown), through ``session`` or a connection."""
    with inputs._connection(state, session) as conn:
        return inputs.read_valve(conn, valve_id)


def clearance_json(
    state: ServiceState,
    valve_id: str,
    *,
    at_flight_cycles: int | None = None,
    as_known: bool = False,
    use_measurements: bool = True,
    condition_on_survival: bool = True,
) -> bytes:
    """The clearance answer as JSON bytes, memoised per valve revision.

    One copy per revision however many clients ask (a 50,000-sample answer is
    about 6 MB): concurrent first requests share one computation, and the
    response is sent in slices of these bytes, so a client that does not read
    holds no copy of its own.
    """
    revision = state.answer_revision(valve_id=valve_id)
    if revision is None:
        raise ValveNotFound(
            f"Valve {valve_id!r} does not exist; register it with POST /valves."
        )
    key = (
        "clearance-json",
        valve_id,
        revision,
        at_flight_cycles,
        as_known,
        use_measurements,
        condition_on_survival,
    )
    hit: bytes | None = state.answers.get(key)
    if hit is not None:
        return hit

    def compute() -> bytes:
        answer = clearance(
            state,
            None,
            valve_id,
            at_flight_cycles=at_flight_cycles,
            as_known=as_known,
            use_measurements=use_measurements,
            condition_on_survival=condition_on_survival,
        )
        data = _dump(ClearancePublic, answer)
        state.answers.put(key, data)
        return data

    data: bytes = state.flights.run(key, compute)
    return data


def current_wear(
    state: ServiceState, session: Session | None, valve_id: str
) -> tuple[ValveType, float, float]:
    """A valve's type, the clearance its wear starts from (at install, or the
    clearance stated at its last overhaul) and its clearance now (that one
    without samples). [µm]"""
    vt, start, now, _ = _current(state, session, valve_id)
    return vt, start, now


def _current(
    state: ServiceState, session: Session | None, valve_id: str
) -> tuple[ValveType, float, float, list[float] | None]:
    """As :func:`current_wear`, with both gaps now (per-nozzle types). [µm]"""
    with inputs._connection(state, session) as conn:
        valve = inputs.read_valve(conn, valve_id)
        records = inputs._load_records(conn, valve)
    vt = state.types.resolve(session, valve.valve_type)
    h = inputs._view(state, records, None, False)
    start = float(h.initial_clearance_um)
    if not h.cycles:
        return vt, start, start, duty_wear._gaps_on_duty(state, vt, h, None, 1.0, start)
    # The valve's one answer: the clearance of its remaining life at its latest
    # count (the posterior median given its measurements when it has any, the
    # oil history's otherwise), so that the simulated and frequency responses,
    # the pictures and the remaining life read the same clearance.
    answer = life_service.remaining_life(state, session, valve_id)
    gaps = answer["clearance_by_nozzle_um"]
    return vt, start, float(answer["clearance_um"]), gaps


def current_state(
    state: ServiceState, session: Session | None, valve_id: str
) -> tuple[ValveType, float]:
    """A valve's type and its clearance now (the initial one without samples). [µm]"""
    vt, _, now_um = current_wear(state, session, valve_id)
    return vt, now_um


def current_gaps(
    state: ServiceState, session: Session | None, valve_id: str
) -> tuple[ValveType, float, list[float] | None]:
    """A valve's type, its (mean) clearance now and, for a per-nozzle type, both
    gaps now (None otherwise), on its wear path from install or from its last
    overhaul's stated clearance. [µm]"""
    vt, _, now_um, gaps = _current(state, session, valve_id)
    return vt, now_um, gaps


def current_clearance_um(
    state: ServiceState, session: Session | None, valve_id: str
) -> float:
    """The valve's clearance now (its initial one while it has no samples). [µm]"""
    return current_state(state, session, valve_id)[1]


def valve_type_of(
    state: ServiceState, session: Session | None, valve_id: str
) -> ValveType:
    """The engine parameter set of a valve's type."""
    with inputs._connection(state, session) as conn:
        valve = inputs.read_valve(conn, valve_id)
    return state.types.resolve(session, valve.valve_type)
