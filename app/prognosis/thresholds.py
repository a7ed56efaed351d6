"""A valve type's threshold, its criteria, its Monte Carlo settings and the
tables built from them.

The eq 24 threshold clearance of a type (memoised per parameter set), the
erosion-rate table at the reference current, the duty tables and the class
reading and threshold distribution its Monte Carlo uses, each read back from
the shared store or computed by :mod:`engine` once.
"""

from __future__ import annotations

import math
from typing import Any

from sqlalchemy.orm import Session

from app.core.errors import (
    UnprocessableInput,
    field_error,
)
from app.prognosis import measurement_table
from app.prognosis import threshold_distribution as threshold_published
from app.prognosis.engine_errors import api_fields
from app.records import type_progress
from app.records.state import ServiceState
from app.records.type_registry import DISTRIBUTION, parameter_key
from engine import duty, erosion, uncertainty
from engine import threshold as engine_threshold
from engine import threshold_distribution as engine_td
from engine.exceptions import InputRangeError, IntegrationError
from engine.parameters import ValveType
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
    n_measurement_units: int | None = measurement_table.TABLE_UNITS,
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
        out[measurement_table.TABLE] = measurement_table.compute_table(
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


CLASS_READING = {"nfpsv-paper": "centred", "nfpsv-steel": "upper_bound"}
"""How each preset family reads a class-only sample in the Monte Carlo: the paper
preset keeps k +- 0.5 (the paper's reading); the consistent preset reads a class
as an upper bound, the level in (k - 1, k]."""
