"""Erosion-rate curve and the dynamic erosion rate from the model's flapper motion.

The pure tests use synthetic trajectories. The model-coupled ones share the cached
simulations (one calibration run, one 19-node table for ``nfpsv-paper``), about a
second in all.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from engine.erosion import (
    ANCHOR_RATE_50UM,
    ANCHOR_RATE_70UM,
    TABLE4_DYNAMIC_RATE,
    ErosionCurve,
    calibrated_curve,
    default_curve,
    dynamic_erosion_rate,
    dynamic_erosion_response,
    dynamic_rate_table,
    erosion_curve,
    erosion_rate,
    level_factor,
    time_average_rate,
)
from engine.exceptions import InputRangeError
from engine.fleet import fleet_remaining_life
from engine.forecast import remaining_life
from engine.life import (
    failure_threshold_clearance,
    paper_depth_per_cycle,
    service_life,
    valve_depth_per_cycle,
)
from engine.parameters import PAPER_VALVE, STEEL_VALVE, Wear
from engine.uncertainty import remaining_life_distribution

UM = 1e-6


# ------------------------------------------------------------- pure curve shape
def test_default_curve_shape_without_dynamics() -> None:
    curve = default_curve(36 * UM, 2.7e-9)
    assert curve(50 * UM) == pytest.approx(ANCHOR_RATE_50UM, rel=1e-12)
    assert curve(70 * UM) == pytest.approx(ANCHOR_RATE_70UM, rel=1e-12)
    assert curve(90 * UM) == pytest.approx(1.1 * ANCHOR_RATE_70UM, rel=1e-12)
    assert curve(120 * UM) == pytest.approx(1.1 * ANCHOR_RATE_70UM, rel=1e-12)
    d = np.linspace(0, 100 * UM, 20001)
    e = curve(d)
    i70 = int(np.argmin(e))
    assert d[i70] == pytest.approx(70 * UM, abs=0.01 * UM)
    assert e.min() == pytest.approx(3.9e-10, rel=1e-9)
    below = d <= 70 * UM
    assert np.all(np.diff(e[below]) < 0)  # monotone down to the minimum
    between = (d >= 70 * UM) & (d <= 90 * UM)
    assert np.all(np.diff(e[between]) >= 0)
    # log-linear below the first anchor, continuing the first secant
    slope = math.log(ANCHOR_RATE_50UM / 2.7e-9) / (14 * UM)
    assert curve(16 * UM) == pytest.approx(
        2.7e-9 * math.exp(slope * -20 * UM), rel=1e-12
    )


def test_level_and_mass_flow_scaling() -> None:
    assert level_factor(6) == 1.0
    assert level_factor(9) == 8.0
    assert level_factor(-2) == pytest.approx(2.0**-8)
    with pytest.raises(InputRangeError, match="level"):
        level_factor(math.nan)


def test_time_average_of_a_synthetic_trajectory() -> None:
    curve = default_curve(36 * UM, 2.7e-9)
    t = np.linspace(0, 0.2, 2001)
    steady = np.full_like(t, 14 * UM)
    assert time_average_rate(curve, t, steady, 50 * UM) == pytest.approx(
        curve(36 * UM), rel=1e-12
    )
    # half the time at 36 um, half at 50 um (a square trajectory)
    square = np.where(t < 0.1, 14 * UM, 0.0)
    t2 = np.concatenate((t[t < 0.1], [0.1 - 1e-12, 0.1], t[t > 0.1]))
    x2 = np.where(t2 < 0.1, 14 * UM, 0.0)
    avg = time_average_rate(curve, t2, x2, 50 * UM, level=7)
    assert avg == pytest.approx(2 * 0.5 * (curve(36 * UM) + curve(50 * UM)), rel=1e-6)
    with pytest.raises(InputRangeError, match="flapper_offset"):
        time_average_rate(curve, t, square[:-1], 50 * UM)
    with pytest.raises(InputRangeError, match="t"):
        time_average_rate(curve, t[::-1], square, 50 * UM)


def test_user_curve_validation() -> None:
    with pytest.raises(InputRangeError, match="erosion_curve_distances"):
        ErosionCurve((2e-5, 1e-5), (1e-9, 2e-9))
    with pytest.raises(InputRangeError, match="erosion_curve_rates"):
        ErosionCurve((1e-5, 2e-5), (1e-9, -2e-9))
    with pytest.raises(InputRangeError, match="erosion_curve_rates"):
        ErosionCurve((1e-5,), (1e-9,))
    half = dataclasses.replace(
        PAPER_VALVE, wear=Wear(erosion_curve_distances=(1e-5, 2e-5))
    )
    with pytest.raises(InputRangeError, match="both"):
        erosion_curve(half)


# ------------------------------------------------------------ with the dynamics
def test_calibrated_curve_anchors() -> None:
    curve = calibrated_curve()
    assert curve.source == "calibrated"
    assert erosion_rate(PAPER_VALVE, 50 * UM) == pytest.approx(1.35e-9, rel=1e-12)
    assert erosion_rate(PAPER_VALVE, 70 * UM) == pytest.approx(3.9e-10, rel=1e-12)
    d = np.linspace(40 * UM, 100 * UM, 6001)
    e = erosion_rate(PAPER_VALVE, d)
    assert d[int(np.argmin(e))] == pytest.approx(70 * UM, abs=0.011 * UM)
    assert e.min() == pytest.approx(3.9e-10, rel=1e-9)
    # first anchor at 50 um minus the model's settled flapper offset (~14 um)
    assert 34 * UM < curve.distances[0] < 38 * UM
    # model.md sec 5 quotes about 1.03e-8 at 10 um and 3.72e-9 at 30 um
    assert erosion_rate(PAPER_VALVE, 10 * UM) == pytest.approx(1.03e-8, rel=0.05)
    assert erosion_rate(PAPER_VALVE, 30 * UM) == pytest.approx(3.72e-9, rel=0.05)
    assert erosion_rate(PAPER_VALVE, 50 * UM, level=8, mass_flow_ratio=0.5) == (
        pytest.approx(2 * 1.35e-9, rel=1e-12)
    )
    with pytest.raises(InputRangeError, match="distance"):
        erosion_rate(PAPER_VALVE, -1e-6)
    with pytest.raises(InputRangeError, match="mass_flow_ratio"):
        erosion_rate(PAPER_VALVE, 5e-5, mass_flow_ratio=0.0)


def test_dynamic_rate_reproduces_table4() -> None:
    rate = dynamic_erosion_rate(PAPER_VALVE, 50 * UM, 6)
    assert rate == pytest.approx(TABLE4_DYNAMIC_RATE, rel=5e-3)  # acceptance: 0.5 %
    assert rate == pytest.approx(TABLE4_DYNAMIC_RATE, rel=1e-6)  # what we achieve
    assert dynamic_erosion_rate(PAPER_VALVE, 50 * UM, 7) == pytest.approx(2 * rate)
    assert dynamic_erosion_rate(PAPER_VALVE, 50 * UM, 6, mass_flow_ratio=3) == (
        pytest.approx(3 * rate)
    )
    # nfpsv-steel has its own torque motor (K_m = 11.4, centring flow force) and a
    # spool feedback spring that holds its flapper nearer centre under the duty:
    # it erodes about 2 % slower on the same curve (model 0.5.0; 2.8267e-9 before
    # the spring, CHANGELOG.md)
    steel = dynamic_erosion_rate(STEEL_VALVE)
    assert steel == pytest.approx(2.6844e-9, rel=1e-4)
    assert dynamic_erosion_response(STEEL_VALVE).mean_rate == pytest.approx(
        steel, rel=1e-12
    )
    response = dynamic_erosion_response(PAPER_VALVE)
    assert response.mean_rate == pytest.approx(rate, rel=1e-12)
    assert response.erosion_rate.max() > rate  # the flapper overshoots (Fig 13)
    with pytest.raises(InputRangeError, match="duration"):
        dynamic_erosion_rate(PAPER_VALVE, duration=10.0)
    with pytest.raises(InputRangeError, match="clearance"):
        dynamic_erosion_rate(PAPER_VALVE, -1.0)


def test_dynamic_rate_falls_with_clearance_and_table_is_exact_at_nodes() -> None:
    table = dynamic_rate_table(PAPER_VALVE)
    assert 50 * UM in table.clearances
    assert float(table(50 * UM)) == pytest.approx(
        dynamic_erosion_rate(PAPER_VALVE), rel=1e-12
    )
    assert np.all(np.diff(table.rates) < 0)  # farther nozzle, slower erosion here
    mid = 51 * UM
    assert float(table(mid)) == pytest.approx(
        dynamic_erosion_rate(PAPER_VALVE, mid), rel=1e-3
    )
    with pytest.raises(InputRangeError, match="clearance"):
        table(10 * UM)


def test_user_curve_overrides_the_calibrated_one() -> None:
    flat = dataclasses.replace(
        PAPER_VALVE,
        name="flat-curve",
        wear=Wear(
            erosion_curve_distances=(10 * UM, 100 * UM),
            erosion_curve_rates=(2e-9, 2e-9),
        ),
    )
    assert erosion_curve(flat).source == "user"
    assert erosion_rate(flat, 42 * UM) == pytest.approx(2e-9, rel=1e-12)
    assert dynamic_erosion_rate(flat) == pytest.approx(2e-9, rel=1e-9)


def test_table4_with_the_model() -> None:
    result = service_life(PAPER_VALVE)
    assert result.erosion_rate == pytest.approx(TABLE4_DYNAMIC_RATE, rel=1e-6)
    assert [r.single_level_life for r in result.rows] == [35729, 17865, 8932, 4466]
    assert [round(r.erosion / UM, 4) for r in result.rows] == [
        1.5394,
        3.0787,
        6.1575,
        0.2244,
    ]
    assert result.service_life_flight_cycles == 15091
    assert valve_depth_per_cycle(PAPER_VALVE) == pytest.approx(
        paper_depth_per_cycle(), rel=1e-6
    )
    live = service_life(PAPER_VALVE, erosion_allowance=None)
    threshold = failure_threshold_clearance(PAPER_VALVE)
    assert live.erosion_allowance == pytest.approx(threshold - 50 * UM, rel=1e-12)


def test_clearance_feedback_lengthens_life() -> None:
    paper = remaining_life(PAPER_VALVE, [0], [6], threshold=61 * UM)
    fed = remaining_life(PAPER_VALVE, [0], [6], threshold=61 * UM, feedback=True)
    assert paper.remaining_flight_cycles_exact == pytest.approx(
        11 * UM / paper_depth_per_cycle(), rel=1e-6
    )
    # the dynamic rate falls as the clearance grows, so feedback lengthens life
    assert fed.remaining_flight_cycles_exact > paper.remaining_flight_cycles_exact
    # the exact answer: integral of dx / k(x) over 50-61 um on the table
    table = dynamic_rate_table(PAPER_VALVE)
    x = np.linspace(50 * UM, 61 * UM, 20001)
    k = 120.0 * table(x) / 1070.0
    expected = float(np.trapezoid(1.0 / k, x))
    assert fed.remaining_flight_cycles_exact == pytest.approx(expected, rel=1e-5)
    fleet = fleet_remaining_life(
        PAPER_VALVE, [0, 0], [6, 7], [0, 1, 2], threshold=61 * UM, feedback=True
    )
    assert fleet.remaining_flight_cycles_exact[0] == pytest.approx(
        fed.remaining_flight_cycles_exact, rel=1e-9
    )
    assert fleet.remaining_flight_cycles_exact[1] == pytest.approx(
        fed.remaining_flight_cycles_exact / 2, rel=1e-9
    )


def test_fleet_initial_clearances_use_the_table() -> None:
    x0 = np.array([50.0, 52.0, 49.0]) * UM
    result = fleet_remaining_life(
        PAPER_VALVE,
        [0, 0, 0],
        [6, 6, 6],
        [0, 1, 2, 3],
        initial_clearance=x0,
        threshold=61 * UM,
    )
    for v in range(3):
        one = remaining_life(
            PAPER_VALVE, [0], [6], initial_clearance=x0[v], threshold=61 * UM
        )
        assert result.remaining_flight_cycles_exact[v] == pytest.approx(
            one.remaining_flight_cycles_exact, rel=1e-9
        )


def test_monte_carlo_with_feedback_and_the_model_threshold() -> None:
    d = remaining_life_distribution(PAPER_VALVE, [0, 3000], [6, 7], feedback=True)
    det = d.deterministic
    assert det.feedback
    assert det.threshold == pytest.approx(failure_threshold_clearance(PAPER_VALVE))
    assert d.remaining_p05 <= d.remaining_p50 <= d.remaining_p95
    assert d.remaining_p50 == pytest.approx(det.remaining_flight_cycles_exact, rel=0.02)
