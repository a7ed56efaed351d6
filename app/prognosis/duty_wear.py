"""Wear on an aircraft's own duty: the gaps of a valve integrated over the
duty of the aircraft it is installed on, and a valve's engine inputs on that
duty with its type's fleet prior (:func:`valve_inputs`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from app.prognosis import inputs
from app.prognosis import wear as wear_service
from app.prognosis.engine_errors import api_fields
from app.records import aircraft_duty, valve_history
from app.records.state import ServiceState
from app.records.valve_history import History as _History
from engine import history
from engine.parameters import ValveType
from engine.units import MICROMETRE


def aircraft_wear(
    state: ServiceState,
    vt: ValveType,
    h: _History,
    k: float,
    th: float,
    as_of: int,
) -> aircraft_duty.ValveWear | None:
    """The valve's wear inputs when an installation of it is on an aircraft with
    its own duty (None otherwise: the type's duty, answers as before).

    Each installation's stretch erodes at its aircraft's duty (the type's when
    the aircraft has none), the rates taken at the stretch's install clearance;
    the forecast runs at the duty of the aircraft holding the as-of count.
    """
    if not h.duties:
        return None
    type_id = h.valve.valve_type
    x0_um = h.initial_clearance_um
    type_depths = wear_service.nozzle_depths(state, type_id, vt, x0_um) or (k, k)
    starts = [d[0] for d in h.duties]
    per: list[tuple[tuple[float, float], float]] = []
    for _, registration, own in h.duties:
        if own is None or registration is None:
            per.append((type_depths, th))
            continue
        tables = aircraft_duty.tables(state, type_id, vt, own, registration)
        depths = tables.table(
            wear_service._checked_install(tables.table.clearances, x0_um)
        )
        per.append((depths, th if tables.threshold_m is None else tables.threshold_m))
    c = aircraft_duty.stretch_index(starts, as_of)
    depths_c, th_c = per[c]
    k_c = 0.5 * (depths_c[0] + depths_c[1])
    involved = {j for j, _ in aircraft_duty.overlaps(h.install_cycles, as_of, starts)}
    if not h.cycles or all(per[j][0] == depths_c for j in involved):
        return aircraft_duty.ValveWear(k_c, 0.0, 0.0, None, depths_c, th_c, th_c - th)
    # Moved between duties: the exposure of each stretch (level-6-equivalent
    # cycles) from the ledger at the type's k, each row split over its stretches.
    with api_fields(inputs.LIFE_FIELDS, ("query",)):
        est = history.clearance_history(
            vt,
            np.asarray(h.cycles, dtype=np.float64),
            np.asarray(h.levels, dtype=np.float64),
            install_cycles=float(h.install_cycles),
            initial_clearance=x0_um * MICROMETRE,
            as_of_cycles=float(as_of),
            depth_per_cycle=k,
            sample_ids=h.ids,
            level_steps=h.level_steps or None,
        )
    led = est.ledger
    u = np.zeros(len(per))
    scale = []
    means = [0.5 * (d[0] + d[1]) for d, _ in per]
    for a, b, e in zip(
        np.asarray(led.from_flight_cycles, dtype=np.float64).tolist(),
        np.asarray(led.to_flight_cycles, dtype=np.float64).tolist(),
        np.asarray(led.erosion, dtype=np.float64).tolist(),
        strict=True,
    ):
        row_k = 0.0
        for j, f in aircraft_duty.overlaps(a, b, starts):
            u[j] += e * f / k
            row_k += f * means[j]
        scale.append(row_k / k_c)
    exposure = float(u.sum())
    past_gaps = (
        float(sum(u[j] * per[j][0][0] for j in range(len(per)))),
        float(sum(u[j] * per[j][0][1] for j in range(len(per)))),
    )
    return aircraft_duty.ValveWear(
        k_c,
        float(np.dot(u, means)) - k_c * exposure,
        exposure,
        past_gaps,
        depths_c,
        th_c,
        th_c - th,
        np.asarray(scale, dtype=np.float64),
    )


def on_duty(
    h: _History, wear: aircraft_duty.ValveWear | None, factor: float
) -> _History:
    """The history the engine integrates: with a moved valve's past erosion
    beyond its current duty's carried in a shifted start clearance (exact for
    the deterministic answer; the Monte Carlo then spreads that part with the
    factor of the current duty)."""
    if wear is None or wear.excess_m == 0.0:
        return h
    return dataclasses.replace(
        h,
        initial_clearance_um=h.initial_clearance_um
        + factor * wear.excess_m / MICROMETRE,
    )


def _gaps_on_duty(
    state: ServiceState,
    vt: ValveType,
    h: _History,
    wear: aircraft_duty.ValveWear | None,
    factor: float,
    clearance_um: float,
) -> list[float] | None:
    """``clearance_by_nozzle_um`` at a mean clearance, on the valve's path."""
    if wear is None:
        return wear_service.clearance_by_nozzle_um(
            state, h.valve.valve_type, vt, h.initial_clearance_um, clearance_um
        )
    if vt.wear.erosion != "per_nozzle":
        return None
    return wear.gaps_um(h.initial_clearance_um, clearance_um, factor)


class ValveInputs(NamedTuple):
    """A valve's engine inputs at its as-of count (:func:`valve_inputs`)."""

    history: _History
    """What the engine reads: on the aircraft's duty, the fleet factor applied."""
    own_history: _History
    """The valve's own view of its records."""
    valve_type: ValveType
    threshold_m: float
    """The threshold clearance (the aircraft's duty's where it has one). [m]"""
    depth_per_cycle: float
    """Erosion depth per flight cycle at level 6, the fleet median applied. [m]"""
    type_depth_per_cycle: float
    """The same before the fleet median (the posterior's prior carries it). [m]"""
    as_of: int
    wear: aircraft_duty.ValveWear | None
    """The wear on the aircraft's own duty (None: the type's duty)."""
    threshold_shift_m: float
    fleet_prior: tuple[float, float] | None
    """The type's fleet prior of the erosion factor, ``(median, log_sigma)``."""
    fleet_factor: float
    """Its median, 1 without one."""


def valve_inputs(
    state: ServiceState,
    records: valve_history.ValveRecords,
    valve: Any,
    at_flight_cycles: int | None,
    as_known: bool,
) -> ValveInputs:
    """A valve's engine inputs at ``at_flight_cycles`` (None: its latest count):
    its records' view, the type's threshold and rate, the aircraft's own duty
    and the type's fleet prior (``valve``: the row of :func:`inputs.read_valve`);
    a 422 without samples. Shared by the remaining-life and clearance answers."""
    h = inputs._view(state, records, at_flight_cycles, as_known)
    if not h.cycles:
        raise inputs._need_samples(valve.valve_id)
    vt, th, k = inputs._engine_inputs(state, h)
    as_of = inputs._as_of(h, at_flight_cycles)
    wear = aircraft_wear(state, vt, h, k, th, as_of)
    if wear is not None:  # the aircraft's own duty
        k, th = wear.depth_per_cycle, wear.threshold_m
    shift = 0.0 if wear is None else wear.threshold_shift_m
    k_type = k  # the posterior's prior carries the fleet median itself
    fleet_prior = inputs.fleet_factor(valve)
    factor = 1.0 if fleet_prior is None else fleet_prior[0]
    if fleet_prior is not None:
        k *= fleet_prior[0]
    return ValveInputs(
        on_duty(h, wear, factor),
        h,
        vt,
        th,
        k,
        k_type,
        as_of,
        wear,
        shift,
        fleet_prior,
        factor,
    )
