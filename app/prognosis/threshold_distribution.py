"""A valve type's threshold distribution as published: its summary and picture.

``GET /valve-types/{type_id}/threshold`` carries ``distribution`` (quantiles
p01-p99, mean, sd, governing shares, the type's acceptance test and its yield);
``GET /valve-types/{type_id}/plots/threshold`` draws it. The distribution is the
type's stored one (:meth:`app.records.type_registry.TypeRegistry.distribution`):
eq 24 over calibration and the units that pass the acceptance test
(``engine.threshold_distribution``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.plots.formats import Format
from app.records.state import ServiceState
from app.records.type_registry import parameter_key
from engine.acceptance import acceptance_limits
from engine.parameters import ValveType
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MEGAPASCAL, MICROMETRE, MILLIAMPERE, MILLISECOND

QUANTILES = (0.01, 0.05, 0.10, 0.25, 0.50, 0.75, 0.90, 0.95, 0.99)
"""Probability levels of the published quantiles (``p01`` ... ``p99``)."""

_LPM = 1e-3 / 60.0  # m³/s in one L/min


def _scaled(value: float | None, unit: float) -> float | None:
    return None if value is None else value / unit


def acceptance_public(
    vt: ValveType, dist: ThresholdDistribution | None
) -> dict[str, Any]:
    """The type's acceptance test in API units, with the yield of its units."""
    lim = acceptance_limits(vt)
    return {
        "tested": vt.acceptance.tested,
        "at_clearance_um": vt.pilot.initial_clearance / MICROMETRE,
        "brake_pressure_min_mpa": _scaled(lim["brake_pressure_min"], MEGAPASCAL),
        "at_current_ma": vt.supply.rated_current / MILLIAMPERE,
        "rise_time_min_ms": _scaled(lim["rise_time_min"], MILLISECOND),
        "rise_time_max_ms": _scaled(lim["rise_time_max"], MILLISECOND),
        "regulation_time_max_ms": _scaled(lim["regulation_time_max"], MILLISECOND),
        "dead_zone_max_ma": _scaled(lim["dead_zone_max"], MILLIAMPERE),
        "quiescent_flow_min_lpm": _scaled(lim["quiescent_flow_min"], _LPM),
        "quiescent_flow_max_lpm": _scaled(lim["quiescent_flow_max"], _LPM),
        "acceptance_yield": None if dist is None else dist.acceptance_yield,
        "units_screened": 0 if dist is None else dist.screened,
        "calibration_draws_dropped": 0 if dist is None else dist.rows_dropped,
    }


def summary(vt: ValveType, dist: ThresholdDistribution | None) -> dict[str, Any] | None:
    """The ``distribution`` field of the threshold answer (None: none stored yet,
    e.g. while the type's tables are computed)."""
    if dist is None:
        return None
    d = dist.draws.ravel() / MICROMETRE
    q = np.quantile(d, QUANTILES)
    return {
        "draws": int(d.size),
        "quantiles_um": {
            f"p{round(100 * p):02d}": float(v)
            for p, v in zip(QUANTILES, q, strict=True)
        },
        "mean_um": float(d.mean()),
        "sd_um": float(d.std(ddof=1)) if d.size > 1 else 0.0,
        "governing_shares": dist.governing_shares(),
        "acceptance": acceptance_public(vt, dist),
    }


def image(state: ServiceState, session: Session, type_id: str, fmt: Format) -> bytes:
    """``GET /valve-types/{type_id}/plots/threshold``."""
    # (matplotlib loads with the chart module, on the first render)
    from app.plots.threshold import ThresholdPlot, threshold_distribution

    vt = state.types.resolve(session, type_id)
    session.close()
    dist = state.types.distribution(type_id, vt)
    key = ("threshold-image", parameter_key(vt), dist is None, fmt)
    hit: bytes | None = state.answers.get(key)
    if hit is not None:
        return hit
    data = None
    if dist is not None:
        s = summary(vt, dist)
        assert s is not None
        data = ThresholdPlot(
            subject=f"valve type {type_id}",
            draws_um=(dist.draws.ravel() / MICROMETRE).tolist(),
            nominal_um=dist.nominal / MICROMETRE,
            initial_clearance_um=vt.pilot.initial_clearance / MICROMETRE,
            quantiles_um=s["quantiles_um"],
            acceptance_yield=dist.acceptance_yield,
        )
    out: bytes = threshold_distribution(data, fmt)
    state.answers.put(key, out)
    return out
