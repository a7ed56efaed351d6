"""A measured valve's evidence: its measured points, its health and the
posterior of its wear.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sqlalchemy import Connection

from app.prognosis import inputs, measurement_posterior, thresholds, wear
from app.records import aircraft_duty, measurement_rows, valve_history
from app.records.state import ServiceState
from app.records.valve_history import History as _History
from engine import threshold as engine_threshold
from engine.assimilation import Prior
from engine.forecast import Forecast
from engine.parameters import ValveType
from engine.units import MICROMETRE


def _measured_point(
    post: measurement_posterior.ValvePosterior,
    as_of: int,
    th: float,
    k_type: float,
    det: Any,
    scenario: str,
    h: _History,
) -> dict[str, Any]:
    """The deterministic fields of a measured valve's remaining life: the
    present clearance at its posterior median, eroding at the posterior median
    factor along the scenario's levels, against the point threshold (the
    oil-only values go in ``basis.oil_only``; docs/model.md, "The headline of a
    measured valve").

    A median clearance past the threshold is a failed valve, its failure count
    where that clearance was crossed at the present rate (not before the
    stretch's start)."""
    p = post.posterior
    # from the latest evidence: a later count with no new record moves only
    # the remaining cycles, as the forecast says
    failure_at = p.point_failure_count(
        th,
        k_type,
        det.last_level,
        float(det.last_sample_flight_cycles),
        Forecast(scenario=scenario),  # type: ignore[arg-type]
    )
    left = failure_at - as_of
    failed = p.clearance_p50 >= th
    if failed:
        failure_at = min(max(failure_at, float(h.install_cycles)), float(as_of))
    return {
        "clearance_um": p.clearance_p50 / MICROMETRE,
        "remaining_flight_cycles": 0 if failed else wear._cycles(left),
        "predicted_failure_flight_cycles": wear._cycles(failure_at),
        "failed": bool(failed),
    }


def _own_health(clearance: float, h_own: _History, th: float) -> float:
    """The health index at a clearance from the valve's own start clearance. [1]"""
    return float(
        engine_threshold.health_index(
            clearance, h_own.initial_clearance_um * MICROMETRE, th
        )
    )


def _health(
    engine_health: float, clearance: float, h_own: _History, h: _History, th: float
) -> float:
    """The health index from the valve's own start clearance (the engine's start
    is shifted for a valve moved between duties)."""
    if h is h_own:
        return float(engine_health)
    return _own_health(clearance, h_own, th)


_Known = tuple[measurement_posterior.ValvePosterior | None]
"""A memoised posterior, boxed (None is an answer too: no reading in range)."""


@dataclasses.dataclass(frozen=True, slots=True)
class _Evidence:
    """What a valve's posterior for one answer needs: its memo key and either
    the posterior memoised under it (``known``) or the valve's readings."""

    key: tuple[Any, ...]
    readings: list[measurement_rows.Stored]
    known: _Known | None = None


def _evidence(
    state: ServiceState,
    conn: Connection | None,
    valve: Any,
    at_flight_cycles: int | None,
    as_known: bool,
    scenario: str,
    use_measurements: bool,
    readings: list[measurement_rows.Stored] | None = None,
    condition: bool = True,
) -> _Evidence:
    """The valve's posterior memoised for this answer, or its readings to
    compute it (read through ``conn`` unless given).

    The posterior is shared by the clearance and remaining-life answers (and
    the fleet's rows, which are those answers): one computation per valve
    revision, population revision, as-of count, ``as_known`` and scenario
    (its forecast), the inputs it depends on; ``use_measurements=False``
    needs none.
    """
    key = (
        "posterior",
        valve.valve_id,
        *inputs._revisions(valve),
        at_flight_cycles,
        as_known,
        scenario,
        condition,
    )
    if not use_measurements:
        return _Evidence(key, [], (None,))
    known: _Known | None = state.answers.get(key)
    if known is not None:
        return _Evidence(key, [], known)
    if readings is None:
        assert conn is not None
        readings = measurement_rows.load(conn, valve.valve_id)
    return _Evidence(key, readings)


def _posterior(
    state: ServiceState,
    vt: ValveType,
    h: _History,
    records: valve_history.ValveRecords,
    evidence: _Evidence,
    as_of: int,
    th: float,
    k: float,
    valve: Any = None,
    scenario: str = "hold",
    threshold_shift: float = 0.0,
    survived_to: int | None = None,
) -> measurement_posterior.ValvePosterior | None:
    """The valve's posterior given its measurements (None without any in range
    in the answer's stretch: the oil-only answer stands), memoised under
    ``evidence.key`` (concurrent callers share one computation). ``valve``: the
    row of :func:`read_valve`, whose type's fleet prior (when on) is the factor
    prior; ``scenario``: the forecast (``hold`` or ``schedule``)."""
    if evidence.known is not None:
        return evidence.known[0]
    if not evidence.readings:
        return None  # no reading: nothing to memoise

    def compute() -> measurement_posterior.ValvePosterior | None:
        post = _assimilated(
            state,
            vt,
            h,
            records,
            evidence.readings,
            as_of,
            th,
            k,
            valve,
            scenario,
            threshold_shift,
            survived_to,
        )
        state.answers.put(evidence.key, (post,))
        return post

    post: measurement_posterior.ValvePosterior | None = state.flights.run(
        evidence.key, compute
    )
    return post


def _assimilated(
    state: ServiceState,
    vt: ValveType,
    h: _History,
    records: valve_history.ValveRecords,
    readings: list[measurement_rows.Stored],
    as_of: int,
    th: float,
    k: float,
    valve: Any,
    scenario: str,
    threshold_shift: float,
    survived_to: int | None = None,
) -> measurement_posterior.ValvePosterior | None:
    """The posterior of :func:`_posterior`, computed."""
    _settings, distribution = thresholds.monte_carlo_settings(
        state, h.valve.valve_type, vt
    )
    distribution = aircraft_duty.shifted(distribution, threshold_shift)
    threshold: Any = th if distribution is None else distribution
    fleet_prior = None if valve is None else inputs.fleet_factor(valve)
    prior = (
        Prior()
        if fleet_prior is None
        else Prior(
            erosion_factor_median=fleet_prior[0],
            erosion_sigma_ln=fleet_prior[1],
            source="fleet",
        )
    )
    return measurement_posterior.posterior(
        state,
        vt,
        h,
        records,
        readings,
        as_of,
        threshold,
        k,
        prior=prior,
        forecast=Forecast(scenario=scenario),  # type: ignore[arg-type]
        survived_to=survived_to,
    )
