"""Orifice functions: closed forms, derivatives, vectorisation."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from engine import orifice as o
from engine.model import _coefficients
from engine.parameters import PAPER_VALVE
from engine.quasi_static import _pilot_pressure_difference

P = PAPER_VALVE.pilot
DP = 20.5e6


def test_signed_sqrt_limits_and_derivative():
    d = np.array([-1e6, -1e3, 0.0, 1e3, 4e6])
    s = o.signed_sqrt(d)
    assert_allclose(s[[0, 4]], [-1e3, 2e3], rtol=1e-6)
    assert s[2] == 0.0
    h = 1e-3
    num = (o.signed_sqrt(d + h) - o.signed_sqrt(d - h)) / (2 * h)
    assert_allclose(o.signed_sqrt_derivative(d), num, rtol=1e-6)
    assert isinstance(o.signed_sqrt(4e6), float)


def test_nozzle_flow_and_derivatives():
    g = np.array([10e-6, 50e-6, -5e-6])
    dp = np.array([3e6, 5e6, 5e6])
    q = o.nozzle_flow(g, dp, P.nozzle_diameter, 0.7, 1070.0)
    expect = (
        0.7 * math.pi * P.nozzle_diameter * np.maximum(g, 0) * np.sqrt(2 * dp / 1070)
    )
    assert_allclose(q, expect, rtol=1e-6)
    dg, dpp = o.nozzle_flow_derivatives(g, dp, P.nozzle_diameter, 0.7, 1070.0)
    h = 1e-9
    num = (o.nozzle_flow(g + h, dp, P.nozzle_diameter, 0.7, 1070.0) - q) / h
    assert_allclose(dg[:2], num[:2], rtol=1e-5)
    assert dg[2] == 0.0
    hp = 1.0
    nump = (o.nozzle_flow(g, dp + hp, P.nozzle_diameter, 0.7, 1070.0) - q) / hp
    assert_allclose(dpp[:2], nump[:2], rtol=1e-4)


def test_eq21_flow_gain_reproduces_table1():
    kqp = o.flow_gain(
        50e-6, P.nozzle_diameter, 0.7, P.fixed_orifice_conductance, DP, 1070.0
    )
    assert kqp == pytest.approx(9.2e-2, rel=2e-3)
    a = o.conductance_ratio(50e-6, P.nozzle_diameter, 0.7, P.fixed_orifice_conductance)
    assert a == pytest.approx(2.62, rel=2e-3)


def test_pressure_gain_is_slope_of_nonlinear_pilot_at_null():
    # analytic: K_p = k_qp/k_cp = 4 a^2 (P_h - P_r) / (x_d0 (1 + a^2)^2) equals the
    # slope of the blocked-load orifice bridge at x_d = 0
    for x0 in (40e-6, 50e-6, 61e-6):
        m = _coefficients(PAPER_VALVE, x0, "nonlinear")
        kp = o.pressure_gain(
            x0, P.nozzle_diameter, 0.7, P.fixed_orifice_conductance, DP
        )
        ratio = o.flow_gain(
            x0, P.nozzle_diameter, 0.7, P.fixed_orifice_conductance, DP, 1070.0
        ) / o.flow_pressure_coefficient(
            x0, P.nozzle_diameter, 0.7, P.fixed_orifice_conductance, DP, 1070.0
        )
        assert ratio == pytest.approx(kp, rel=1e-12)
        h = 1e-9 / m.flapper_length
        slope = (
            _pilot_pressure_difference(np.array([h]), m)[0]
            - _pilot_pressure_difference(np.array([-h]), m)[0]
        ) / (2e-9)
        assert slope == pytest.approx(kp, rel=1e-6)


def test_orifice_flow_vectorised():
    q = o.orifice_flow(np.array([1e-8, 2e-8]), np.array([1e6, 1e6]), 1070.0)
    assert_allclose(q[1], 2 * q[0])
    assert o.orifice_flow_derivative(1e-8, 0.0, 1070.0) > 0


def test_dynamics_rhs_uses_these_flows():
    # the right-hand side inlines the orifice formulas for speed: cross-check them
    from engine import commands as cm
    from engine import model as mo

    rng = np.random.default_rng(7)
    m = _coefficients(PAPER_VALVE, 50e-6, "nonlinear")
    cmd = cm.CurrentCommand.step(0.03)
    for _ in range(50):
        y = np.array(
            [
                rng.uniform(-45e-6, 45e-6) / 0.017,
                rng.uniform(-5, 5),
                rng.uniform(0.6e6, 20e6),
                rng.uniform(0.6e6, 20e6),
                rng.uniform(-100e-6, 100e-6),
                rng.uniform(-0.05, 0.05),
                rng.uniform(0.6e6, 20.9e6),
            ]
        )
        f = mo.rhs(0.1, y, PAPER_VALVE, None, cmd)
        xd = 0.017 * y[0]
        q1 = o.orifice_flow(m.fixed, m.supply - y[2], 1070.0) - o.nozzle_flow(
            50e-6 - xd, y[2] - m.ret, P.nozzle_diameter, 0.7, 1070.0
        )
        expect = 7e9 / (P.end_chamber_volume + 2.87e-5 * y[4]) * (q1 - 2.87e-5 * y[5])
        assert_allclose(f[2], expect, rtol=1e-9)
        edge = PAPER_VALVE.spool.discharge_coefficient * PAPER_VALVE.spool.area_gradient
        qs = o.orifice_flow(edge * max(y[4] - m.overlap, 0.0), m.supply - y[6], 1070.0)
        qr = o.orifice_flow(edge * max(-y[4] - m.overlap, 0.0), y[6] - m.ret, 1070.0)
        assert_allclose(f[6], 7e9 / 4e-4 * (qs - qr), rtol=1e-9, atol=1e-6)
