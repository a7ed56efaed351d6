"""The life pictures: a valve's remaining life (its failure distribution and
threshold band on the calendar), a type's erosion rate and the service-life
calculator's curves.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app import plots
from app.core.errors import AppError, NoSamples, UnprocessableInput, field_error
from app.pages import curves, plot_cache
from app.planning import forecast
from app.plots.data import (
    Calendar,
    ErosionRatePlot,
    FailureCdf,
    FanBefore,
    ForecastPath,
    RemainingLifePlot,
    ServiceLifeLevel,
    ServiceLifePlot,
)
from app.plots.formats import NO_SAMPLES, Format
from app.prognosis import answers, life, thresholds, wear
from app.prognosis import valves as valve_service
from app.prognosis.engine_errors import api_fields
from app.records.state import ServiceState
from app.records.type_registry import parameter_key
from engine import erosion
from engine.parameters import ValveType
from engine.units import MICROMETRE


def _failure_cdf(answer: dict[str, Any], grid: tuple[float, ...] | None) -> FailureCdf:
    """The answer's probability of failure against the remaining cycles: its
    posterior's quantile grid when it has one, else a line through its
    probability already failed and its p05, p50 and p95."""
    if grid is not None:
        q = np.maximum.accumulate(np.maximum(np.asarray(grid, dtype=np.float64), 0.0))
        levels = np.linspace(0.0, 1.0, q.size)
        keep = np.isfinite(q)
        return FailureCdf(
            [float(v) for v in q[keep]],
            [float(v) for v in levels[keep]],
            "posterior grid",
        )
    p05, p50, p95 = (
        float(answer[f"remaining_flight_cycles_{n}"]) for n in ("p05", "p50", "p95")
    )
    failed = float(answer["basis"].get("probability_failed", 0.0) or 0.0)
    xs = [0.0, p05, p50, p95, p95 + (p95 - p50)]
    ps = [min(failed, 0.05), 0.05, 0.5, 0.95, 1.0]
    return FailureCdf(xs, ps, "quantiles")


def _threshold_band(
    state: ServiceState, type_id: str, vt: ValveType, threshold_um: float
) -> tuple[float, float]:
    """The threshold distribution's p05 and p95 around the answer's threshold
    (its draws shifted by the answer's threshold minus their nominal; without
    stored draws, the Monte Carlo's normal spread). [µm]"""
    settings, distribution = thresholds.monte_carlo_settings(state, type_id, vt)
    if distribution is None:
        half = 1.6448536269514722 * settings.threshold_sigma / MICROMETRE
        return threshold_um - half, threshold_um + half
    draws = np.asarray(distribution.draws, dtype=np.float64).ravel() / MICROMETRE
    shift = threshold_um - float(distribution.nominal) / MICROMETRE
    lo, hi = np.quantile(draws, [0.05, 0.95])
    return float(lo + shift), float(hi + shift)


def remaining_life_image(
    state: ServiceState,
    session: Session,
    valve_id: str,
    fmt: Format,
    scenario: str = "hold",
) -> bytes:
    """The remaining-life picture: the probability of failure against the
    count (and dates), p05/p50/p95 and deterministic marked, today marked;
    below it the clearance forecast band against the threshold's distribution,
    which at the as-of count is the answer's clearance p05-p95."""
    valve = valve_service.load(session, valve_id)

    def render() -> bytes:
        vt = state.types.resolve(session, valve.valve_type)
        subject = plot_cache._subject(valve)
        try:
            rl, grid = life.remaining_life_entry(
                state, session, valve_id, scenario=scenario
            )
        except NoSamples as exc:
            session.close()
            threshold_um = float(
                curves._threshold(state, valve.valve_type, vt)["threshold_clearance_um"]
            )
            data = RemainingLifePlot(
                subject=subject,
                scenario=scenario,
                history=None,
                median=None,
                early=None,
                late=None,
                threshold_clearance_um=threshold_um,
                message=(
                    f"{NO_SAMPLES} for {subject}, so there is nothing to "
                    f"forecast. {exc.detail}"
                ),
            )
            return plots.remaining_life(data, fmt)
        cl = answers.clearance(state, session, valve_id)
        before_answer = cl_before = None
        if "inconsistent_with_history" in rl:  # measurements weigh it
            before_answer = life.remaining_life(
                state, session, valve_id, scenario=scenario, use_measurements=False
            )
            cl_before = answers.clearance(
                state, session, valve_id, use_measurements=False
            )
        before = None
        k_um = (
            wear.depth_per_cycle(
                state, valve.valve_type, vt, float(valve.initial_clearance_um)
            )
            / MICROMETRE
        )
        session.close()
        xs, ys = curves.clearance_curve(cl["initial_clearance_um"], cl["ledger"])
        as_of = float(rl["as_of_flight_cycles"])
        th = float(rl["threshold_clearance_um"])
        band_um = _threshold_band(state, valve.valve_type, vt, th)
        history = ForecastPath(xs, ys)
        failed = bool(rl.get("failed", False))
        x0 = float(cl["initial_clearance_um"])
        now_um = float(rl["clearance_um"])

        def path(start_um: float, remaining: float, factor: float = 1.0) -> Any:
            det = curves.forecast_path(
                scenario=scenario,
                as_of=as_of,
                clearance_um=min(start_um, th),
                threshold_um=th,
                last_sample=float(rl["basis"]["last_sample_flight_cycles"]),
                last_level=float(rl["basis"]["last_level"]),
                depth_per_cycle_um=k_um * factor,
            )
            return curves._stretched(det, as_of, remaining)

        def edge(start_um: float, until: float) -> ForecastPath:
            # a clearance quantile eroding at the factor its wear so far implies
            worn = now_um - x0
            factor = (start_um - x0) / worn if worn > 0 else 1.0
            det = curves.forecast_path(
                scenario=scenario,
                as_of=as_of,
                clearance_um=start_um,
                # beyond the picture's top: the edge runs to the horizon
                threshold_um=max(band_um[1], start_um) + 4.0 * (band_um[1] - x0),
                last_sample=float(rl["basis"]["last_sample_flight_cycles"]),
                last_level=float(rl["basis"]["last_level"]),
                depth_per_cycle_um=k_um * max(factor, 0.0),
            )
            return _until(det, until)

        median = clearance_band = None
        horizon = as_of + 1.15 * max(float(rl["remaining_flight_cycles_p95"]), 1.0)
        if not failed:
            median = path(now_um, float(rl["remaining_flight_cycles"]))
            clearance_band = (
                edge(float(cl["clearance_p05_um"]), horizon),
                edge(float(cl["clearance_p95_um"]), horizon),
            )
        else:
            median = ForecastPath([as_of], [now_um])
        if before_answer is not None and not failed:
            before = FanBefore(
                median=path(
                    float(before_answer["clearance_um"]),
                    float(before_answer["remaining_flight_cycles_p50"]),
                ),
                early=path(
                    float(cl_before["clearance_p95_um"]),
                    float(before_answer["remaining_flight_cycles_p05"]),
                ),
                late=path(
                    float(cl_before["clearance_p05_um"]),
                    float(before_answer["remaining_flight_cycles_p95"]),
                ),
                remaining_p05=float(before_answer["remaining_flight_cycles_p05"]),
                remaining_p50=float(before_answer["remaining_flight_cycles_p50"]),
                remaining_p95=float(before_answer["remaining_flight_cycles_p95"]),
            )
        calendar, today = _calendar(state, valve_id, scenario)
        data = RemainingLifePlot(
            subject=subject,
            scenario=scenario,
            history=history,
            median=median,
            early=None,
            late=None,
            threshold_clearance_um=th,
            as_of_flight_cycles=as_of,
            remaining_flight_cycles=int(rl["remaining_flight_cycles"]),
            remaining_p05=float(rl["remaining_flight_cycles_p05"]),
            remaining_p50=float(rl["remaining_flight_cycles_p50"]),
            remaining_p95=float(rl["remaining_flight_cycles_p95"]),
            failed=failed,
            before=before,
            failure_cdf=_failure_cdf(rl, grid),
            clearance_band=clearance_band,
            threshold_band_um=band_um,
            today_flight_cycles=today,
            calendar=calendar,
        )
        return plots.remaining_life(data, fmt)

    key = plot_cache._render_key(
        "life",
        valve,
        fmt,
        scenario,
        plot_cache._population_revision(session, valve),
        _today().isoformat(),
    )
    return plot_cache._cached_image(state, key, render)


def _today() -> Any:
    from datetime import UTC, datetime

    return datetime.now(UTC).date()


def _calendar(
    state: ServiceState, valve_id: str, scenario: str
) -> tuple[Calendar | None, float | None]:
    """The valve's dates at its aircraft's utilisation and today's count, as
    the due list dates it (None, None where the utilisation is not known)."""
    known = forecast.valve_utilisation(state, valve_id, scenario)
    if known is None:
        return None, None
    u, offset = known
    anchor = (
        u.window_end.date().toordinal()
        + (
            u.window_end
            - u.window_end.replace(hour=0, minute=0, second=0, microsecond=0)
        ).total_seconds()
        / 86400.0
    )
    cal = Calendar(
        float(anchor), float(u.anchor_flight_cycles + offset), u.cycles_per_day
    )
    return cal, float(u.cycles_at(_today()) + offset)


def _until(path: ForecastPath, until: float) -> ForecastPath:
    """``path`` cut at the count ``until`` (or ending where it ends)."""
    xs, ys = list(path.flight_cycles), list(path.clearance_um)
    out_x, out_y = [xs[0]], [ys[0]]
    for i in range(1, len(xs)):
        xa, ya, xb, yb = xs[i - 1], ys[i - 1], xs[i], ys[i]
        if xb >= until:
            t = (until - xa) / (xb - xa) if xb > xa else 0.0
            out_x.append(until)
            out_y.append(ya + t * (yb - ya))
            break
        out_x.append(xb)
        out_y.append(yb)
    return ForecastPath(out_x, out_y)


def erosion_rate_image(
    state: ServiceState, session: Session, type_id: str, fmt: Format
) -> bytes:
    """Erosion rate against nozzle-flapper distance for a valve type (Fig 11)."""
    vt = state.types.resolve(session, type_id)
    session.close()

    def render() -> bytes:
        threshold_um: float | None
        try:
            threshold_um = float(
                curves._threshold(state, type_id, vt)["threshold_clearance_um"]
            )
        except AppError:
            threshold_um = None  # a type whose threshold cannot be computed
        d = np.asarray(curves.EROSION_DISTANCES_UM) * MICROMETRE
        with api_fields({}):
            curve = erosion.erosion_curve(vt)
            rates = {
                lv: [float(r) for r in erosion.erosion_rate(vt, d, lv)]
                for lv in curves.EROSION_LEVELS
            }
        lo, hi = curves.EROSION_DISTANCES_UM[0], curves.EROSION_DISTANCES_UM[-1]
        anchors = [
            a / MICROMETRE for a in curve.distances if lo <= a / MICROMETRE <= hi
        ]
        data = ErosionRatePlot(
            subject=f"valve type {type_id} ({curve.source} curve)",
            distance_um=curves.EROSION_DISTANCES_UM,
            rates_by_level=rates,
            initial_clearance_um=vt.pilot.initial_clearance / MICROMETRE,
            threshold_clearance_um=threshold_um,
            anchors_um=anchors,
        )
        return plots.erosion_rate(data, fmt)

    key = ("type", "erosion", type_id, parameter_key(vt), fmt)
    result: bytes = plot_cache._per_type(key, render)
    return result


def service_life_image(
    state: ServiceState, session: Session, body: Any, fmt: Format
) -> bytes:
    """The paper's Table 4 (or the same calculator with other inputs) as a chart.

    ``body`` is a :class:`app.schemas.life.ServiceLifeRequest`.
    """
    vt = state.types.resolve(session, body.valve_type)
    key = (
        "type",
        "service-life",
        body.valve_type,
        parameter_key(vt),
        body.start_level,
        body.flights_per_maintenance,
        body.maintenances_per_level,
        body.erosion_allowance_um,
        fmt,
    )

    def render() -> bytes:
        answer = life.service_life(state, session, body)
        levels = [
            ServiceLifeLevel(
                level=float(r["level"]),
                flight_cycles=float(r["flight_cycles"]),
                erosion_um=float(r["erosion_um"]),
                single_level_life_flight_cycles=float(
                    r["single_level_life_flight_cycles"]
                ),
            )
            for r in answer["levels"]
            if r["flight_cycles"] > 0
        ]
        if not levels:
            raise UnprocessableInput(
                "The calculator spent no flight cycles at any level for these inputs.",
                [field_error(["query"], "nothing to plot")],
            )
        data = ServiceLifePlot(
            subject=(
                f"valve type {body.valve_type}, start level {body.start_level}, "
                f"M = {body.flights_per_maintenance}, "
                f"n_i = {body.maintenances_per_level}"
            ),
            initial_clearance_um=vt.pilot.initial_clearance / MICROMETRE,
            erosion_allowance_um=float(answer["erosion_allowance_um"]),
            levels=levels,
            service_life_flight_cycles=int(answer["service_life_flight_cycles"]),
            flights_per_maintenance=float(body.flights_per_maintenance),
            threshold_clearance_um=wear.threshold_m(state, body.valve_type, vt)
            / MICROMETRE,
        )
        return plots.service_life(data, fmt)

    result: bytes = plot_cache._per_type(key, render)
    return result
