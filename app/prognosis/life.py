"""A valve's remaining life and its spread, the service-life calculator, the
erosion rate.

Per valve type, everything that depends only on the parameter set (the eq 24
threshold, the dynamic erosion rate per level, :mod:`app.prognosis.thresholds`)
comes from the type registry, which computes it once and persists it. Per
request, a valve's answer needs the valve row and its samples (one indexed range
read) and closed-form arithmetic;
answers are memoised per ``(valve_id, revision)``, and the revision grows with
every change to the valve or its samples, so a memoised answer is never stale,
whichever replica wrote the change. A valve's inputs are read by
:mod:`app.prognosis.inputs`, its wear geometry is :mod:`app.prognosis.wear`
(:mod:`app.prognosis.duty_wear` on an aircraft's own duty), a measured valve's
evidence :mod:`app.prognosis.evidence`; the answers as the API gives them are
:mod:`app.prognosis.answers`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.core.errors import (
    UnprocessableInput,
    field_error,
)
from app.prognosis import duty_wear, inputs, thresholds
from app.prognosis import evidence as evidence_service
from app.prognosis import wear as wear_service
from app.prognosis.engine_errors import api_fields
from app.records import aircraft_duty, measurement_rows, valve_history
from app.records.state import ServiceState
from app.records.type_registry import MODEL_VERSION
from app.records.valve_history import History as _History
from engine import duty, erosion, life, uncertainty
from engine import fleet as engine_fleet
from engine import forecast as forecast_engine
from engine.exceptions import InputRangeError
from engine.forecast import Forecast
from engine.parameters import ValveType
from engine.units import MICROMETRE

FAILURES_SEEN = {"nfpsv-paper": True, "nfpsv-steel": True}
"""Whether an in-service failure of a type's valve would be seen, per preset
family: for the brake valves, yes (the brake control unit's built-in test
reports a 20 % brake-pressure error, docs/model.md, "Still working is
evidence"); a valve in service without a failure report has then survived to its
latest recorded count."""


@dataclasses.dataclass(frozen=True, slots=True)
class Survival:
    """How an answer is conditioned on the valve's survival.

    Attributes
    ----------
    failures_seen : bool
        The type's setting (:data:`FAILURES_SEEN`).
    requested : bool
        ``condition_on_survival`` of the request.
    failure_report : int or None
        The count of the valve's failure report at or before the as-of count
        (a removal with ``confirmed_failure``), or None. [flight cycles]
    survived_to : int or None
        The count the answer is conditioned on having survived to (the latest
        recorded count up to the as-of count), or None when not conditioned.
        [flight cycles]
    """

    failures_seen: bool
    requested: bool
    failure_report: int | None
    survived_to: int | None

    @property
    def applies(self) -> bool:
        """Whether ``failed`` follows the failure report (the conditioning's
        rule) rather than the clearance against the point threshold."""
        return self.failures_seen and self.requested

    def basis(self, unconditioned: float, conditioned: float) -> dict[str, Any]:
        """The answer's ``basis.conditioning``."""
        if self.survived_to is not None:
            name = "survival"
        elif self.applies and self.failure_report is not None:
            name = "failure_report"
        else:
            name = "none"
        return {
            "conditioning": name,
            "failures_seen": self.failures_seen,
            "survived_to_flight_cycles": self.survived_to,
            "failure_report_flight_cycles": self.failure_report,
            "probability_failed": conditioned,
            "probability_failed_unconditioned": unconditioned,
        }


def survival_of(
    state: ServiceState,
    records: valve_history.ValveRecords,
    h: _History,
    as_of: int,
    requested: bool,
) -> Survival:
    """The survival conditioning of an answer at ``as_of``: on when the type
    sees failures, the request asks for it and no failure report is at or
    before ``as_of``; then the valve survived to its latest recorded count (at
    most ``as_of``, at least the stretch's last sample)."""
    valve = records.valve
    root = state.types.root_preset(valve.valve_type)
    seen = FAILURES_SEEN.get(root, False)
    report = getattr(valve, "failure_report_flight_cycles", None)
    if report is not None and int(report) > as_of:
        report = None  # it failed later: working at as_of
    survived = None
    if seen and requested and report is None:
        survived = min(as_of, records.latest_counter)
        survived = max(survived, int(h.cycles[-1]) if h.cycles else survived)
        survived = min(survived, as_of)
    return Survival(seen, requested, None if report is None else int(report), survived)


def _distribution(
    state: ServiceState,
    vt: ValveType,
    h: _History,
    as_of: int,
    scenario: str,
    th: float,
    k: float,
    erosion_sigma_ln: float | None = None,
    threshold_shift: float = 0.0,
    survived_to: int | None = None,
) -> uncertainty.LifeDistribution:
    settings, distribution = thresholds.monte_carlo_settings(
        state, h.valve.valve_type, vt
    )
    distribution = aircraft_duty.shifted(distribution, threshold_shift)
    if erosion_sigma_ln is not None:  # the type's fleet prior
        settings = dataclasses.replace(settings, erosion_sigma_ln=erosion_sigma_ln)
    with api_fields(inputs.LIFE_FIELDS, ("query",)):
        return uncertainty.remaining_life_distribution(
            vt,
            *_history_arrays(h),
            **_forecast_inputs(h, as_of, scenario, th, k),
            uncertainty=settings,
            measured=np.asarray(h.measured, dtype=bool),
            threshold_distribution=distribution,
            survived_to_cycles=None if survived_to is None else float(survived_to),
        )


def _history_arrays(h: _History) -> tuple[np.ndarray, np.ndarray]:
    """The stretch's sample counts and levels as the engine takes them."""
    return (
        np.asarray(h.cycles, dtype=np.float64),
        np.asarray(h.levels, dtype=np.float64),
    )


def _forecast_inputs(
    h: _History, as_of: int, scenario: str, th: float, k: float
) -> dict[str, Any]:
    """The keyword inputs the deterministic answer and the Monte Carlo share."""
    return {
        "install_cycles": float(h.install_cycles),
        "initial_clearance": h.initial_clearance_um * MICROMETRE,
        "as_of_cycles": float(as_of),
        "forecast": Forecast(scenario=scenario),  # type: ignore[arg-type]
        "threshold": th,
        "depth_per_cycle": k,
        "sample_ids": h.ids,
        "level_steps": h.level_steps or None,
    }


def _crossing_count(h: _History, as_of: int, th: float, k: float) -> float:
    """A failed valve's count where its clearance reached the threshold.

    The first crossing of the whole history; the valve is past its threshold at
    ``as_of``, so that crossing is at or before it (an as-of count before later
    samples changes nothing up to it).
    """
    try:
        res = engine_fleet.fleet_remaining_life(
            None,
            np.asarray(h.cycles, dtype=np.float64),
            np.asarray(h.levels, dtype=np.float64),
            np.asarray([0, len(h.cycles)]),
            install_cycles=float(h.valve.flight_cycles_at_install),
            initial_clearance=h.valve.initial_clearance_um * MICROMETRE,
            as_of_cycles=float(max(as_of, h.cycles[-1])),
            threshold=th,
            depth_per_cycle=k,
        )
    except InputRangeError:
        return float(as_of)
    value = float(res.failure_flight_cycles[0])
    return min(value, float(as_of)) if math.isfinite(value) else float(as_of)


def _deterministic(
    vt: ValveType, h: _History, as_of: int, scenario: str, th: float, k: float
) -> Any:
    """The oil-only deterministic answer alone (``_distribution``'s
    ``deterministic``, without its Monte Carlo)."""
    with api_fields(inputs.LIFE_FIELDS, ("query",)):
        return forecast_engine.remaining_life(
            vt, *_history_arrays(h), **_forecast_inputs(h, as_of, scenario, th, k)
        )


def _remaining_quantiles(q: Any) -> dict[str, int]:
    """The p05/p50/p95 fields of a Monte Carlo or a posterior."""
    return {
        "remaining_flight_cycles_p05": wear_service._cycles(q.remaining_p05),
        "remaining_flight_cycles_p50": wear_service._cycles(q.remaining_p50),
        "remaining_flight_cycles_p95": wear_service._cycles(q.remaining_p95),
    }


def remaining_life(
    state: ServiceState,
    session: Session | None,
    valve_id: str,
    *,
    scenario: str = "hold",
    at_flight_cycles: int | None = None,
    as_known: bool = False,
    use_measurements: bool = True,
    condition_on_survival: bool = True,
) -> dict[str, Any]:
    """``GET /valves/{valve_id}/remaining-life``.

    ``session``: the caller's read session, or None to read through a pooled
    connection of its own (the route's hot path). ``as_known``: only the
    samples and events at or before ``at_flight_cycles``. ``use_measurements``:
    the posterior given the valve's measurements (``hold`` or ``schedule``),
    when it has any; False gives the oil-only answer. ``condition_on_survival``:
    a valve of a type that sees failures, without a failure report, is known to
    work at its latest recorded count (:func:`survival_of`); False gives the
    unconditioned answer.
    """
    return remaining_life_entry(
        state,
        session,
        valve_id,
        scenario=scenario,
        at_flight_cycles=at_flight_cycles,
        as_known=as_known,
        use_measurements=use_measurements,
        condition_on_survival=condition_on_survival,
    )[0]


def remaining_life_entry(
    state: ServiceState,
    session: Session | None,
    valve_id: str,
    *,
    scenario: str = "hold",
    at_flight_cycles: int | None = None,
    as_known: bool = False,
    use_measurements: bool = True,
    records: valve_history.ValveRecords | None = None,
    readings: list[measurement_rows.Stored] | None = None,
    condition_on_survival: bool = True,
) -> tuple[dict[str, Any], tuple[float, ...] | None]:
    """:func:`remaining_life` and, when measurements weigh it, the posterior's
    remaining-life quantiles at :data:`engine.assimilation.REMAINING_LEVELS`
    (None for an oil-only answer), memoised together: the fleet's due list
    reads a measured valve's row off them, so its row is its own answer.

    ``records`` and ``readings``: the valve's records (their ``valve`` the row
    of :func:`read_valve`) and readings, both, when the caller read them
    already for many valves at once (:func:`read_valves`,
    ``valve_history.load_many``, ``measurements.load_many``): nothing is then
    read here."""
    tail = (
        scenario,
        at_flight_cycles,
        as_known,
        use_measurements,
        condition_on_survival,
    )
    if records is not None:  # read by the caller
        key = _life_key(records.valve, tail)
        hit: Any = state.answers.get(key)
        if hit is not None:
            return hit  # type: ignore[no-any-return]
        evidence = evidence_service._evidence(
            state,
            None,
            records.valve,
            at_flight_cycles,
            as_known,
            scenario,
            use_measurements,
            readings,
            condition_on_survival,
        )
        return _remaining_life_of(
            state,
            key,
            records,
            evidence,
            scenario,
            at_flight_cycles,
            as_known,
            condition_on_survival,
        )
    if session is None:
        # Hot path: one primary-key read decides whether the memoised answer for
        # this revision stands.
        with state.db.single_read() as conn:
            valve = inputs.read_valve(conn, valve_id)
        hit = state.answers.get(_life_key(valve, tail))
        if hit is not None:
            return hit  # type: ignore[no-any-return]
    with inputs._connection(state, session) as conn:
        valve = inputs.read_valve(conn, valve_id)
        key = _life_key(valve, tail)
        hit = state.answers.get(key)
        if hit is not None:
            return hit  # type: ignore[no-any-return]
        records = inputs._load_records(conn, valve)
        evidence = evidence_service._evidence(
            state,
            conn,
            valve,
            at_flight_cycles,
            as_known,
            scenario,
            use_measurements,
            condition=condition_on_survival,
        )
    return _remaining_life_of(
        state,
        key,
        records,
        evidence,
        scenario,
        at_flight_cycles,
        as_known,
        condition_on_survival,
    )


def _life_key(valve: Any, tail: tuple[Any, ...]) -> tuple[Any, ...]:
    """The memo key of :func:`remaining_life_entry` (``tail``: its scenario,
    as-of count, ``as_known``, ``use_measurements``, ``condition_on_survival``)."""
    return ("remaining-life", valve.valve_id, *inputs._revisions(valve), *tail)


def answer_key(valve: Any, scenario: str = "hold") -> tuple[Any, ...]:
    """The memo key of a valve row's (:func:`read_valves`) answer at its
    latest count with its measurements: it changes with every record of the
    valve and its type's fleet prior."""
    return _life_key(valve, (scenario, None, False, True, True))


def memoised_entry(
    state: ServiceState, valve: Any, scenario: str = "hold"
) -> tuple[dict[str, Any], tuple[float, ...] | None] | None:
    """The memoised :func:`remaining_life_entry` of a valve row
    (:func:`read_valves`) at its latest count with its measurements, or None.
    """
    hit: Any = state.answers.get(_life_key(valve, (scenario, None, False, True, True)))
    return hit  # type: ignore[no-any-return]


def _remaining_life_of(
    state: ServiceState,
    key: tuple[Any, ...],
    records: valve_history.ValveRecords,
    evidence: evidence_service._Evidence,
    scenario: str,
    at_flight_cycles: int | None,
    as_known: bool,
    condition_on_survival: bool = True,
) -> tuple[dict[str, Any], tuple[float, ...] | None]:
    """:func:`remaining_life_entry` from the valve's records and readings,
    memoised under ``key``."""
    valve = records.valve
    valve_id = valve.valve_id
    (h, h_own, vt, th, k, k_type, as_of, wear, shift, fleet_prior, factor) = (
        duty_wear.valve_inputs(state, records, valve, at_flight_cycles, as_known)
    )
    surv = survival_of(state, records, h, as_of, condition_on_survival)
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
        scenario,
        shift,
        surv.survived_to,
    )
    # the oil-only Monte Carlo only when no posterior replaces its quantiles
    dist = None
    if post is None:
        dist = _distribution(
            state,
            vt,
            h,
            as_of,
            scenario,
            th,
            k,
            None if fleet_prior is None else fleet_prior[1],
            shift,
            surv.survived_to,
        )
        det = dist.deterministic
    else:
        det = _deterministic(vt, h, as_of, scenario, th, k)
    remaining = det.remaining_flight_cycles if not det.failed else 0
    failure_at = as_of + remaining
    if det.failed:
        failure_at = _crossing_count(h, as_of, th, k)
    det_basis = {
        "samples": det.samples,
        "last_sample_flight_cycles": int(det.last_sample_flight_cycles),
        "last_level": det.last_level,
    }
    answer = {
        "valve_id": valve_id,
        "as_of_flight_cycles": as_of,
        "clearance_um": det.clearance / MICROMETRE,
        "clearance_by_nozzle_um": duty_wear._gaps_on_duty(
            state, vt, h_own, wear, factor, det.clearance / MICROMETRE
        ),
        "threshold_clearance_um": th / MICROMETRE,
        "remaining_flight_cycles": wear_service._cycles(remaining),
        "predicted_failure_flight_cycles": wear_service._cycles(failure_at),
        **_remaining_quantiles(dist if post is None else post.posterior),
        "failed": bool(det.failed),
        "health": evidence_service._health(det.health, det.clearance, h_own, h, th),
        "scenario": scenario,
        "basis": {**det_basis, "prior": "default" if fleet_prior is None else "fleet"},
        "model": {"valve_type": valve.valve_type, "version": MODEL_VERSION},
    }
    spread: Any = dist if post is None else post.posterior
    if post is not None:
        p = post.posterior
        oil_only = {
            "clearance_um": answer["clearance_um"],
            "remaining_flight_cycles": answer["remaining_flight_cycles"],
            "predicted_failure_flight_cycles": answer[
                "predicted_failure_flight_cycles"
            ],
        }
        point = evidence_service._measured_point(
            post, as_of, th, k_type, det, scenario, h
        )
        point["clearance_by_nozzle_um"] = duty_wear._gaps_on_duty(
            state, vt, h_own, wear, factor, point["clearance_um"]
        )
        point["health"] = evidence_service._own_health(p.clearance_p50, h_own, th)
        answer.update(point)
        answer["basis"] = {**det_basis, **post.basis(), "oil_only": oil_only}
        answer.update(post.flags())
    _apply_survival(answer, surv, spread)
    entry = (answer, None if post is None else post.posterior.remaining_quantiles)
    state.answers.put(key, entry)
    return entry


def _apply_survival(answer: dict[str, Any], surv: Survival, spread: Any) -> None:
    """``failed`` and ``basis.conditioning`` of an answer under its survival
    conditioning: where the type sees failures and the request conditions,
    ``failed`` is true on a failure report only (then no cycles are left, the
    failure at the report's count)."""
    unconditioned = float(spread.probability_failed_unconditioned)
    answer["basis"]["conditioning"] = surv.basis(
        unconditioned, float(spread.probability_failed)
    )
    if not surv.applies:
        return
    failed = surv.failure_report is not None
    answer["failed"] = failed
    if failed:
        answer["remaining_flight_cycles"] = 0
        answer["predicted_failure_flight_cycles"] = surv.failure_report


# --------------------------------------------------- the paper's pure calculators
def service_life(state: ServiceState, session: Session, body: Any) -> dict[str, Any]:
    """``POST /service-life``: eqs 25-27 (Table 4 with the defaults)."""
    vt = state.types.resolve(session, body.valve_type)
    session.close()
    rate6 = wear_service.dynamic_rate6(state, body.valve_type, vt)
    if duty.uses_duty_model(vt):
        # the duty's mean-gap growth as the equivalent rate over T_0 (eq 25)
        k = wear_service.depth_per_cycle(
            state, body.valve_type, vt, vt.pilot.initial_clearance / MICROMETRE
        )
        rate6 = k * vt.wear.eroded_density / vt.wear.erosion_time_per_flight
    if body.erosion_allowance_um == "model":
        allowance = (
            wear_service.threshold_m(state, body.valve_type, vt)
            - vt.pilot.initial_clearance
        )
        if allowance <= 0:
            raise UnprocessableInput(
                "erosion_allowance_um: the type's threshold is not above its initial "
                "clearance, so the model gives no allowance.",
                [field_error(["erosion_allowance_um"], "no allowance")],
            )
    else:
        allowance = float(body.erosion_allowance_um) * MICROMETRE
    with api_fields(
        {
            "start_level": "start_level",
            "flights_per_maintenance": "flights_per_maintenance",
            "maintenances_per_level": "maintenances_per_level",
            "erosion_allowance": "erosion_allowance_um",
        }
    ):
        res = life.service_life(
            vt,
            body.start_level,
            body.flights_per_maintenance,
            body.maintenances_per_level,
            allowance,
            erosion_rate=rate6,
        )
    return {
        "valve_type": body.valve_type,
        "service_life_flight_cycles": int(res.service_life_flight_cycles),
        "erosion_allowance_um": res.erosion_allowance / MICROMETRE,
        "levels": [
            {
                "level": int(r.level),
                "erosion_rate_kg_m2_s": float(r.erosion_rate),
                "single_level_life_flight_cycles": wear_service._cycles(
                    r.single_level_life
                ),
                "flight_cycles": float(r.flight_cycles),
                "erosion_um": float(r.erosion / MICROMETRE),
            }
            for r in res.rows
        ],
    }


def erosion_rate(state: ServiceState, session: Session, body: Any) -> dict[str, Any]:
    """``POST /erosion-rate``: the static erosion-rate curve (Fig 11, 16)."""
    vt = state.types.resolve(session, body.valve_type)
    session.close()
    with api_fields({"distance": "distance_um", "level": "level"}):
        rate = erosion.erosion_rate(vt, body.distance_um * MICROMETRE, body.level)
    return {
        "valve_type": body.valve_type,
        "distance_um": body.distance_um,
        "level": body.level,
        "erosion_rate_kg_m2_s": float(rate),
    }
