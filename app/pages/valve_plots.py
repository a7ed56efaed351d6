"""A valve's pictures: gather each plot's data from the answers, render it with
:mod:`app.plots` (the step and pressure-current responses, the clearance, the
frequency response), cached per valve revision (:mod:`app.pages.plot_cache`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy.orm import Session

from app import plots
from app.core.errors import NoSamples, UnprocessableInput
from app.models import Valve
from app.pages import curves, fleet_plots, plot_cache
from app.plots.data import (
    BodeCurve,
    ClearancePlot,
    FrequencyResponsePlot,
    PressureCurrentPlot,
    SampleSeries,
    StepResponsePlot,
)
from app.plots.formats import Format
from app.prognosis import answers, frequency, inputs, wear
from app.prognosis import valves as valve_service
from app.records import valve_history
from app.records.state import ServiceState
from engine import duty as engine_duty
from engine.units import MEGAPASCAL

_NO_SAMPLES_NOTE = (
    "No oil samples yet: shown at its installed clearance (no wear known)"
)


def _beyond_model(now_um: float, exc: UnprocessableInput) -> str:
    """The note when the valve's clearance cannot be simulated (worn far past
    its threshold, beyond the model's range): only the new valve is drawn."""
    return f"Not simulated at {now_um:.2f} µm: {exc.detail.split(': ', 1)[-1]}"


def _new_and_now(
    state: ServiceState,
    session: Session,
    valve: Valve,
    draw: Callable[[str, bool, float, list[float] | None], plot_cache._T],
) -> tuple[plot_cache._T, plot_cache._T | None, str | None]:
    """The new valve's trace and, when the valve has samples, its trace now.

    ``draw(label, is_new, clearance_um, gaps_um)`` computes one trace (``gaps_um``:
    a per-nozzle valve's two gaps now, else None). The session is closed
    once the reads are done (the simulations need none). Without samples, or at a
    clearance beyond the model's range, there is no trace now and a note says why.
    """
    has = plot_cache._has_samples(session, valve.valve_id)
    _, now_um, gaps = answers.current_gaps(state, session, valve.valve_id)
    session.close()
    initial = float(valve.initial_clearance_um)
    new = draw(f"new, {initial:.2f} µm", True, initial, None)
    if not has:
        return new, None, _NO_SAMPLES_NOTE
    label = f"now, {now_um:.2f} µm"
    if gaps is not None:
        label += f" (gaps {gaps[0]:.2f} / {gaps[1]:.2f})"
    try:
        return new, draw(label, False, now_um, gaps), None
    except UnprocessableInput as exc:
        return new, None, _beyond_model(now_um, exc)


# ------------------------------------------------------------------ the plots
def step_response_image(
    state: ServiceState, session: Session, valve_id: str, fmt: Format
) -> bytes:
    """The valve's pulse response now against the new valve's (Figs 3, 12, 17)."""
    valve = valve_service.load(session, valve_id)

    def render() -> bytes:
        vt = state.types.resolve(session, valve.valve_type)
        threshold = curves._threshold(state, valve.valve_type, vt)
        new, now, note = _new_and_now(
            state,
            session,
            valve,
            lambda label, is_new, um, gaps: curves._trace(
                label,
                curves._new_step(state, vt, um)
                if is_new
                else curves._step(state, vt, um, gaps),
            ),
        )
        data = StepResponsePlot(
            subject=plot_cache._subject(valve),
            now=now,
            new=new,
            desired_pressure_mpa=vt.supply.rated_pressure / MEGAPASCAL,
            error_band_pct=curves._error_band_pct(threshold),
            pulse_width_s=curves.PULSE_WIDTH_S,
            current_ma=curves.PULSE_CURRENT_MA,
            note=note,
        )
        return plots.step_response(data, fmt)

    return plot_cache._cached_image(
        state, plot_cache._render_key("step", valve, fmt), render
    )


def pressure_current_image(
    state: ServiceState, session: Session, valve_id: str, fmt: Format
) -> bytes:
    """The valve's static pressure-current curve (Fig 4), the new one dotted."""
    valve = valve_service.load(session, valve_id)

    def render() -> bytes:
        vt = state.types.resolve(session, valve.valve_type)
        ref, curve, note = _new_and_now(
            state,
            session,
            valve,
            lambda label, is_new, um, gaps: curves._curve(
                label,
                curves._new_static(state, vt, um)
                if is_new
                else curves._static(state, vt, um, gaps),
            ),
        )
        data = PressureCurrentPlot(
            subject=plot_cache._subject(valve),
            curve=curve,
            reference=ref,
            note=note,
        )
        return plots.pressure_current(data, fmt)

    return plot_cache._cached_image(
        state, plot_cache._render_key("static", valve, fmt), render
    )


def _curve_arrays(
    initial_clearance_um: float, ledger: dict[str, NDArray[np.float64]]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`clearance_curve` of a ledger given as columns (the clearance
    answer's ``ledger_arrays``): a long one in one vectorised pass."""
    ends = ledger["to_flight_cycles"]
    n = int(ends.size)
    if n == 0:
        return np.empty(0), np.empty(0)
    if n <= curves.MAX_CURVE_INTERVALS:
        names = tuple(ledger)
        rows = [
            dict(zip(names, values, strict=True))
            for values in zip(*(ledger[k].tolist() for k in names), strict=True)
        ]
        xs, ys = curves.clearance_curve(initial_clearance_um, rows)
        return np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    xs = np.empty(n + 1)
    xs[0] = ledger["from_flight_cycles"][0]
    xs[1:] = ends
    ys = np.empty(n + 1)
    ys[0] = 0.0
    np.cumsum(ledger["erosion_um"], out=ys[1:])
    ys += float(initial_clearance_um)
    return xs, ys


def _sample_series(
    records: valve_history.ValveRecords,
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
) -> SampleSeries:
    """The samples on the drawn stretch (from the records the clearance answer
    read: the valve's own and its systems' while installed), each at the
    curve's clearance at its count (one vectorised interpolation)."""
    cycles = np.asarray(records.cycles, dtype=np.float64)
    levels = np.asarray(records.levels, dtype=np.float64)
    if xs.size:
        on = (cycles >= xs[0]) & (cycles <= xs[-1])
        cycles, levels = cycles[on], levels[on]
        at = np.interp(cycles, xs, ys)
    else:
        at = np.full(cycles.shape, math.nan)
    return SampleSeries(flight_cycles=cycles, clearance_um=at, level=levels)


def _read_records(session: Session, valve_id: str) -> valve_history.ValveRecords:
    """The valve's records, read once for the answer and the markers."""
    conn = session.connection()
    return valve_history.load(conn, inputs.read_valve(conn, valve_id))


def clearance_image(
    state: ServiceState, session: Session, valve_id: str, fmt: Format
) -> bytes:
    """Clearance history with each oil sample marked and the threshold line.

    Linear in the samples: the records are read once (the clearance answer and
    the markers share them), the curve and the markers are arrays, and the
    chart draws a long curve through its per-pixel envelope.
    """
    valve = valve_service.load(session, valve_id)

    def render() -> bytes:
        vt = state.types.resolve(session, valve.valve_type)
        threshold_um = float(
            curves._threshold(state, valve.valve_type, vt)["threshold_clearance_um"]
        )
        records = _read_records(session, valve_id)
        try:
            answer = answers.clearance(
                state, session, valve_id, records=records, ledger_arrays=True
            )
        except NoSamples:  # none yet, or every one voided
            session.close()
            data = ClearancePlot(
                subject=plot_cache._subject(valve),
                flight_cycles=[],
                clearance_um=[],
                samples=[],
                threshold_clearance_um=threshold_um,
                initial_clearance_um=float(valve.initial_clearance_um),
            )
            return plots.clearance(data, fmt)
        ledger = answer["ledger"]  # columns (ledger_arrays)
        span = (
            (
                float(ledger["from_flight_cycles"][0]),
                float(ledger["to_flight_cycles"][-1]),
            )
            if len(ledger["from_flight_cycles"])
            else (0.0, -1.0)
        )
        measured = fleet_plots.measurement_points(
            state, session, valve_id, valve.valve_type, vt, answer, span
        )
        session.close()
        x0 = float(answer["initial_clearance_um"])
        xs, ys = _curve_arrays(x0, answer["ledger"])
        if not xs.size:  # no interval yet (every sample at one count): one point
            xs = np.array([float(answer["as_of_flight_cycles"])])
            ys = np.array([x0])
        points = _sample_series(records, xs, ys)
        gap_1: NDArray[np.float64] | None = None
        gap_2: NDArray[np.float64] | None = None
        if answer.get("clearance_by_nozzle_um") is not None:
            depths = wear.nozzle_depths(state, valve.valve_type, vt, x0)
            grown = [g - x0 for g in answer["clearance_by_nozzle_um"]]
            if records.duties and min(grown) > 0.0:
                # on an aircraft with its own duty: the gaps' ratio of the answer
                depths = (grown[0], grown[1])
            if depths is not None:
                gap_1, gap_2 = engine_duty.nozzle_gaps(ys, x0, depths)
        data = ClearancePlot(
            subject=plot_cache._subject(valve),
            flight_cycles=xs,
            clearance_um=ys,
            samples=points,
            threshold_clearance_um=float(answer["threshold_clearance_um"]),
            initial_clearance_um=x0,
            as_of_flight_cycles=float(answer["as_of_flight_cycles"]),
            clearance_p05_um=float(answer["clearance_p05_um"]),
            clearance_p95_um=float(answer["clearance_p95_um"]),
            gap_1_um=gap_1,
            gap_2_um=gap_2,
            measurements=measured,
            posterior=fleet_plots.band_of(answer, xs, ys),
        )
        return plots.clearance(data, fmt)

    key = plot_cache._render_key(
        "clearance", valve, fmt, plot_cache._population_revision(session, valve)
    )
    return plot_cache._cached_image(state, key, render)


def _bode(label: str, trace: dict[str, Any]) -> BodeCurve:
    return BodeCurve(
        label=label,
        clearance_um=float(trace["clearance_um"]),
        gain_db=list(trace["gain_db"]),
        phase_deg=list(trace["phase_deg"]),
        bandwidth_hz=trace["bandwidth_hz"],
        phase_90_hz=trace["phase_90_hz"],
    )


def frequency_response_image(
    state: ServiceState, session: Session, valve_id: str, fmt: Format
) -> bytes:
    """Bode plot at the valve's clearance beside new (from the type's table)."""
    valve = valve_service.load(session, valve_id)

    def render() -> bytes:
        has = plot_cache._has_samples(session, valve_id)
        note = None if has else _NO_SAMPLES_NOTE
        try:
            answer = frequency.valve_frequency_response(state, session, valve_id)
        except UnprocessableInput as exc:
            # worn beyond the tabulated range: the new valve only, and why
            answer = frequency.new_only(state, session, valve_id)
            note = exc.detail
            has = False
        session.close()
        new = answer["new"]
        now = answer["now"]
        data = FrequencyResponsePlot(
            subject=plot_cache._subject(valve),
            frequencies_hz=answer["frequencies_hz"],
            now=_bode(f"now, {now['clearance_um']:.2f} µm", now) if has else None,
            new=_bode(f"new, {new['clearance_um']:.2f} µm", new),
            bias_ma=float(answer["bias_ma"]),
            amplitude_ma=float(answer["amplitude_ma"]),
            note=note,
        )
        return plots.frequency_response(data, fmt)

    return plot_cache._cached_image(
        state, plot_cache._render_key("frequency", valve, fmt), render
    )
