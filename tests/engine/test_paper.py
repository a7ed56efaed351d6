"""Paper tests on the nfpsv-paper preset: Table 2, Fig 12, eq 24 (61 um), properties.

Tolerances are the paper reproduction's acceptance criteria (docs/model.md 2.9);
the paper's own model is within 10 % of its experiment.
"""

import math

import numpy as np
import pytest

from engine import commands as cm
from engine import dynamics as d
from engine import quasi_static as qs
from engine.exceptions import InputRangeError
from engine.metrics import (
    pulse_metrics,
    static_metrics,
    step_metrics,
    valve_static_metrics,
)
from engine.parameters import PAPER_VALVE, with_overrides
from engine.threshold import (
    FailureCriteria,
    cached_failure_threshold,
    failure_threshold,
    health,
    threshold_met,
)

UM = 1e-6


@pytest.fixture(scope="module")
def pulse50():
    return pulse_metrics(PAPER_VALVE)


@pytest.fixture(scope="module")
def threshold():
    return cached_failure_threshold(PAPER_VALVE)


def test_table2_pulse_at_50um(pulse50):
    m = pulse50
    assert m.final_pressure == pytest.approx(21.0e6, abs=0.2e6)
    assert m.rise_time == pytest.approx(0.044, rel=0.10)
    assert m.fall_time == pytest.approx(0.045, rel=0.10)
    assert m.overshoot <= 0.01
    assert abs(m.steady_state_error) <= 0.01
    assert m.flapper_steady == pytest.approx(14 * UM, abs=2 * UM)
    # reported, not matched (docs/model.md): the peak is ~35 um, the paper 24 um
    assert 14 * UM < m.flapper_peak < 45 * UM
    assert m.rise_time_0_90 > m.rise_time
    assert m.regulation_time_2pct >= m.regulation_time > 0


def test_table2_static_at_50um():
    s = valve_static_metrics(PAPER_VALVE)
    assert s.dead_zone == pytest.approx(3.2e-3, abs=0.4e-3)
    assert s.hysteresis == pytest.approx(0.02, abs=0.004)
    assert math.isfinite(s.linearity)
    assert 0 < s.linearity < 0.05


def test_hysteresis_closed_form():
    # analytic: the band between the branches is 2 (k_h + k_s) x_0 / A_f
    sp = PAPER_VALVE.spool
    band = 2 * (sp.spring_stiffness + sp.flow_force_stiffness) * sp.overlap
    band /= sp.feedback_area
    sc = qs.static_characteristic(PAPER_VALVE, np.linspace(0, 0.06, 601))
    mid = (sc.rising > 2e6) & (sc.rising < 19e6)
    np.testing.assert_allclose((sc.falling - sc.rising)[mid], band, rtol=1e-9)


def test_threshold_61um_governed_by_steady_state_error(threshold):
    assert threshold.clearance == pytest.approx(61 * UM, abs=1 * UM)
    assert threshold.governing_criterion == "steady_state_error"
    assert threshold.brake_pressure == pytest.approx(16.8e6, abs=1e6)
    c = threshold.criteria
    assert set(c) == {"regulation_time", "overshoot", "steady_state_error"}
    assert c["steady_state_error"].limit == 0.20
    assert c["overshoot"].limit == 0.25
    for r in c.values():
        assert r.clearance is None or r.clearance >= threshold.clearance


def test_brake_pressure_at_61um():
    m = pulse_metrics(PAPER_VALVE, 61 * UM, duration=0.2)
    assert m.final_pressure == pytest.approx(16.8e6, abs=1e6)
    s = qs.settled_state(PAPER_VALVE, 0.06, 61 * UM)
    assert s.brake_pressure == pytest.approx(16.8e6, abs=1e6)


def test_threshold_is_cached_and_honours_fixed_value(threshold):
    assert cached_failure_threshold(PAPER_VALVE) is threshold
    fixed = with_overrides(PAPER_VALVE, {"wear.failure_threshold": 65e-6})
    r = failure_threshold(fixed)
    assert r.clearance == 65e-6
    assert r.governing_criterion == "fixed"


def test_threshold_criteria_are_parameters():
    # a looser steady-state limit moves the threshold out
    loose = failure_threshold(PAPER_VALVE, FailureCriteria(steady_state_error=0.25))
    assert loose.clearance > cached_failure_threshold(PAPER_VALVE).clearance
    with pytest.raises(InputRangeError, match="overshoot"):
        FailureCriteria(overshoot=-0.1)
    with pytest.raises(InputRangeError, match="regulation_time_factor"):
        FailureCriteria(regulation_time_factor=math.nan)


def test_health_and_threshold_met(threshold):
    x0 = PAPER_VALVE.pilot.initial_clearance
    assert health(x0, PAPER_VALVE) == 1.0
    assert health(threshold.clearance, PAPER_VALVE) == 0.0
    assert health(90 * UM, PAPER_VALVE) == 0.0
    mid = 0.5 * (x0 + threshold.clearance)
    assert health(mid, PAPER_VALVE) == pytest.approx(0.5)
    assert not threshold_met(55 * UM, PAPER_VALVE)
    assert threshold_met(threshold.clearance, PAPER_VALVE)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(InputRangeError, match="clearance"):
            health(bad, PAPER_VALVE)
        with pytest.raises(InputRangeError, match="clearance"):
            threshold_met(bad, PAPER_VALVE)


def test_settled_pressure_rises_with_current_above_dead_zone():
    cur = np.linspace(0, 0.06, 1201)
    sc = qs.static_characteristic(PAPER_VALVE, cur)
    dead = valve_static_metrics(PAPER_VALVE).dead_zone
    above = (cur > dead) & (sc.rising < PAPER_VALVE.supply.supply_pressure - 1.0)
    assert np.all(np.diff(sc.rising[above]) > 0)
    assert np.all(np.diff(sc.rising) >= 0)


def test_settled_error_grows_with_clearance():
    xs = np.arange(50, 71, 2.5) * UM
    static_err = [
        (21e6 - qs.settled_state(PAPER_VALVE, 0.06, x).brake_pressure) / 21e6
        for x in xs
    ]
    assert np.all(np.diff(static_err) > 0)
    dyn = [
        pulse_metrics(PAPER_VALVE, x, duration=0.2).steady_state_error for x in xs[::2]
    ]
    assert np.all(np.diff(dyn) > 0)


def test_step_metrics_of_a_plain_step_and_bad_input():
    r = d.simulate(PAPER_VALVE, cm.CurrentCommand.step(0.06), 0.2)
    m = step_metrics(r, desired_pressure=21e6)
    assert m.fall_time is None
    assert m.final_pressure == pytest.approx(21e6, abs=0.2e6)
    with pytest.raises(InputRangeError, match="desired_pressure"):
        step_metrics(r, desired_pressure=-1.0)
    with pytest.raises(InputRangeError, match="off"):
        step_metrics(r, desired_pressure=21e6, off=1.0)
    with pytest.raises(InputRangeError, match="duration"):
        pulse_metrics(PAPER_VALVE, duration=0.1)
    sc = qs.static_characteristic(PAPER_VALVE, [0.0, 0.001])
    with pytest.raises(InputRangeError, match="characteristic"):
        static_metrics(sc, desired_pressure=21e6, return_pressure=0.5e6)
    with pytest.raises(InputRangeError, match="points"):
        valve_static_metrics(PAPER_VALVE, points=3)
