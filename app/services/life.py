"""Threshold, clearance, remaining life, fleet ranking, service life, erosion rate.

Per valve type, everything that depends only on the parameter set (the eq 24
threshold, the dynamic erosion rate per level) comes from the type registry,
which computes it once and persists it. Per request, a valve's answer needs the
valve row and its samples (one indexed range read) and closed-form arithmetic;
answers are memoised per ``(valve_id, revision)``, and the revision grows with
every change to the valve or its samples, so a memoised answer is never stale,
whichever replica wrote the change.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from sqlalchemy import Connection, bindparam, func, select
from sqlalchemy.orm import Session

from app.core.errors import (
    AppError,
    NoSamples,
    UnprocessableInput,
    ValveNotFound,
    field_error,
)
from app.models import Installation, OilSample, TypePopulation, Valve
from app.schemas.life import ClearancePublic, RemainingLifePublic
from app.services import aircraft_duty, type_progress, valve_history
from app.services import measurements as measurement_service
from app.services import records as records_service
from app.services import threshold_distribution as threshold_published
from app.services.engine_errors import api_fields
from app.services.state import ServiceState
from app.services.valve_history import History as _History
from app.services.valve_types import DISTRIBUTION, MODEL_VERSION, parameter_key
from engine import duty, erosion, history, life, uncertainty
from engine import fleet as engine_fleet
from engine import forecast as forecast_engine
from engine import threshold as engine_threshold
from engine import threshold_distribution as engine_td
from engine.assimilation import Prior
from engine.exceptions import InputRangeError, IntegrationError
from engine.forecast import Forecast
from engine.parameters import ValveType
from engine.population import MIN_VALVES
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MEGAPASCAL, MICROMETRE


def _finite_or_none(value: float | None, scale: float = 1.0) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return float(value / scale)


def _compute_threshold(vt: ValveType) -> dict[str, Any]:
    try:
        res = engine_threshold.cached_failure_threshold(vt)
    except (InputRangeError, IntegrationError) as exc:
        raise UnprocessableInput(
            f"The failure threshold of valve type {vt.name!r} cannot be computed: "
            f"{exc}. Fix the type's parameters or give it a fixed threshold "
            "(wear.failure_threshold).",
            [field_error(["type_id"], "threshold not computable")],
        ) from None
    return {
        "threshold_clearance_um": res.clearance / MICROMETRE,
        "governing_criterion": res.governing_criterion,
        "criteria": {
            name: {
                "limit": _finite_or_none(c.limit),
                "threshold_clearance_um": _finite_or_none(c.clearance, MICROMETRE),
            }
            for name, c in res.criteria.items()
        },
        "brake_pressure_mpa": _finite_or_none(res.brake_pressure, MEGAPASCAL),
        "threshold_clearance_by_nozzle_um": None
        if res.clearance_by_nozzle is None
        else [g / MICROMETRE for g in res.clearance_by_nozzle],
    }


def evaluate_new_type(vt: ValveType) -> dict[str, Any]:
    """The quick per-type results of a new type (threshold, erosion rate: about a
    second), or a 422 if the model cannot give them.

    Run when the type is created (``POST /valve-types``): a type the model cannot
    evaluate, or that cannot be healthy when new, is refused at once with the
    reason. The slow tables follow in the background (:func:`type_tables`).
    """
    try:
        out = {"threshold": _compute_threshold(vt), "rate6": _compute_rate6(vt)}
        if duty.uses_duty_model(vt):
            out["duty_table"] = _compute_duty_table(vt)
        return out
    except UnprocessableInput as exc:
        raise _unusable(vt, exc.detail) from None
    except (ArithmeticError, ValueError, RuntimeError) as exc:
        # Parameters far outside the model's range can fail anywhere in the
        # numerics; at creation that means "this parameter set is unusable".
        raise _unusable(vt, f"{type(exc).__name__}: {exc}") from None


def type_tables(
    vt: ValveType,
    n_calibration: int = engine_td.DEFAULT_N_CALIBRATION,
    n_unit: int = engine_td.DEFAULT_N_UNIT,
    n_measurement_units: int | None = measurement_service.TABLE_UNITS,
    progress: type_progress.Report | None = None,
) -> dict[str, Any]:
    """The slow per-type tables of a new type: the eq 24 threshold distribution
    (``n_calibration x n_unit`` draws, tens of seconds) and the measurement
    models (``engine.measurements.measurement_table`` with
    ``n_measurement_units`` units; None: left out), or a 422 naming why not.
    ``progress`` gets the engine's reports, then ``measurement_tables``.

    Computed in the background after ``POST /valve-types`` (a failure marks the
    type ``failed`` with the detail) and by ``scripts/generate_preset_tables.py``
    for the presets. A type with a fixed threshold (ready at once) gets its
    measurement tables on first use instead.
    """
    try:
        dist = engine_td.threshold_distribution(
            vt, n_calibration=n_calibration, n_unit=n_unit, progress=progress
        )
    except (InputRangeError, IntegrationError, ArithmeticError, ValueError) as exc:
        raise UnprocessableInput(
            f"the threshold distribution of valve type {vt.name!r} cannot be "
            f"computed: {exc}",
            [field_error(["type_id"], "threshold distribution not computable")],
        ) from None
    out = {DISTRIBUTION: dist.to_dict()}
    if n_measurement_units is not None and vt.wear.failure_threshold is None:
        if progress is not None:
            progress(type_progress.MEASUREMENT_TABLES, None, None)
        out[measurement_service.TABLE] = measurement_service.compute_table(
            vt, n_measurement_units
        )
    return out


def _unusable(vt: ValveType, why: str) -> UnprocessableInput:
    msg = f"the model cannot evaluate this parameter set ({why})"
    return UnprocessableInput(
        f"parameter_overrides_si: {msg}; valve type {vt.name!r} was not created.",
        [field_error(["parameter_overrides_si"], msg)],
    )


def threshold_of(state: ServiceState, type_id: str, vt: ValveType) -> dict[str, Any]:
    """The eq 24 threshold of a type (computed once, then cached and persisted)."""
    result: dict[str, Any] = state.types.derived(
        type_id, vt, "threshold", _compute_threshold
    )
    return result


def threshold_public(
    state: ServiceState, session: Session, type_id: str
) -> dict[str, Any]:
    """``GET /valve-types/{type_id}/threshold``."""
    vt = state.types.resolve(session, type_id)
    session.close()
    with api_fields({}):
        data = threshold_of(state, type_id, vt)
    distribution = threshold_published.summary(
        vt, state.types.distribution(type_id, vt)
    )
    return {
        "type_id": type_id,
        **data,
        "criteria": criteria_with_units(data),
        "distribution": distribution,
    }


LIMIT_UNITS = {"regulation_time": "s"}
"""The unit of each eq 24 criterion's limit (the rest are fractions)."""


def criteria_with_units(threshold: dict[str, Any]) -> dict[str, Any]:
    """A threshold's criteria with each limit also under a name carrying its
    unit: ``limit_s`` (a time) or ``limit_fraction`` (a ratio), the other
    null; ``limit`` as before."""
    out = {}
    for name, c in threshold["criteria"].items():
        timed = LIMIT_UNITS.get(name) == "s"
        out[name] = {
            **c,
            "limit_s": c["limit"] if timed else None,
            "limit_fraction": None if timed else c["limit"],
        }
    return out


# ------------------------------------------------------------ per-type wear data
def _compute_rate6(vt: ValveType) -> dict[str, float]:
    with api_fields({}):
        try:
            rate = erosion.dynamic_erosion_rate(vt)
        except IntegrationError as exc:
            raise UnprocessableInput(
                f"The dynamic erosion rate of valve type {vt.name!r} cannot be "
                f"computed: {exc}.",
                [field_error(["valve_type"], "erosion rate not computable")],
            ) from None
    return {"rate_kg_m2_s": rate}


def _compute_rate_table(vt: ValveType) -> dict[str, list[float]]:
    try:
        table = erosion.dynamic_rate_table(vt)
    except (InputRangeError, IntegrationError) as exc:
        raise UnprocessableInput(
            f"The erosion-rate table of valve type {vt.name!r} cannot be computed: "
            f"{exc}.",
            [field_error(["valve_type"], "erosion rate not computable")],
        ) from None
    return {"clearances_m": list(table.clearances), "rates_kg_m2_s": list(table.rates)}


def _compute_duty_table(vt: ValveType) -> dict[str, Any]:
    with api_fields({}):
        try:
            return duty.duty_rate_table(vt).to_dict()
        except (InputRangeError, IntegrationError) as exc:
            raise UnprocessableInput(
                f"The duty erosion rates of valve type {vt.name!r} cannot be "
                f"computed: {exc}.",
                [field_error(["valve_type"], "erosion rate not computable")],
            ) from None


def duty_table(
    state: ServiceState, type_id: str, vt: ValveType
) -> duty.DutyRateTable | None:
    """The type's per-nozzle depth-per-cycle table over the duty (a type table:
    computed once, persisted with the type); None for the paper's duty with
    symmetric erosion.

    The per-aircraft duty of a future aircraft record would replace the type's
    duty here (a table per (type, duty) key); until aircraft are records of their
    own, the duty is the type's.
    """
    if not duty.uses_duty_model(vt):
        return None
    data = state.types.derived(type_id, vt, "duty_table", _compute_duty_table)
    return _parse_duty_table(state, type_id, vt, data)


def _parse_duty_table(
    state: ServiceState, type_id: str, vt: ValveType, data: dict[str, Any]
) -> duty.DutyRateTable:
    key = ("duty-table", parameter_key(vt))
    hit: duty.DutyRateTable | None = state.answers.get(key)
    if hit is None:
        hit = duty.DutyRateTable.from_dict(data)
        state.answers.put(key, hit)
    return hit


def nozzle_depths(
    state: ServiceState, type_id: str, vt: ValveType, initial_clearance_um: float
) -> tuple[float, float] | None:
    """Per-nozzle depth per cycle at level 6 at install, or None if symmetric. [m]"""
    if vt.wear.erosion != "per_nozzle":
        return None
    table = duty_table(state, type_id, vt)
    assert table is not None
    return table(_checked_install(table.clearances, initial_clearance_um))


def clearance_by_nozzle_um(
    state: ServiceState,
    type_id: str,
    vt: ValveType,
    initial_clearance_um: float,
    clearance_um: float,
) -> list[float] | None:
    """Both gaps at a mean clearance on the valve's wear path (per-nozzle types
    only, else None). [µm]"""
    depths = nozzle_depths(state, type_id, vt, initial_clearance_um)
    if depths is None:
        return None
    g1, g2 = duty.nozzle_gaps(clearance_um, initial_clearance_um, depths)
    return [float(g1), float(g2)]


def _checked_install(
    clearances: tuple[float, ...], initial_clearance_um: float
) -> float:
    x0 = initial_clearance_um * MICROMETRE
    lo, hi = clearances[0], clearances[-1]
    if not lo * (1 - 1e-12) <= x0 <= hi * (1 + 1e-12):
        msg = (
            f"{initial_clearance_um:g} µm is outside the range the wear model is "
            f"tabulated for with this type: {lo / MICROMETRE:g} to "
            f"{hi / MICROMETRE:g} µm"
        )
        raise UnprocessableInput(
            f"initial_clearance_um: {msg}",
            [field_error(["initial_clearance_um"], msg)],
        )
    return x0


def dynamic_rate6(state: ServiceState, type_id: str, vt: ValveType) -> float:
    """Level-6 dynamic erosion rate at the type's initial clearance. [kg m⁻² s⁻¹]"""
    data = state.types.derived(type_id, vt, "rate6", _compute_rate6)
    return float(data["rate_kg_m2_s"])


def depth_per_cycle(
    state: ServiceState, type_id: str, vt: ValveType, initial_clearance_um: float
) -> float:
    """Depth eroded per flight cycle at level 6 for a valve installed at the given
    clearance (``T_0 E_d / rho_e``). [m]

    The type's own initial clearance uses the simulated rate; another one reads the
    type's rate table (both computed once per type and persisted).
    """
    wear = vt.wear
    x0 = initial_clearance_um * MICROMETRE
    table_of_duty = duty_table(state, type_id, vt)
    if table_of_duty is not None:
        k1, k2 = table_of_duty(
            _checked_install(table_of_duty.clearances, x0 / MICROMETRE)
        )
        return 0.5 * (k1 + k2)
    if math.isclose(x0, vt.pilot.initial_clearance, rel_tol=1e-12):
        rate = dynamic_rate6(state, type_id, vt)
    else:
        data = state.types.derived(type_id, vt, "rate_table", _compute_rate_table)
        table = erosion.DynamicRateTable(
            tuple(data["clearances_m"]), tuple(data["rates_kg_m2_s"])
        )
        lo, hi = table.clearances[0], table.clearances[-1]
        if not lo * (1 - 1e-12) <= x0 <= hi * (1 + 1e-12):
            msg = (
                f"{initial_clearance_um:g} µm is outside the range the wear model is "
                f"tabulated for with this type: {lo / MICROMETRE:g} to "
                f"{hi / MICROMETRE:g} µm"
            )
            raise UnprocessableInput(
                f"initial_clearance_um: {msg}",
                [field_error(["initial_clearance_um"], msg)],
            )
        rate = float(table(x0))
    return wear.erosion_time_per_flight * rate / wear.eroded_density


def threshold_m(state: ServiceState, type_id: str, vt: ValveType) -> float:
    """The type's failure threshold. [m]"""
    return (
        float(threshold_of(state, type_id, vt)["threshold_clearance_um"]) * MICROMETRE
    )


def check_installable(
    state: ServiceState, type_id: str, vt: ValveType, initial_clearance_um: float
) -> None:
    """422 unless a valve of this type can be installed at this clearance."""
    depth_per_cycle(state, type_id, vt, initial_clearance_um)


# ----------------------------------------------------------------- valve answers
_INT_CAP = 2_000_000_000


def _cycles(value: float) -> int:
    if not math.isfinite(value):
        return _INT_CAP
    return int(min(max(math.floor(value), 0), _INT_CAP))


_VALVES = Valve.__table__
_POPULATIONS = TypePopulation.__table__
# The valve row and its type's population revision (fleet learning): answers are
# memoised per (valve revision, population revision).
_INSTALLATIONS = Installation.__table__
# the first failure report of the valve: a removal with a confirmed failure
_FAILURE_REPORT = (
    select(func.min(_INSTALLATIONS.c.flight_cycles_at_removal))
    .where(
        _INSTALLATIONS.c.valve_id == _VALVES.c.valve_id,
        _INSTALLATIONS.c.confirmed_failure.is_(True),
        _INSTALLATIONS.c.flight_cycles_at_removal.is_not(None),
    )
    .scalar_subquery()
)
_VALVE_ROWS = select(
    _VALVES,
    _FAILURE_REPORT.label("failure_report_flight_cycles"),
    func.coalesce(_POPULATIONS.c.revision, 0).label("population_revision"),
    _POPULATIONS.c.enabled.label("population_enabled"),
    _POPULATIONS.c.valves.label("population_valves"),
    _POPULATIONS.c.median.label("population_median"),
    _POPULATIONS.c.log_sigma.label("population_log_sigma"),
).select_from(
    _VALVES.outerjoin(_POPULATIONS, _POPULATIONS.c.type_id == _VALVES.c.valve_type)
)
_VALVE_BY_ID = _VALVE_ROWS.where(_VALVES.c.valve_id == bindparam("valve_id"))


@contextmanager
def _connection(state: ServiceState, session: Session | None) -> Iterator[Connection]:
    if session is not None:
        yield session.connection()
        return
    with state.db.engine.connect() as conn:
        yield conn


def _revisions(valve: Any) -> tuple[int, int]:
    """The memo key's revisions: the valve's and its type's population's."""
    return int(valve.revision), int(valve.population_revision)


def fleet_factor_of(pop: Any) -> tuple[float, float] | None:
    """As :func:`fleet_factor`, from a ``type_populations`` row."""
    return _switched(pop.enabled, pop.valves, pop.median, pop.log_sigma)


def fleet_factor(valve: Any) -> tuple[float, float] | None:
    """The type's fleet prior of the erosion-rate factor, ``(median, log_sigma)``,
    when its switch is on (the row of :func:`read_valve`); else None.

    A valve without measurements then erodes at ``median`` times the type's
    depth per cycle, with the Monte Carlo's factor spread ``log_sigma``
    (docs/model.md, fleet learning)."""
    if valve.population_median is None:
        return None
    return _switched(
        valve.population_enabled,
        valve.population_valves,
        valve.population_median,
        valve.population_log_sigma,
    )


def _switched(
    enabled: bool | None, valves: int, median: float, log_sigma: float
) -> tuple[float, float] | None:
    """``(median, log_sigma)`` when the switch is on, or unset and at least
    :data:`MIN_VALVES` valves inform the fit; else None."""
    if enabled is None:
        enabled = int(valves) >= MIN_VALVES
    return (float(median), float(log_sigma)) if enabled else None


def read_valve(conn: Connection, valve_id: str) -> Any:
    """The valve row (primary-key read through Core; 404 if unknown)."""
    row = conn.execute(_VALVE_BY_ID, {"valve_id": valve_id}).first()
    if row is None:
        raise ValveNotFound(
            f"Valve {valve_id!r} does not exist; register it with POST /valves."
        )
    return row


def read_valves(conn: Connection, valve_ids: list[str]) -> list[Any]:
    """The rows of :func:`read_valve` of many valves in order of id, in one
    read per :data:`app.services.records.CHUNK` ids (unknown ids left out)."""
    query = _VALVE_ROWS.where(
        _VALVES.c.valve_id.in_(bindparam("ids", expanding=True))
    ).order_by(_VALVES.c.valve_id)
    return [
        row
        for chunk in records_service.chunks(sorted(set(valve_ids)))
        for row in conn.execute(query, {"ids": list(chunk)})
    ]


def _load_records(conn: Connection, valve: Any) -> valve_history.ValveRecords:
    """The valve's samples (own and its systems'), installations and restarts."""
    return valve_history.load(conn, valve)


def _view(
    state: ServiceState,
    records: valve_history.ValveRecords,
    at_flight_cycles: int | None,
    as_known: bool,
) -> _History:
    vt = state.types.resolve(None, records.valve.valve_type)
    return records.view(
        at_flight_cycles,
        vt.pilot.initial_clearance / MICROMETRE,
        as_known=as_known,
    )


def _need_samples(valve_id: str) -> NoSamples:
    return NoSamples(
        f"Valve {valve_id!r} has no oil samples yet: post at least one sample "
        f"(POST /valves/{valve_id}/oil-samples or POST /oil-samples/batch) to "
        "estimate its wear.",
    )


def _as_of(h: _History, at_flight_cycles: int | None) -> int:
    if at_flight_cycles is None:
        return h.latest_counter
    install = h.valve.flight_cycles_at_install
    if at_flight_cycles < install:
        msg = f"{at_flight_cycles} is before the valve's installation at {install}"
        raise UnprocessableInput(
            f"at_flight_cycles: {msg}",
            [field_error(["query", "at_flight_cycles"], msg)],
        )
    return at_flight_cycles


LEDGER_MEMO_MAX = 500
"""Clearance answers with longer ledgers are not memoised (bounded memory)."""

LIFE_FIELDS = {"as_of_cycles": "at_flight_cycles", "cycles": "flight_cycles"}


def _engine_inputs(state: ServiceState, h: _History) -> tuple[ValveType, float, float]:
    valve = h.valve
    vt = state.types.resolve(None, valve.valve_type)
    th = threshold_m(state, valve.valve_type, vt)
    k = depth_per_cycle(state, valve.valve_type, vt, h.initial_clearance_um)
    return vt, th, k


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
    type_depths = nozzle_depths(state, type_id, vt, x0_um) or (k, k)
    starts = [d[0] for d in h.duties]
    per: list[tuple[tuple[float, float], float]] = []
    for _, registration, own in h.duties:
        if own is None or registration is None:
            per.append((type_depths, th))
            continue
        tables = aircraft_duty.tables(state, type_id, vt, own, registration)
        depths = tables.table(_checked_install(tables.table.clearances, x0_um))
        per.append((depths, th if tables.threshold_m is None else tables.threshold_m))
    c = aircraft_duty.stretch_index(starts, as_of)
    depths_c, th_c = per[c]
    k_c = 0.5 * (depths_c[0] + depths_c[1])
    involved = {j for j, _ in aircraft_duty.overlaps(h.install_cycles, as_of, starts)}
    if not h.cycles or all(per[j][0] == depths_c for j in involved):
        return aircraft_duty.ValveWear(k_c, 0.0, 0.0, None, depths_c, th_c, th_c - th)
    # Moved between duties: the exposure of each stretch (level-6-equivalent
    # cycles) from the ledger at the type's k, each row split over its stretches.
    with api_fields(LIFE_FIELDS, ("query",)):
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
        return clearance_by_nozzle_um(
            state, h.valve.valve_type, vt, h.initial_clearance_um, clearance_um
        )
    if vt.wear.erosion != "per_nozzle":
        return None
    return wear.gaps_um(h.initial_clearance_um, clearance_um, factor)


def monte_carlo_settings(
    state: ServiceState, type_id: str, vt: ValveType
) -> tuple[uncertainty.Uncertainty, ThresholdDistribution | None]:
    """The Monte Carlo settings of a type: the class reading of its preset family
    (``upper_bound`` for ``nfpsv-steel`` and types built on it, ``centred`` for
    ``nfpsv-paper``'s) and its threshold distribution, when one is stored."""
    root = state.types.root_preset(type_id)
    reading = CLASS_READING.get(root, "centred")
    return uncertainty.Uncertainty(class_reading=reading), state.types.distribution(
        type_id, vt
    )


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


CLASS_READING = {"nfpsv-paper": "centred", "nfpsv-steel": "upper_bound"}
"""How each preset family reads a class-only sample in the Monte Carlo: the paper
preset keeps k +- 0.5 (the paper's reading); the consistent preset reads a class
as an upper bound, the level in (k - 1, k]."""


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
    settings, distribution = monte_carlo_settings(state, h.valve.valve_type, vt)
    distribution = aircraft_duty.shifted(distribution, threshold_shift)
    if erosion_sigma_ln is not None:  # the type's fleet prior
        settings = dataclasses.replace(settings, erosion_sigma_ln=erosion_sigma_ln)
    with api_fields(LIFE_FIELDS, ("query",)):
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
    with api_fields(LIFE_FIELDS, ("query",)):
        return forecast_engine.remaining_life(
            vt, *_history_arrays(h), **_forecast_inputs(h, as_of, scenario, th, k)
        )


def _remaining_quantiles(q: Any) -> dict[str, int]:
    """The p05/p50/p95 fields of a Monte Carlo or a posterior."""
    return {
        "remaining_flight_cycles_p05": _cycles(q.remaining_p05),
        "remaining_flight_cycles_p50": _cycles(q.remaining_p50),
        "remaining_flight_cycles_p95": _cycles(q.remaining_p95),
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
    readings: list[measurement_service.Stored] | None = None,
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
        evidence = _evidence(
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
            valve = read_valve(conn, valve_id)
        hit = state.answers.get(_life_key(valve, tail))
        if hit is not None:
            return hit  # type: ignore[no-any-return]
    with _connection(state, session) as conn:
        valve = read_valve(conn, valve_id)
        key = _life_key(valve, tail)
        hit = state.answers.get(key)
        if hit is not None:
            return hit  # type: ignore[no-any-return]
        records = _load_records(conn, valve)
        evidence = _evidence(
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
    return ("remaining-life", valve.valve_id, *_revisions(valve), *tail)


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
    evidence: _Evidence,
    scenario: str,
    at_flight_cycles: int | None,
    as_known: bool,
    condition_on_survival: bool = True,
) -> tuple[dict[str, Any], tuple[float, ...] | None]:
    """:func:`remaining_life_entry` from the valve's records and readings,
    memoised under ``key``."""
    valve = records.valve
    valve_id = valve.valve_id
    h = _view(state, records, at_flight_cycles, as_known)
    if not h.cycles:
        raise _need_samples(valve_id)
    vt, th, k = _engine_inputs(state, h)
    as_of = _as_of(h, at_flight_cycles)
    wear = aircraft_wear(state, vt, h, k, th, as_of)
    if wear is not None:  # the aircraft's own duty
        k, th = wear.depth_per_cycle, wear.threshold_m
    shift = 0.0 if wear is None else wear.threshold_shift_m
    k_type = k  # the posterior's prior carries the fleet median itself
    fleet_prior = fleet_factor(valve)
    factor = 1.0 if fleet_prior is None else fleet_prior[0]
    if fleet_prior is not None:
        k *= fleet_prior[0]
    h_own, h = h, on_duty(h, wear, factor)
    surv = survival_of(state, records, h, as_of, condition_on_survival)
    post = _posterior(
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
        "clearance_by_nozzle_um": _gaps_on_duty(
            state, vt, h_own, wear, factor, det.clearance / MICROMETRE
        ),
        "threshold_clearance_um": th / MICROMETRE,
        "remaining_flight_cycles": _cycles(remaining),
        "predicted_failure_flight_cycles": _cycles(failure_at),
        **_remaining_quantiles(dist if post is None else post.posterior),
        "failed": bool(det.failed),
        "health": _health(det.health, det.clearance, h_own, h, th),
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
        point = _measured_point(post, as_of, th, k_type, det, scenario, h)
        point["clearance_by_nozzle_um"] = _gaps_on_duty(
            state, vt, h_own, wear, factor, point["clearance_um"]
        )
        point["health"] = _own_health(p.clearance_p50, h_own, th)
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


def _measured_point(
    post: measurement_service.ValvePosterior,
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
        "remaining_flight_cycles": 0 if failed else _cycles(left),
        "predicted_failure_flight_cycles": _cycles(failure_at),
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


_Known = tuple[measurement_service.ValvePosterior | None]
"""A memoised posterior, boxed (None is an answer too: no reading in range)."""


@dataclasses.dataclass(frozen=True, slots=True)
class _Evidence:
    """What a valve's posterior for one answer needs: its memo key and either
    the posterior memoised under it (``known``) or the valve's readings."""

    key: tuple[Any, ...]
    readings: list[measurement_service.Stored]
    known: _Known | None = None


def _evidence(
    state: ServiceState,
    conn: Connection | None,
    valve: Any,
    at_flight_cycles: int | None,
    as_known: bool,
    scenario: str,
    use_measurements: bool,
    readings: list[measurement_service.Stored] | None = None,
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
        *_revisions(valve),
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
        readings = measurement_service.load(conn, valve.valve_id)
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
) -> measurement_service.ValvePosterior | None:
    """The valve's posterior given its measurements (None without any in range
    in the answer's stretch: the oil-only answer stands), memoised under
    ``evidence.key`` (concurrent callers share one computation). ``valve``: the
    row of :func:`read_valve`, whose type's fleet prior (when on) is the factor
    prior; ``scenario``: the forecast (``hold`` or ``schedule``)."""
    if evidence.known is not None:
        return evidence.known[0]
    if not evidence.readings:
        return None  # no reading: nothing to memoise

    def compute() -> measurement_service.ValvePosterior | None:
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

    post: measurement_service.ValvePosterior | None = state.flights.run(
        evidence.key, compute
    )
    return post


def _assimilated(
    state: ServiceState,
    vt: ValveType,
    h: _History,
    records: valve_history.ValveRecords,
    readings: list[measurement_service.Stored],
    as_of: int,
    th: float,
    k: float,
    valve: Any,
    scenario: str,
    threshold_shift: float,
    survived_to: int | None = None,
) -> measurement_service.ValvePosterior | None:
    """The posterior of :func:`_posterior`, computed."""
    _settings, distribution = monte_carlo_settings(state, h.valve.valve_type, vt)
    distribution = aircraft_duty.shifted(distribution, threshold_shift)
    threshold: Any = th if distribution is None else distribution
    fleet_prior = None if valve is None else fleet_factor(valve)
    prior = (
        Prior()
        if fleet_prior is None
        else Prior(
            erosion_factor_median=fleet_prior[0],
            erosion_sigma_ln=fleet_prior[1],
            source="fleet",
        )
    )
    return measurement_service.posterior(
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
    answer = remaining_life(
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
    with _connection(state, session) as conn:
        valve = read_valve(conn, valve_id) if records is None else records.valve
        key = (
            "clearance",
            valve_id,
            *_revisions(valve),
            at_flight_cycles,
            as_known,
            use_measurements,
            condition_on_survival,
        )
        hit = None if ledger_arrays else state.answers.get(key)
        if hit is not None:
            return hit
        if records is None:
            records = _load_records(conn, valve)
        # the clearance's posterior is the one of the remaining life at "hold"
        evidence = _evidence(
            state,
            conn,
            valve,
            at_flight_cycles,
            as_known,
            "hold",
            use_measurements,
            condition=condition_on_survival,
        )
    h = _view(state, records, at_flight_cycles, as_known)
    if not h.cycles:
        raise _need_samples(valve_id)
    vt, th, k = _engine_inputs(state, h)
    as_of = _as_of(h, at_flight_cycles)
    wear = aircraft_wear(state, vt, h, k, th, as_of)
    if wear is not None:  # the aircraft's own duty
        k, th = wear.depth_per_cycle, wear.threshold_m
    shift = 0.0 if wear is None else wear.threshold_shift_m
    k_type = k  # the posterior's prior carries the fleet median itself
    fleet_prior = fleet_factor(valve)
    factor = 1.0 if fleet_prior is None else fleet_prior[0]
    if fleet_prior is not None:
        k *= fleet_prior[0]
    h_own, h = h, on_duty(h, wear, factor)
    with api_fields(LIFE_FIELDS, ("query",)):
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
    surv = survival_of(state, records, h, as_of, condition_on_survival)
    post = _posterior(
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
        spread = _distribution(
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
        health = _health(spread.deterministic.health, est.clearance, h_own, h, th)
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
        "clearance_by_nozzle_um": _gaps_on_duty(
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
        answer["clearance_by_nozzle_um"] = _gaps_on_duty(
            state, vt, h_own, wear, factor, clearance_um
        )
        answer["health"] = _own_health(p.clearance_p50, h_own, th)
        answer["clearance_p05_um"] = p.clearance_p05 / MICROMETRE
        answer["clearance_p50_um"] = clearance_um
        answer["clearance_p95_um"] = p.clearance_p95 / MICROMETRE
        answer["basis"] = {**post.basis(), "oil_only": oil_only}
        answer.update(post.flags())
    if not ledger_arrays and len(answer["ledger"]) <= LEDGER_MEMO_MAX:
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
    with _connection(state, session) as conn:
        return read_valve(conn, valve_id)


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
    with _connection(state, session) as conn:
        valve = read_valve(conn, valve_id)
        records = _load_records(conn, valve)
    vt = state.types.resolve(session, valve.valve_type)
    h = _view(state, records, None, False)
    start = float(h.initial_clearance_um)
    if not h.cycles:
        return vt, start, start, _gaps_on_duty(state, vt, h, None, 1.0, start)
    # The valve's one answer: the clearance of its remaining life at its latest
    # count (the posterior median given its measurements when it has any, the
    # oil history's otherwise), so that the simulated and frequency responses,
    # the pictures and the remaining life read the same clearance.
    answer = remaining_life(state, session, valve_id)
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
    with _connection(state, session) as conn:
        valve = read_valve(conn, valve_id)
    return state.types.resolve(session, valve.valve_type)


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
    pops = {r.type_id: r for r in session.execute(select(_POPULATIONS)).all()}
    for type_id, members in groups.items():
        try:
            vt = state.types.resolve(session, type_id)
            th = threshold_m(state, type_id, vt)
            ks = [
                depth_per_cycle(state, type_id, vt, v.initial_clearance_um)
                for v in members
            ]
            pop = pops.get(type_id)
            if pop is not None and fleet_factor_of(pop) is not None:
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
    single_rows = read_valves(session.connection(), [v.valve_id for v in singles])
    known = {r.valve_id: state.answers.get(_life_key(r, tail)) for r in single_rows}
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
                0 if failed else _cycles(float(res.remaining_flight_cycles_exact[i]))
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
                    "predicted_failure_flight_cycles": _cycles(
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
                or remaining_life_entry(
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
    from app.services import due

    spread = due.ranking_quantiles(state, scenario)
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


# --------------------------------------------------- the paper's pure calculators
def service_life(state: ServiceState, session: Session, body: Any) -> dict[str, Any]:
    """``POST /service-life``: eqs 25-27 (Table 4 with the defaults)."""
    vt = state.types.resolve(session, body.valve_type)
    session.close()
    rate6 = dynamic_rate6(state, body.valve_type, vt)
    if duty.uses_duty_model(vt):
        # the duty's mean-gap growth as the equivalent rate over T_0 (eq 25)
        k = depth_per_cycle(
            state, body.valve_type, vt, vt.pilot.initial_clearance / MICROMETRE
        )
        rate6 = k * vt.wear.eroded_density / vt.wear.erosion_time_per_flight
    if body.erosion_allowance_um == "model":
        allowance = threshold_m(state, body.valve_type, vt) - vt.pilot.initial_clearance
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
                "single_level_life_flight_cycles": _cycles(r.single_level_life),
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
