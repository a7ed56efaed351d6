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

import math
from typing import Any

from sqlalchemy.orm import Session

from app.core.errors import UnprocessableInput, field_error
from app.services.engine_errors import api_fields
from app.services.state import ServiceState
from engine import threshold as engine_threshold
from engine.exceptions import InputRangeError, IntegrationError
from engine.parameters import ValveType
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
    }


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
    return {"type_id": type_id, **data}
