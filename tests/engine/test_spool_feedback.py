"""Mid-range steps: the spool feedback spring, its equations and the brake-valve
target (up and down steps of 2-10 mA within 5-55 mA) on nfpsv-steel."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from engine import commands as cm
from engine import dynamics as d
from engine import integrators as ig
from engine import jacobian as ja
from engine import model as mo
from engine import quasi_static as qs
from engine.duty import symmetric_erosion
from engine.metrics import pulse_metrics, step_metrics, valve_static_metrics
from engine.parameters import PAPER_VALVE, STEEL_VALVE, with_overrides
from engine.threshold import failure_threshold
from engine.units import MEGAPASCAL, MICROMETRE, MILLIAMPERE

MA = MILLIAMPERE
SETTLE = 0.3  # s held at the initial current before the step


def _step(valve, i0_ma, i1_ma, clearance=None):
    """Brake pressure before, at the end, overshoot fraction, error 100 ms after."""
    cmd = cm.CurrentCommand.piecewise_linear(
        [0.0, SETTLE, SETTLE + 1e-6, SETTLE + 0.15],
        [i0_ma * MA, i0_ma * MA, i1_ma * MA, i1_ma * MA],
    )
    r = d.simulate(valve, cmd, SETTLE + 0.15, clearance=clearance)
    t, p = r.t, r.brake_pressure
    p0, pf = float(np.interp(SETTLE, t, p)), float(p[-1])
    after = p[t >= SETTLE]
    change = pf - p0
    worst = after.max() if change > 0 else after.min()
    over = max(0.0, (worst - pf) / change)
    late = abs(float(np.interp(SETTLE + 0.1, t, p)) - pf) / abs(change)
    return p0, pf, over, late


def _assert_at_rest(f, pilot=True):
    """Residual torque and spool force below 1e-6 of the rated coil torque and
    feedback force; rates of angle, position and pressures nil (1 kPa/s)."""
    tm, sp = STEEL_VALVE.torque_motor, STEEL_VALVE.spool
    if not pilot:
        f = np.insert(f, [2, 2], 0.0)
    assert abs(f[1] * tm.armature_inertia) < 1e-6 * tm.torque_constant * 0.06
    assert abs(f[5] * sp.mass) < 1e-6 * sp.feedback_area * 20.5e6
    assert_allclose(f[[0, 2, 3, 4, 6]], 0.0, atol=1e3)


def test_rhs_adds_the_feedback_torque_and_the_jacobian_its_entry():
    """T_w = -K_w x_v on the armature: d(omega dot)/d x_v = -K_w / J_a."""
    y = np.array([10e-6 / 0.017, 0.2, 4e6, 3e6, 20e-6, 0.01, 8e6])
    cmd = cm.CurrentCommand.step(0.03)
    off = with_overrides(STEEL_VALVE, {"torque_motor.spool_feedback_stiffness": 0.0})
    diff = mo.rhs(0.0, y, STEEL_VALVE, None, cmd) - mo.rhs(0.0, y, off, None, cmd)
    kw = STEEL_VALVE.torque_motor.spool_feedback_stiffness
    ja_ = STEEL_VALVE.torque_motor.armature_inertia
    assert diff[1] == pytest.approx(-kw * y[4] / ja_, rel=1e-9)
    assert_allclose(np.delete(diff, 1), 0.0, atol=0.0)
    jac = ja.jacobian(0.0, y, STEEL_VALVE, None, cmd)
    assert jac[1, 4] == pytest.approx(-kw / ja_, rel=1e-12)


def test_jacobian_matches_finite_differences_along_a_mid_range_step():
    cmd = cm.CurrentCommand.piecewise_linear(
        [0, 0.1, 0.100001, 0.2], [0.025] * 2 + [0.035] * 2
    )
    r = d.simulate(STEEL_VALVE, cmd, 0.2)
    for k in (50, 400, 1003, 1030, 1100, 1400, 1990):
        y, t = r.states[k], float(r.t[k])
        jac = ja.jacobian(t, y, STEEL_VALVE, None, cmd)
        num = np.zeros((7, 7))
        for j in range(7):
            h = 1e-7 * ig._SCALE[j]
            yp, ym = y.copy(), y.copy()
            yp[j] += h
            ym[j] -= h
            num[:, j] = (
                mo.rhs(t, yp, STEEL_VALVE, None, cmd)
                - mo.rhs(t, ym, STEEL_VALVE, None, cmd)
            ) / (2 * h)
        scale = np.outer(1 / ig._SCALE, ig._SCALE)
        assert_allclose(
            jac * scale, num * scale, rtol=1e-4, atol=1e-3 * np.abs(num * scale).max()
        )


def test_rest_state_is_an_equilibrium_with_the_spring():
    y = mo.initial_state(STEEL_VALVE)
    f = mo.rhs(0.0, y, STEEL_VALVE, None, cm.CurrentCommand.step(0.0))
    # the spring's torque deflects the flapper at rest: theta != 0
    assert abs(y[0] * 0.017) > 1e-7
    _assert_at_rest(f)
    r = d.simulate(STEEL_VALVE, cm.CurrentCommand.step(0.0), 0.05, points=3)
    assert_allclose(r.states[-1] / ig._SCALE, y / ig._SCALE, atol=1e-4)


def test_settled_states_are_equilibria_with_the_spring():
    for branch in ("rising", "falling"):
        s = qs.settled_state(STEEL_VALVE, 0.03, branch=branch)
        f = mo.rhs(0.0, s.state, STEEL_VALVE, None, cm.CurrentCommand.step(0.03))
        _assert_at_rest(f[[0, 1, 4, 5, 6]], pilot=False)
    up = qs.settled_state(STEEL_VALVE, 0.03)
    r = d.simulate(STEEL_VALVE, cm.CurrentCommand.step(0.03), 0.4, points=11)
    down = qs.settled_state(STEEL_VALVE, 0.03, branch="falling")
    assert up.brake_pressure - 1e4 <= r.brake_pressure[-1] <= down.brake_pressure + 1e4


CASES = [
    (i0, i0 + s)
    for i0 in range(5, 56, 5)
    for s in (2, 5, 10, -2, -5, -10)
    if 5 <= i0 + s <= 55
]


def test_mid_range_steps_of_the_plausible_preset_behave_like_a_brake_valve():
    """Every step of 2-10 mA up or down within 5-55 mA that moves the pressure by
    more than 1 MPa overshoots by at most 10 % of the change and is within 2 % of
    its final pressure 100 ms after the step (new valve)."""
    checked = 0
    for i0, i1 in CASES:
        p0, pf, over, late = _step(STEEL_VALVE, i0, i1)
        if abs(pf - p0) <= 1.0 * MEGAPASCAL:
            continue
        checked += 1
        assert over <= 0.10, (i0, i1, over)
        assert late <= 0.02, (i0, i1, late)
    assert checked >= 35  # the 2 mA steps move the pressure by about 0.7 MPa


def test_without_spool_feedback_the_mid_range_step_rings():
    """Eqs 1-10 alone: the spool integrates the pilot flow (time constant
    A_v^2/(k_ce k) of tens of ms) against the brake cavity's integration, a loop
    of damping ratio below 0.1, so 25 -> 35 mA overshoots by far more than the
    25 % of eq 24 (docs/model.md, "Mid-range steps")."""
    _, _, over, _ = _step(PAPER_VALVE, 25, 35)
    assert over > 0.25
    off = with_overrides(STEEL_VALVE, {"torque_motor.spool_feedback_stiffness": 0.0})
    _, _, over_off, _ = _step(off, 25, 35)
    assert over_off > 0.25


@pytest.mark.parametrize("valve", [PAPER_VALVE, STEEL_VALVE], ids=lambda v: v.name)
def test_table2_within_the_papers_own_simulation_error(valve):
    """Rise, fall, overshoot, steady-state error, dead zone and hysteresis within
    the paper's own simulation-vs-bench difference (Table 2: 1, 2 ms; 0; 0;
    0.3 mA; 0.2 %); linearity is not matched (docs/model.md)."""
    m = pulse_metrics(valve)
    assert abs(m.rise_time - 0.044) <= 1e-3
    assert abs(m.fall_time - 0.045) <= 2e-3
    assert m.overshoot <= 1e-3
    assert abs(m.steady_state_error) <= 1e-3
    s = valve_static_metrics(valve)
    assert abs(s.dead_zone - 3.2e-3) <= 0.3e-3
    assert abs(s.hysteresis - 0.02) <= 0.002


@pytest.mark.slow
def test_plausible_preset_threshold_is_61um():
    thr = failure_threshold(symmetric_erosion(STEEL_VALVE))
    assert thr.clearance == pytest.approx(61.0 * MICROMETRE, abs=0.5 * MICROMETRE)
    assert thr.governing_criterion == "steady_state_error"


def test_step_metrics_of_a_step_from_a_held_current():
    """A step from a held current measures against its own start."""
    r = d.simulate(
        STEEL_VALVE,
        cm.CurrentCommand.piecewise_linear(
            [0, 0.3, 0.300001, 0.5], [0.025] * 2 + [0.035] * 2
        ),
        0.5,
    )
    m = step_metrics(r, desired_pressure=21e6, on=0.3)
    assert m.initial_pressure > 5 * MEGAPASCAL
    assert m.overshoot <= 0.10
    assert math.isfinite(m.rise_time)


def test_mid_step_targets_are_reported_and_fit_when_weighted():
    from engine.calibration import (
        CalibrationTargets,
        Target,
        _achieved,
        _residuals,
        mid_step_metrics,
    )

    rise, over = mid_step_metrics(STEEL_VALVE)
    assert 5e-3 < rise < 30e-3
    assert over <= 0.10
    _, paper_over = mid_step_metrics(PAPER_VALVE)
    assert paper_over > 0.25
    # weight 0 (the default): not computed in the fit, no residual
    tg = CalibrationTargets()
    values, _ = _achieved(STEEL_VALVE, tg, full_threshold=False)
    assert math.isnan(values["mid_step_rise_time"])
    names = CalibrationTargets.names()
    res = _residuals(values, tg)
    assert res[names.index("mid_step_rise_time")] == 0.0
    # weighted: the residual of a measured rise 1 ms slower, tolerance 1 ms
    weighted = CalibrationTargets(mid_step_rise_time=Target(rise + 1e-3, 1e-3, 1.0))
    values, _ = _achieved(STEEL_VALVE, weighted, full_threshold=False)
    res = _residuals(values, weighted)
    assert res[names.index("mid_step_rise_time")] == pytest.approx(-1.0, abs=1e-3)
