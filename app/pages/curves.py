"""The arithmetic that turns the service's answers into curves.

Every number drawn is one the JSON API also answers: the clearance and ledger of
``GET /valves/{valve_id}/clearance``, the quantiles of ``.../remaining-life``, the
simulations of ``.../simulated-response`` and ``POST /simulations/*``, the
calculator of ``POST /service-life``. These functions only add the arithmetic
that turns those answers into curves:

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

"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.pages import plot_cache
from app.plots.data import (
    ForecastPath,
    PressureCurve,
    StepTrace,
)
from app.prognosis import simulation, thresholds
from app.prognosis.engine_errors import api_fields
from app.records.state import ServiceState
from app.records.type_registry import parameter_key
from engine.parameters import ValveType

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
    result: dict[str, Any] = plot_cache._per_type(
        key, lambda: _step(state, vt, clearance_um)
    )
    return result


def _new_static(
    state: ServiceState, vt: ValveType, clearance_um: float
) -> dict[str, Any]:
    key = ("new-static", parameter_key(vt), clearance_um)
    result: dict[str, Any] = plot_cache._per_type(
        key, lambda: _static(state, vt, clearance_um)
    )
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
