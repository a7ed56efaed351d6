"""Pictures: gather each plot's data from the services, render it with :mod:`app.plots`.

Every number drawn is one the JSON API also answers: the clearance and ledger of
``GET /valves/{valve_id}/clearance``, the quantiles of ``.../remaining-life``, the
simulations of ``.../simulated-response`` and ``POST /simulations/*``, the
calculator of ``POST /service-life``. This module only adds the arithmetic that
turns those answers into curves:

- the clearance *between* ledger entries, from the ledger's own erosion: with the
  level linear in cycles over an interval of ``N`` cycles from level ``a`` to
  ``b``, the erosion after ``n`` cycles is ``E * n*phi(a, l(n)) / (N*phi(a, b))``
  with ``phi(a, b) = (2^b - 2^a)/((b - a) ln 2)`` (model.md sec 7), so the curve
  passes exactly through every ledger point;
- the forecast path: the clearance grows by ``k 2^(l-6)`` per cycle at the
  scenario's level ``l`` (``hold``: the last level; ``schedule``: one level worse
  every ``M n_i`` cycles from the last sample, as the engine's scenario), ``k``
  the type's depth per cycle at level 6. The deterministic path reaches the
  threshold at the API's ``predicted_failure_flight_cycles``. The fan's edges and
  median are that path stretched in cycles so that it reaches the threshold at
  the p05, p50 and p95 remaining life, the band's edges starting from today's
  clearance p95 and p05: an illustration of the reported quantiles, not
  individual Monte Carlo draws.

Caches: what depends only on a valve type and a clearance (the new valve's pulse
response and static curve, the erosion-rate curve) is kept per parameter set;
a rendered valve plot is kept per ``(valve_id, revision)``, which grows with every
change to the valve or its samples, so a cached picture is never stale.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Callable, Hashable, Sequence
from typing import Any, TypeVar
from urllib.parse import quote

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from app import plots
from app.core.errors import AppError, NoSamples, UnprocessableInput, field_error
from app.models import OilSample, Valve
from app.pages import fleet_plots
from app.planning import forecast, ranking
from app.plots.data import (
    BodeCurve,
    Calendar,
    ClearancePlot,
    ErosionRatePlot,
    FailureCdf,
    FanBefore,
    ForecastPath,
    FrequencyResponsePlot,
    PressureCurrentPlot,
    PressureCurve,
    RemainingLifePlot,
    SampleSeries,
    ServiceLifeLevel,
    ServiceLifePlot,
    StepResponsePlot,
    StepTrace,
)
from app.plots.formats import NO_SAMPLES, Format
from app.prognosis import answers, frequency, inputs, life, simulation, thresholds, wear
from app.prognosis import valves as valve_service
from app.prognosis.engine_errors import api_fields
from app.records import measurement_rows, population, samples, valve_history
from app.records.state import LRU, ServiceState
from app.records.valve_types import parameter_key
from engine import duty as engine_duty
from engine import erosion
from engine.parameters import ValveType
from engine.units import MEGAPASCAL, MICROMETRE

_T = TypeVar("_T")

PULSE_CURRENT_MA = 60.0
"""The paper's test pulse (sec 3.2). [mA]"""
PULSE_WIDTH_S = 0.2
"""[s]"""
PULSE_DURATION_S = 0.4
"""[s]"""
PULSE_POINTS = 401
SWEEP_MAX_MA = 60.0
"""Top of the quasi-static sweep. [mA]"""
SWEEP_POINTS = 121
EROSION_DISTANCES_UM = tuple(float(d) for d in np.linspace(10.0, 90.0, 161))
"""Fig 11's range of nozzle-flapper distance. [µm]"""
EROSION_LEVELS = (6.0, 7.0, 8.0, 9.0)
"""Table 4's levels. [1]"""
SCHEDULE_FLIGHTS_PER_MAINTENANCE = 500
SCHEDULE_MAINTENANCES_PER_LEVEL = 10
MAX_LEVEL = 12.0
CURVE_POINTS_PER_INTERVAL = 24
MAX_CURVE_INTERVALS = 400


class _Caches:
    def __init__(self, max_bytes: int) -> None:
        self.images = LRU(256, max_bytes)


_CACHES: weakref.WeakKeyDictionary[ServiceState, _Caches] = weakref.WeakKeyDictionary()
_CACHES_LOCK = threading.Lock()
_PER_TYPE = LRU(512)
"""Process-wide: keys start with :func:`parameter_key` of the type (which covers
the model version), so an entry is valid for any application and database."""


def _caches(state: ServiceState) -> _Caches:
    with _CACHES_LOCK:
        c = _CACHES.get(state)
        if c is None:
            c = _CACHES[state] = _Caches(state.settings.result_cache_bytes)
        return c


def _per_type(key: Hashable, compute: Callable[[], Any]) -> Any:
    """A value computed once per key (a parameter set and its inputs)."""
    hit = _PER_TYPE.get(key)
    if hit is not None:
        return hit
    value = compute()
    _PER_TYPE.put(key, value)
    return value


def _cached_image(
    state: ServiceState, key: Hashable, render: Callable[[], bytes]
) -> bytes:
    c = _caches(state)
    hit = c.images.get(key)
    if hit is not None:
        return bytes(hit)

    def render_and_store() -> bytes:
        image = render()
        c.images.put(key, image)
        return image

    # Concurrent requests for the same picture and revision share one render.
    image: bytes = state.flights.run(("image", key), render_and_store)
    return image


# ------------------------------------------------------------------- helpers
def _subject(valve: Valve) -> str:
    return f"valve {valve.valve_id} ({valve.valve_type})"


def _has_samples(session: Session, valve_id: str) -> bool:
    """Whether the valve has an oil sample that is not voided."""
    table = OilSample.__table__
    query = (
        select(table.c.sample_id)
        .where(table.c.valve_id == valve_id, table.c.voided_at.is_(None))
        .limit(1)
    )
    return session.execute(query).first() is not None


def _phi(a: float, b: float) -> float:
    """Mean of ``2^(l-6)`` for ``l`` linear from ``a`` to ``b``."""
    if abs(b - a) < 1e-12:
        return float(2.0 ** (a - 6.0))
    return float((2.0 ** (b - 6.0) - 2.0 ** (a - 6.0)) / ((b - a) * math.log(2.0)))


def clearance_curve(
    initial_clearance_um: float, ledger: Sequence[dict[str, Any]]
) -> tuple[list[float], list[float]]:
    """The clearance between the ledger's entries, exact at every entry.

    Parameters
    ----------
    initial_clearance_um : float
        Clearance at install. [µm]
    ledger : sequence of dict
        The ``ledger`` of ``GET /valves/{valve_id}/clearance``.

    Returns
    -------
    tuple of list
        Flight cycles [flight cycles] and clearance [µm].
    """
    if not ledger:
        return [], []
    if len(ledger) > MAX_CURVE_INTERVALS:
        return _clearance_at_entries(initial_clearance_um, ledger)
    xs = [float(ledger[0]["from_flight_cycles"])]
    ys = [float(initial_clearance_um)]
    c = float(initial_clearance_um)
    per = CURVE_POINTS_PER_INTERVAL
    for row in ledger:
        x0, x1 = float(row["from_flight_cycles"]), float(row["to_flight_cycles"])
        a, b = float(row["level_start"]), float(row["level_end"])
        e = float(row["erosion_um"])
        n_total = x1 - x0
        if n_total <= 0.0:
            c += e
            xs.append(x1)
            ys.append(c)
            continue
        whole = n_total * _phi(a, b)
        steps = per if abs(b - a) > 1e-12 else 1
        for j in range(1, steps + 1):
            n = n_total * j / steps
            part = n * _phi(a, a + (b - a) * n / n_total)
            xs.append(x0 + n)
            ys.append(c + (e * part / whole if whole > 0 else 0.0))
        c += e
        ys[-1] = c
    return xs, ys


def _clearance_at_entries(
    initial_clearance_um: float, ledger: Sequence[dict[str, Any]]
) -> tuple[list[float], list[float]]:
    """A long ledger: the clearance at each entry's end, as arrays (linear time)."""
    ends = np.fromiter(
        (float(r["to_flight_cycles"]) for r in ledger), np.float64, len(ledger)
    )
    erosion = np.fromiter(
        (float(r["erosion_um"]) for r in ledger), np.float64, len(ledger)
    )
    xs = np.concatenate(([float(ledger[0]["from_flight_cycles"])], ends))
    ys = float(initial_clearance_um) + np.concatenate(([0.0], np.cumsum(erosion)))
    return xs.tolist(), ys.tolist()


def _scenario_rate_segments(
    scenario: str, as_of: float, last_sample: float, last_level: float
) -> list[tuple[float, float, float]]:
    """``(start, end, level)`` of the forecast from ``as_of`` (last one open)."""
    if scenario == "hold":
        return [(as_of, math.inf, last_level)]
    period = float(SCHEDULE_FLIGHTS_PER_MAINTENANCE * SCHEDULE_MAINTENANCES_PER_LEVEL)
    out = []
    steps = max(0, math.ceil(MAX_LEVEL - last_level))
    for j in range(steps + 1):
        start = last_sample + j * period
        end = start + period if j < steps else math.inf
        level = min(last_level + j, max(MAX_LEVEL, last_level))
        if end <= as_of:
            continue
        out.append((max(start, as_of), end, level))
    return out


def forecast_path(
    *,
    scenario: str,
    as_of: float,
    clearance_um: float,
    threshold_um: float,
    last_sample: float,
    last_level: float,
    depth_per_cycle_um: float,
) -> ForecastPath:
    """The deterministic forecast from ``as_of`` until the clearance reaches the
    threshold (model.md sec 7, no clearance feedback).

    Parameters
    ----------
    scenario : {"hold", "schedule"}
        Forecast scenario.
    as_of : float
        Count the forecast starts from. [flight cycles]
    clearance_um, threshold_um : float
        Clearance now and the threshold. [µm]
    last_sample : float
        Count of the last oil sample. [flight cycles]
    last_level : float
        Its level. [1]
    depth_per_cycle_um : float
        Depth per cycle at level 6. [µm per flight cycle]
    """
    xs, ys = [as_of], [clearance_um]
    c = clearance_um
    for start, end, level in _scenario_rate_segments(
        scenario, as_of, last_sample, last_level
    ):
        rate = depth_per_cycle_um * 2.0 ** (level - 6.0)
        if rate <= 0.0:
            break
        reach = start + (threshold_um - c) / rate
        if reach <= end:
            xs.append(reach)
            ys.append(threshold_um)
            break
        c += rate * (end - start)
        xs.append(end)
        ys.append(c)
    return ForecastPath(xs, ys)


def _stretched(path: ForecastPath, as_of: float, remaining: float) -> ForecastPath:
    """``path`` stretched in cycles so that it ends ``remaining`` after ``as_of``."""
    span = path.flight_cycles[-1] - as_of
    if span <= 0.0 or not math.isfinite(remaining):
        return path
    f = remaining / span
    return ForecastPath(
        [as_of + (x - as_of) * f for x in path.flight_cycles], list(path.clearance_um)
    )


def _threshold(state: ServiceState, type_id: str, vt: ValveType) -> dict[str, Any]:
    with api_fields({}):
        return thresholds.threshold_of(state, type_id, vt)


def _error_band_pct(threshold: dict[str, Any]) -> float:
    limit = threshold.get("criteria", {}).get("steady_state_error", {}).get("limit")
    return 20.0 if limit is None else float(limit) * 100.0


# ---------------------------------------------------------------- simulations
def _step(
    state: ServiceState,
    vt: ValveType,
    clearance_um: float,
    gaps_um: list[float] | None = None,
) -> dict[str, Any]:
    result: dict[str, Any] = simulation.step_response(
        state,
        vt,
        clearance_um=clearance_um,
        current_ma=PULSE_CURRENT_MA,
        pulse_width_s=PULSE_WIDTH_S,
        duration_s=PULSE_DURATION_S,
        points=PULSE_POINTS,
        gaps_um=gaps_um,
    )
    return result


def _static(
    state: ServiceState,
    vt: ValveType,
    clearance_um: float,
    gaps_um: list[float] | None = None,
) -> dict[str, Any]:
    result: dict[str, Any] = simulation.pressure_current(
        state,
        vt,
        clearance_um=clearance_um,
        max_current_ma=SWEEP_MAX_MA,
        points=SWEEP_POINTS,
        gaps_um=gaps_um,
    )
    return result


def _new_step(
    state: ServiceState, vt: ValveType, clearance_um: float
) -> dict[str, Any]:
    key = ("new-step", parameter_key(vt), clearance_um)
    result: dict[str, Any] = _per_type(key, lambda: _step(state, vt, clearance_um))
    return result


def _new_static(
    state: ServiceState, vt: ValveType, clearance_um: float
) -> dict[str, Any]:
    key = ("new-static", parameter_key(vt), clearance_um)
    result: dict[str, Any] = _per_type(key, lambda: _static(state, vt, clearance_um))
    return result


def _trace(label: str, sim: dict[str, Any]) -> StepTrace:
    return StepTrace(
        label=label,
        clearance_um=float(sim["clearance_um"]),
        t_s=sim["t_s"],
        brake_pressure_mpa=sim["brake_pressure_mpa"],
        flapper_offset_um=sim["flapper_offset_um"],
        final_pressure_mpa=sim["metrics"]["final_pressure_mpa"],
    )


def _curve(label: str, sc: dict[str, Any]) -> PressureCurve:
    return PressureCurve(
        label=label,
        clearance_um=float(sc["clearance_um"]),
        current_ma=sc["current_ma"],
        rising_mpa=sc["brake_pressure_rising_mpa"],
        falling_mpa=sc["brake_pressure_falling_mpa"],
        dead_zone_ma=sc["dead_zone_ma"],
        hysteresis_pct=sc["hysteresis_pct"],
    )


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
    draw: Callable[[str, bool, float, list[float] | None], _T],
) -> tuple[_T, _T | None, str | None]:
    """The new valve's trace and, when the valve has samples, its trace now.

    ``draw(label, is_new, clearance_um, gaps_um)`` computes one trace (``gaps_um``:
    a per-nozzle valve's two gaps now, else None). The session is closed
    once the reads are done (the simulations need none). Without samples, or at a
    clearance beyond the model's range, there is no trace now and a note says why.
    """
    has = _has_samples(session, valve.valve_id)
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


def _render_key(kind: str, valve: Valve, fmt: str, *extra: Hashable) -> Hashable:
    return ("valve", kind, valve.valve_id, valve.revision, fmt, *extra)


# ------------------------------------------------------------------ the plots
def step_response_image(
    state: ServiceState, session: Session, valve_id: str, fmt: Format
) -> bytes:
    """The valve's pulse response now against the new valve's (Figs 3, 12, 17)."""
    valve = valve_service.load(session, valve_id)

    def render() -> bytes:
        vt = state.types.resolve(session, valve.valve_type)
        threshold = _threshold(state, valve.valve_type, vt)
        new, now, note = _new_and_now(
            state,
            session,
            valve,
            lambda label, is_new, um, gaps: _trace(
                label,
                _new_step(state, vt, um) if is_new else _step(state, vt, um, gaps),
            ),
        )
        data = StepResponsePlot(
            subject=_subject(valve),
            now=now,
            new=new,
            desired_pressure_mpa=vt.supply.rated_pressure / MEGAPASCAL,
            error_band_pct=_error_band_pct(threshold),
            pulse_width_s=PULSE_WIDTH_S,
            current_ma=PULSE_CURRENT_MA,
            note=note,
        )
        return plots.step_response(data, fmt)

    return _cached_image(state, _render_key("step", valve, fmt), render)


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
            lambda label, is_new, um, gaps: _curve(
                label,
                _new_static(state, vt, um) if is_new else _static(state, vt, um, gaps),
            ),
        )
        data = PressureCurrentPlot(
            subject=_subject(valve),
            curve=curve,
            reference=ref,
            note=note,
        )
        return plots.pressure_current(data, fmt)

    return _cached_image(state, _render_key("static", valve, fmt), render)


def _curve_arrays(
    initial_clearance_um: float, ledger: dict[str, NDArray[np.float64]]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`clearance_curve` of a ledger given as columns (the clearance
    answer's ``ledger_arrays``): a long one in one vectorised pass."""
    ends = ledger["to_flight_cycles"]
    n = int(ends.size)
    if n == 0:
        return np.empty(0), np.empty(0)
    if n <= MAX_CURVE_INTERVALS:
        names = tuple(ledger)
        rows = [
            dict(zip(names, values, strict=True))
            for values in zip(*(ledger[k].tolist() for k in names), strict=True)
        ]
        xs, ys = clearance_curve(initial_clearance_um, rows)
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
            _threshold(state, valve.valve_type, vt)["threshold_clearance_um"]
        )
        records = _read_records(session, valve_id)
        try:
            answer = answers.clearance(
                state, session, valve_id, records=records, ledger_arrays=True
            )
        except NoSamples:  # none yet, or every one voided
            session.close()
            data = ClearancePlot(
                subject=_subject(valve),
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
            subject=_subject(valve),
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

    key = _render_key("clearance", valve, fmt, _population_revision(session, valve))
    return _cached_image(state, key, render)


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
        has = _has_samples(session, valve_id)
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
            subject=_subject(valve),
            frequencies_hz=answer["frequencies_hz"],
            now=_bode(f"now, {now['clearance_um']:.2f} µm", now) if has else None,
            new=_bode(f"new, {new['clearance_um']:.2f} µm", new),
            bias_ma=float(answer["bias_ma"]),
            amplitude_ma=float(answer["amplitude_ma"]),
            note=note,
        )
        return plots.frequency_response(data, fmt)

    return _cached_image(state, _render_key("frequency", valve, fmt), render)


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
        subject = _subject(valve)
        try:
            rl, grid = life.remaining_life_entry(
                state, session, valve_id, scenario=scenario
            )
        except NoSamples as exc:
            session.close()
            threshold_um = float(
                _threshold(state, valve.valve_type, vt)["threshold_clearance_um"]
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
        xs, ys = clearance_curve(cl["initial_clearance_um"], cl["ledger"])
        as_of = float(rl["as_of_flight_cycles"])
        th = float(rl["threshold_clearance_um"])
        band_um = _threshold_band(state, valve.valve_type, vt, th)
        history = ForecastPath(xs, ys)
        failed = bool(rl.get("failed", False))
        x0 = float(cl["initial_clearance_um"])
        now_um = float(rl["clearance_um"])

        def path(start_um: float, remaining: float, factor: float = 1.0) -> Any:
            det = forecast_path(
                scenario=scenario,
                as_of=as_of,
                clearance_um=min(start_um, th),
                threshold_um=th,
                last_sample=float(rl["basis"]["last_sample_flight_cycles"]),
                last_level=float(rl["basis"]["last_level"]),
                depth_per_cycle_um=k_um * factor,
            )
            return _stretched(det, as_of, remaining)

        def edge(start_um: float, until: float) -> ForecastPath:
            # a clearance quantile eroding at the factor its wear so far implies
            worn = now_um - x0
            factor = (start_um - x0) / worn if worn > 0 else 1.0
            det = forecast_path(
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

    key = _render_key(
        "life",
        valve,
        fmt,
        scenario,
        _population_revision(session, valve),
        _today().isoformat(),
    )
    return _cached_image(state, key, render)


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


def _population_revision(session: Session, valve: Valve) -> int:
    """The valve's type's population revision (pictures drawn with the fleet
    prior or the posterior key on it as well as on the valve's revision)."""
    row = inputs.read_valve(session.connection(), valve.valve_id)
    return int(row.population_revision)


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
                _threshold(state, type_id, vt)["threshold_clearance_um"]
            )
        except AppError:
            threshold_um = None  # a type whose threshold cannot be computed
        d = np.asarray(EROSION_DISTANCES_UM) * MICROMETRE
        with api_fields({}):
            curve = erosion.erosion_curve(vt)
            rates = {
                lv: [float(r) for r in erosion.erosion_rate(vt, d, lv)]
                for lv in EROSION_LEVELS
            }
        lo, hi = EROSION_DISTANCES_UM[0], EROSION_DISTANCES_UM[-1]
        anchors = [
            a / MICROMETRE for a in curve.distances if lo <= a / MICROMETRE <= hi
        ]
        data = ErosionRatePlot(
            subject=f"valve type {type_id} ({curve.source} curve)",
            distance_um=EROSION_DISTANCES_UM,
            rates_by_level=rates,
            initial_clearance_um=vt.pilot.initial_clearance / MICROMETRE,
            threshold_clearance_um=threshold_um,
            anchors_um=anchors,
        )
        return plots.erosion_rate(data, fmt)

    key = ("type", "erosion", type_id, parameter_key(vt), fmt)
    result: bytes = _per_type(key, render)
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

    result: bytes = _per_type(key, render)
    return result


# ------------------------------------------------------------------- the pages
LATEST_SAMPLES = 10
VALVE_PLOTS = (
    ("step-response", "Pulse response now vs new", 800),
    ("pressure-current", "Pressure-current curve", 600),
    ("clearance", "Clearance history", 600),
    ("remaining-life", "Remaining-life forecast", 800),
    ("frequency-response", "Frequency response now vs new", 800),
)


def valve_page(state: ServiceState, session: Session, valve_id: str) -> dict[str, Any]:
    """What ``/ui/valves/{valve_id}`` shows, each number as the JSON API gives it.

    Returns the valve (``GET /valves/{valve_id}``), its latest samples, its
    clearance and remaining life (``GET .../clearance`` and ``.../remaining-life``;
    None without samples, with the 409's detail instead) and the plot URLs.
    """
    valve = valve_service.get(session, valve_id)
    listed = samples.list_samples(session, valve_id, limit=1, offset=0)
    count = int(listed["count"])
    latest: list[dict[str, Any]] = []
    if count:
        offset = max(0, count - LATEST_SAMPLES)
        latest = samples.list_samples(
            session, valve_id, limit=LATEST_SAMPLES, offset=offset
        )["data"]
        latest.reverse()
    clearance_answer = remaining = None
    detail = None
    try:
        clearance_answer = answers.clearance(state, session, valve_id)
        remaining = life.remaining_life(state, session, valve_id)
    except NoSamples as exc:
        detail = exc.detail
    vt = state.types.resolve(session, valve["valve_type"])
    duty_page = {
        "erosion": vt.wear.erosion,
        "segments": [
            {
                "name": seg.name,
                "current_ma": seg.current * 1e3,
                "duration_s": seg.duration,
            }
            for seg in engine_duty.duty_profile(vt).segments
        ],
        "total_s": engine_duty.duty_profile(vt).total_time,
    }
    dynamics: dict[str, Any] | None = None
    dynamics_detail = None
    try:
        dynamics = frequency.valve_frequency_response(state, session, valve_id)
    except AppError as exc:
        dynamics_detail = exc.detail
    measured = [
        m
        for m in measurement_rows.list_for_valve(session, valve_id)["data"]
        if not m.get("voided")
    ]
    inconsistent = list((remaining or {}).get("inconsistent_measurements") or [])
    prior_answer = population.population_public(session, valve["valve_type"])
    session.close()
    base = f"/valves/{quote(valve_id, safe='')}/plots"
    plot_list = [
        {
            "src": f"{base}/{kind}",
            "png": f"{base}/{kind}?format=png",
            "alt": f"{caption} of valve {valve_id}",
            "caption": caption,
            "height": height,
        }
        for kind, caption, height in VALVE_PLOTS
    ]
    return {
        "valve": valve,
        "samples": latest,
        "sample_count": count,
        "clearance": clearance_answer,
        "life": remaining,
        "no_samples_detail": detail,
        "plots": plot_list,
        "duty": duty_page,
        "dynamics": dynamics,
        "dynamics_detail": dynamics_detail,
        "measurements": measured,
        "inconsistent": inconsistent,
        "fleet_prior": prior_answer,
    }


def fleet_page(
    state: ServiceState, session: Session, *, scenario: str, limit: int
) -> dict[str, Any]:
    """What ``/ui/fleet`` shows: ``GET /fleet/remaining-life``'s ranking."""
    answer = ranking.fleet(state, session, scenario=scenario, limit=limit)
    return {
        "rows": answer["data"],
        "without": answer.get("valves_without_samples", 0),
        "scenario": scenario,
        "limit": limit,
    }
