"""A measured valve's posterior: its measurements on its level path, weighed
against the type's prior (its own or the fleet's) by
:func:`engine.assimilation.assimilate`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.prognosis import measurement_table
from app.prognosis.engine_errors import api_fields
from app.records import (
    measurement_rows,
    population,
)
from app.records.state import ServiceState
from app.records.valve_history import History, ValveRecords
from engine.assimilation import Measurement as EngineMeasurement
from engine.assimilation import Posterior, Prior, assimilate
from engine.forecast import HOLD, Forecast
from engine.parameters import ValveType
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MICROMETRE


def _in_stretch(
    readings: Sequence[measurement_rows.Stored], valve_records: ValveRecords, as_of: int
) -> list[measurement_rows.Stored]:
    """The readings of the wear stretch an answer at ``as_of`` integrates: after
    the last restart at or before it (an overhaul's as-found clearance belongs to
    the wear before it), up to the as-of count."""
    start = int(valve_records.valve.flight_cycles_at_install)
    restarted = False
    for r in valve_records.restarts:
        if r.flight_cycles <= as_of:
            start, restarted = r.flight_cycles, True
    return [
        m
        for m in readings
        if (m.flight_cycles > start if restarted else m.flight_cycles >= start)
        and m.flight_cycles <= as_of
    ]


STEP_WIDTH = 0.5
"""Cycles over which a level step is ramped in the posterior's path. [flight cycles]"""


def _with_steps(h: History) -> tuple[list[float], list[float], list[str]]:
    """The samples with each level step (a fluid event, a move) as the history
    integrates it: the level before holds to the step, the next sample's level
    from it. The assimilation interpolates between samples, so the step becomes
    two path points (the level before at ``step - 0.5``, the level after at the
    step), unless a sample (an event's class after) is at the step already."""
    cycles = [float(c) for c in h.cycles]
    levels = list(h.levels)
    ids = list(h.ids)
    for step in sorted(h.level_steps):
        s = float(step)
        j = int(np.searchsorted(cycles, s))  # first sample at or after the step
        if j == 0 or j >= len(cycles):
            continue  # before the first sample or after the last: held anyway
        before, after = levels[j - 1], levels[j]
        if s - STEP_WIDTH <= cycles[j - 1]:
            continue
        add = [(s - STEP_WIDTH, before, f"{ids[j - 1]} (held to {step})")]
        if cycles[j] != s:
            add.append((s, after, f"{ids[j]} (held back to {step})"))
        for k, (c, lv, name) in enumerate(add):
            cycles.insert(j + k, c)
            levels.insert(j + k, lv)
            ids.insert(j + k, name)
    return cycles, levels, ids


def _path_to(h: History, as_of: int) -> tuple[list[float], list[float], list[str]]:
    """The samples up to ``as_of`` (level steps as :func:`_with_steps`); a later
    sample (hindsight) is replaced by the path's level at ``as_of`` (linear
    between samples, as the history's)."""
    cycles, levels, ids = _with_steps(h)
    if not cycles or cycles[-1] <= as_of:
        return cycles, levels, ids
    keep = [i for i, c in enumerate(cycles) if c <= as_of]
    if not keep:
        return [float(as_of)], [levels[0]], [ids[0]]
    j = keep[-1]
    out_c = cycles[: j + 1]
    out_l = levels[: j + 1]
    out_i = ids[: j + 1]
    if out_c[-1] < as_of:
        level = float(np.interp(as_of, cycles, levels))
        out_c.append(float(as_of))
        out_l.append(level)
        out_i.append(f"{ids[j + 1]} (level at {as_of})")
    return out_c, out_l, out_i


def prior_for(state: ServiceState, type_id: str) -> Prior:
    """The prior of a valve of the type: the type's fleet population when its
    switch is on (``source`` ``"fleet"``, :mod:`app.records.population`), else
    the model's default (one read of the type's population row)."""
    with state.db.engine.connect() as conn:
        row = population.population_row(conn, type_id)
    return population.apply_prior(Prior(), row)


@dataclass(frozen=True, slots=True)
class ValvePosterior:
    """A valve's posterior and what its answers say about it."""

    posterior: Posterior
    inconsistent: list[str]
    out_of_range: list[str]

    def basis(self) -> dict[str, Any]:
        """The ``basis`` fields an answer adds."""
        p = self.posterior
        return {
            "measurements": p.measurements_used,
            "erosion_factor": {
                "p05": p.erosion_factor_p05,
                "p50": p.erosion_factor_p50,
                "p95": p.erosion_factor_p95,
            },
            "prior": p.prior.source,
            "effective_sample_size": p.ess,
            "probability_failed": p.probability_failed_unconditioned,
            "measurements_out_of_model_range": self.out_of_range,
            "posterior_out_of_model_range": p.out_of_model_range,
        }

    def flags(self) -> dict[str, Any]:
        """The top-level consistency fields."""
        return {
            "inconsistent_with_history": self.posterior.inconsistent_with_history,
            "inconsistent_measurements": self.inconsistent,
        }


def posterior(
    state: ServiceState,
    vt: ValveType,
    h: History,
    valve_records: ValveRecords,
    readings: Sequence[measurement_rows.Stored],
    as_of: int,
    threshold: float | np.ndarray | ThresholdDistribution,
    depth_per_cycle: float,
    prior: Prior | None = None,
    forecast: Forecast = HOLD,
    survived_to: int | None = None,
) -> ValvePosterior | None:
    """The valve's posterior at ``as_of`` given its readings, or None when no
    reading of its stretch is within its model's range (the oil-only answer
    then stands unchanged).

    ``threshold``: the type's threshold, or its distribution (its draws
    with their units' deviations: the oil-only answer's prior) [m];
    ``depth_per_cycle``: the valve's k at level 6 [m]; ``prior``: the factor's
    prior (default: the model's, :func:`prior_for`); ``forecast``: the
    scenario (``hold`` or ``schedule``); ``survived_to``: the count the valve
    is known to have survived to (None: not conditioned).
    """
    chosen = _in_stretch(readings, valve_records, as_of)
    if not any(m.in_model_range for m in chosen):
        return None
    type_id = h.valve.valve_type
    table = measurement_table.table_of(state, type_id, vt)
    cycles, levels, ids = _path_to(h, as_of)
    ms = [
        EngineMeasurement(
            kind=m.kind,
            value=m.value,
            flight_cycles=float(m.flight_cycles),
            sigma=m.sigma,
            current_ma=m.current_ma,
            supply_pressure_mpa=m.supply_pressure_mpa,
            measurement_id=m.measurement_id,
        )
        for m in chosen
    ]
    with api_fields({"as_of_cycles": "at_flight_cycles"}, ("query",)):
        post = assimilate(
            vt,
            np.asarray(cycles, dtype=np.float64),
            np.asarray(levels, dtype=np.float64),
            ms,
            install_cycles=float(h.install_cycles),
            initial_clearance=h.initial_clearance_um * MICROMETRE,
            as_of_cycles=float(as_of),
            threshold=threshold,
            depth_per_cycle=depth_per_cycle,
            table=table,
            prior=prior_for(state, type_id) if prior is None else prior,
            sample_ids=ids,
            forecast=forecast,
            survived_to_cycles=None if survived_to is None else float(survived_to),
        )
    inconsistent = [
        c.measurement_id or "" for c in post.checks if c.inconsistent and c.used
    ]
    out_of_range = [c.measurement_id or "" for c in post.checks if not c.in_range]
    return ValvePosterior(post, inconsistent, out_of_range)
