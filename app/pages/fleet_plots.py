"""Pictures of measurements and fleet learning: their data, from the answers.

- :func:`measurement_clearance`: a measurement mapped to the clearance it
  indicates, with its 90 % interval: a teardown clearance is its value ± 1.645
  sigma; a bench or BITE reading is inverted through the type's measurement
  table (nominal type): the clearances of the table's grid (refined to 0.05 µm)
  at which the reading lies within 1.645 of its combined sd (the reading's sigma
  and the table's unit-to-unit model error at that clearance); the point is the
  clearance of the smallest standardised distance. A reading the model cannot
  give anywhere (outside its range) is not drawn;
- :func:`posterior_band`: the clearance history given the measurements, as an
  illustration of the reported quantiles: the oil-only curve's erosion
  ``x_det(t) - x0`` scaled so that the band passes through the posterior's
  p05/p50/p95 clearance at the as-of count, from the initial clearance given
  (the engine's posterior is of the present; the scaling is exact in paper mode
  when the factor is the only latent, and the band collapses at install, where
  the initial clearance's ±1 µm is not drawn);
- :func:`erosion_factor_image`: the type's population chart, cached per
  population revision.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app import plots
from app.core.errors import AppError
from app.models import FactorEvidenceRow
from app.plots.data import ErosionFactorPlot, MeasurementPoint, PosteriorBand
from app.plots.formats import Format
from app.prognosis import measurement_table
from app.records import measurement_rows, population
from app.records.state import ServiceState
from engine.exceptions import InputRangeError
from engine.measurements import MeasurementTable
from engine.units import MICROMETRE

_Z90 = 1.6448536269514722


def measurement_clearance(
    table: MeasurementTable | None,
    kind: str,
    value: float,
    sigma: float,
    *,
    current_ma: float | None = None,
    supply_pressure_mpa: float | None = None,
) -> tuple[float, float, float] | None:
    """The clearance a measurement indicates and its 90 % interval. [µm]

    Parameters
    ----------
    table : MeasurementTable or None
        The type's measurement models (None: only ``clearance_um`` maps).
    kind : str
        The measurement's kind.
    value, sigma : float
        Reading and its standard deviation (kind's unit).
    current_ma, supply_pressure_mpa : float or None
        Its conditions.

    Returns
    -------
    tuple of float or None
        ``(clearance, p05, p95)`` in µm, or None when it cannot be mapped (no
        table, or the reading is outside what the model gives).
    """
    if kind == "clearance_um":
        return value, value - _Z90 * sigma, value + _Z90 * sigma
    if table is None:
        return None
    try:
        obs = table.observable(
            kind, current_ma=current_ma, supply_pressure_mpa=supply_pressure_mpa
        )
    except InputRangeError:
        return None
    if obs is None:
        return None
    grid = np.asarray(table.clearances, dtype=np.float64)
    fine = np.arange(grid[0], grid[-1] + 1e-12, 0.05 * MICROMETRE)
    pred = np.interp(fine, grid, obs.nominal)
    err = np.interp(fine, grid, obs.model_error)
    z = np.abs(pred - value) / np.sqrt(sigma * sigma + err * err)
    inside = z <= _Z90
    if not inside.any():
        return None
    best = float(fine[int(np.argmin(z))]) / MICROMETRE
    xs = fine[inside] / MICROMETRE
    return best, float(xs.min()), float(xs.max())


def posterior_band(
    flight_cycles: Sequence[float],
    clearance_um: Sequence[float],
    *,
    initial_clearance_um: float,
    posterior_initial_um: float,
    p05_um: float,
    p50_um: float,
    p95_um: float,
    prior: str,
) -> PosteriorBand | None:
    """The clearance band given the measurements along the oil-only curve.

    Parameters
    ----------
    flight_cycles, clearance_um : sequence of float
        The oil-only clearance curve, install to the as-of count. [flight
        cycles], [µm]
    initial_clearance_um : float
        The stated initial clearance of that curve. [µm]
    posterior_initial_um : float
        The posterior median of the initial clearance. [µm]
    p05_um, p50_um, p95_um : float
        The posterior clearance quantiles at the curve's last count. [µm]
    prior : str
        The factor prior used.

    Returns
    -------
    PosteriorBand or None
        The band, or None for a curve without erosion.
    """
    ys = np.asarray(clearance_um, dtype=np.float64)
    if ys.size < 2:
        return None
    eroded = ys - float(initial_clearance_um)
    total = float(eroded[-1])
    if not total > 0.0:
        return None
    x0 = float(posterior_initial_um)
    frac = eroded / total

    def edge(q_um: float) -> list[float]:
        out: list[float] = (x0 + frac * (q_um - x0)).tolist()
        return out

    return PosteriorBand(
        flight_cycles=list(flight_cycles),
        p05_um=edge(p05_um),
        p50_um=edge(p50_um),
        p95_um=edge(p95_um),
        prior=prior,
    )


def erosion_factor_image(
    state: ServiceState, session: Session, type_id: str, fmt: Format
) -> bytes:
    """``GET /valve-types/{type_id}/plots/erosion-factor``."""
    answer = population.population_public(session, type_id)
    # the population revision comes from the database: grows with every refit
    key = ("erosion-factor-image", type_id, answer["revision"], fmt)
    hit: bytes | None = state.answers.get(key)
    if hit is not None:
        session.close()
        return hit
    table = FactorEvidenceRow.__table__
    rows = session.execute(
        select(table.c.mean, table.c.sd)
        .where(
            table.c.valve_type == type_id,
            (~table.c.removed_for_cause) | table.c.confirmed_failure,
        )
        .order_by(table.c.valve_id)
    ).all()
    session.close()
    data = ErosionFactorPlot(
        subject=f"valve type {type_id}",
        median=float(answer["median"]),
        log_sigma=float(answer["log_sigma"]),
        median_p05=float(answer["median_p05"]),
        median_p95=float(answer["median_p95"]),
        default_median=float(answer["default_median"]),
        default_log_sigma=float(answer["default_log_sigma"]),
        valve_means=[float(r.mean) for r in rows if math.isfinite(r.mean)],
        valve_sds=[float(r.sd) for r in rows if math.isfinite(r.mean)],
        valves=int(answer["valves"]),
        measurements=int(answer["measurements"]),
        enabled=bool(answer["enabled"]),
    )
    image: bytes = plots.erosion_factor(data, fmt)
    state.answers.put(key, image)
    return image


def measurement_points(
    state: ServiceState,
    session: Session,
    valve_id: str,
    type_id: str,
    vt: Any,
    answer: dict[str, Any],
    span: tuple[float, float],
) -> list[MeasurementPoint]:
    """The valve's measurements (not voided) in the drawn stretch ``span``,
    mapped to clearance, flagged as the answer flags them."""
    listed = measurement_rows.list_for_valve(session, valve_id)["data"]
    rows = [
        m
        for m in listed
        if not m.get("voided") and span[0] <= float(m["flight_cycles"]) <= span[1]
    ]
    if not rows:
        return []
    table = None
    if any(m["kind"] != "clearance_um" for m in rows):
        try:
            table = measurement_table.table_of(state, type_id, vt)
        except AppError:
            table = None  # no tables for this type: only teardowns are drawn
    flagged = set(answer.get("inconsistent_measurements") or ())
    out = []
    for m in rows:
        cond = m.get("conditions") or {}
        mapped = measurement_clearance(
            table,
            m["kind"],
            float(m["value"]),
            float(m["sigma"]),
            current_ma=cond.get("current_ma"),
            supply_pressure_mpa=cond.get("supply_pressure_mpa"),
        )
        if mapped is None:
            continue
        out.append(
            MeasurementPoint(
                measurement_id=str(m["measurement_id"]),
                kind=str(m["kind"]),
                flight_cycles=float(m["flight_cycles"]),
                clearance_um=mapped[0],
                clearance_p05_um=mapped[1],
                clearance_p95_um=mapped[2],
                inconsistent=m["measurement_id"] in flagged,
            )
        )
    return out


def band_of(
    answer: dict[str, Any], xs: Sequence[float], ys: Sequence[float]
) -> PosteriorBand | None:
    """The posterior band of a clearance answer weighed by measurements (None
    for an oil-only answer)."""
    basis = answer.get("basis")
    if not basis or basis.get("measurements") is None:
        return None
    x0 = float(answer["initial_clearance_um"])
    return posterior_band(
        xs,
        ys,
        initial_clearance_um=x0,
        posterior_initial_um=x0,
        p05_um=float(answer["clearance_p05_um"]),
        p50_um=float(answer["clearance_p50_um"]),
        p95_um=float(answer["clearance_p95_um"]),
        prior=str(basis.get("prior") or "default"),
    )
