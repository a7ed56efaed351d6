"""Dynamics: contract, Jacobian, integrator accuracy, conservation, bad input."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from engine import commands as cm
from engine import dynamics as d
from engine import integrators as ig
from engine import jacobian as ja
from engine import model as mo
from engine import quasi_static as qs
from engine.exceptions import InputRangeError, IntegrationError
from engine.orifice import orifice_flow
from engine.parameters import PAPER_VALVE, STEEL_VALVE, with_overrides

X0 = PAPER_VALVE.pilot.initial_clearance


@pytest.fixture(scope="module")
def pulse():
    return d.simulate(PAPER_VALVE, cm.CurrentCommand.square_wave(), 0.4)


def test_state_names_contract():
    assert mo.STATE_NAMES == (
        "flapper_angle",
        "flapper_angular_velocity",
        "nozzle_pressure_1",
        "nozzle_pressure_2",
        "spool_position",
        "spool_velocity",
        "brake_pressure",
    )


def test_current_command_constructors_and_evaluation():
    sq = cm.CurrentCommand.square_wave()
    assert sq.breakpoints == (0.0, 0.2)
    assert sq(-1.0) == 0.0
    assert sq(0.0) == pytest.approx(0.06)  # right-continuous at the edge
    assert sq(0.1) == pytest.approx(0.06)
    assert sq(0.2) == 0.0
    assert_allclose(sq.current(np.array([0.05, 0.25])), [0.06, 0.0])
    tri = cm.CurrentCommand.triangle(0.06, 1.2e-3)
    assert tri.breakpoints == (0.0, 50.0, 100.0)
    assert tri(25.0) == pytest.approx(0.03)
    st = cm.CurrentCommand.step(0.03, start=0.01)
    assert st(0.005) == 0.0
    assert st(0.02) == pytest.approx(0.03)
    pwl = cm.CurrentCommand.piecewise_linear([0, 1, 2], [0, 0.01, 0.0])
    assert pwl(1.5) == pytest.approx(0.005)


def test_simulation_result_fields(pulse):
    n = len(pulse.t)
    assert n == 4001  # default grid: one sample per 0.1 ms
    for name in (
        "current",
        "brake_pressure",
        "flapper_offset",
        "spool_position",
        "nozzle_pressure_1",
        "nozzle_pressure_2",
    ):
        assert getattr(pulse, name).shape == (n,)
    assert pulse.clearance == X0
    assert pulse.model == "nonlinear"
    assert_allclose(pulse.flapper_offset, pulse.states[:, 0] * 0.017)
    r = d.simulate(PAPER_VALVE, cm.CurrentCommand.step(0.03), 0.01, points=11)
    assert len(r.t) == 11


def test_jacobian_matches_finite_differences(pulse):
    cmd = pulse.command
    for k in (5, 30, 120, 600, 2005, 2300):
        y = pulse.states[k]
        t = float(pulse.t[k])
        jac = ja.jacobian(t, y, PAPER_VALVE, None, cmd)
        num = np.zeros((7, 7))
        for j in range(7):
            h = 1e-7 * ig._SCALE[j]
            yp, ym = y.copy(), y.copy()
            yp[j] += h
            ym[j] -= h
            fp = mo.rhs(t, yp, PAPER_VALVE, None, cmd)
            fm = mo.rhs(t, ym, PAPER_VALVE, None, cmd)
            num[:, j] = (fp - fm) / (2 * h)
        scale = np.outer(1 / ig._SCALE, ig._SCALE)
        assert_allclose(
            jac * scale, num * scale, rtol=1e-4, atol=1e-3 * np.abs(num * scale).max()
        )


@pytest.mark.parametrize("model", ["nonlinear", "linearised"])
@pytest.mark.parametrize(
    "y",
    [
        # flapper pressed into nozzle 1 / nozzle 2 (contact), spool on either stop
        [52.5e-6 / 0.017, 0.3, 6e6, 2e6, 115.5e-6, 0.01, 10e6],
        [-52.5e-6 / 0.017, -0.2, 2e6, 6e6, -113.5e-6, -0.02, 5e6],
        [10e-6 / 0.017, 1.0, 4e6, 3e6, -60e-6, 0.05, 20.9e6],
    ],
)
def test_jacobian_in_contact_and_on_stops(y, model):
    y = np.array(y)
    cmd = cm.CurrentCommand.step(0.06)
    jac = ja.jacobian(0.1, y, PAPER_VALVE, None, cmd, model=model)
    num = np.zeros((7, 7))
    for j in range(7):
        h = 1e-8 * ig._SCALE[j]
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        num[:, j] = (
            mo.rhs(0.1, yp, PAPER_VALVE, None, cmd, model=model)
            - mo.rhs(0.1, ym, PAPER_VALVE, None, cmd, model=model)
        ) / (2 * h)
    scale = np.outer(1 / ig._SCALE, ig._SCALE)
    assert_allclose(
        jac * scale, num * scale, rtol=1e-4, atol=1e-6 * np.abs(num * scale).max()
    )


def test_integrator_matches_scipy_radau_reference():
    # A tight Radau solution of the same right-hand side is the reference.
    cmd = cm.CurrentCommand.square_wave(0.06, 0.05)
    ours = d.simulate(PAPER_VALVE, cmd, 0.1, points=101)
    m = mo._coefficients(PAPER_VALVE, X0, "nonlinear")
    y = mo._initial(m)
    out = []
    for a, b, ia, _slope in cmd.segments(0.0, 0.1):
        sol = solve_ivp(
            lambda t, yy, ia=ia: mo._rhs_list(yy, ia, m),
            (a, b),
            y,
            method="Radau",
            jac=lambda t, yy, ia=ia: ja._jac_array(yy, ia, m),
            rtol=1e-8,
            atol=1e-8 * ig._SCALE,
            dense_output=True,
        )
        assert sol.success
        y = sol.y[:, -1]
        tt = ours.t[(ours.t >= a) & (ours.t < b)]
        out.append(sol.sol(tt).T)
    out.append(y[None, :])
    ref = np.vstack(out)
    assert_allclose(ours.brake_pressure, ref[:, 6], atol=0.02e6)
    assert_allclose(ours.flapper_offset, ref[:, 0] * 0.017, atol=0.3e-6)


def test_brake_cavity_conserves_volume():
    # V_t/E_y * (P_b(T) - P_b(0)) equals the integrated net metering flow.
    res = d.simulate(
        PAPER_VALVE,
        cm.CurrentCommand.step(0.06),
        0.08,
        points=80001,
        rtol=1e-6,
        atol=1e-6,
    )
    m = mo._coefficients(PAPER_VALVE, X0, "nonlinear")
    xv, pb = res.spool_position, res.brake_pressure
    edge = m.edge
    qs = orifice_flow(edge * np.maximum(xv - m.overlap, 0), m.supply - pb, 1070.0)
    qr = orifice_flow(edge * np.maximum(-xv - m.overlap, 0), pb - m.ret, 1070.0)
    net = np.trapezoid(qs - qr, res.t)
    stored = PAPER_VALVE.brake.volume / PAPER_VALVE.oil.bulk_modulus * (pb[-1] - pb[0])
    assert stored > 0
    assert_allclose(net, stored, rtol=1e-3)


def test_initial_state_is_an_equilibrium():
    y0 = mo.initial_state(PAPER_VALVE)
    f = mo.rhs(0.0, y0, PAPER_VALVE, None, cm.CurrentCommand.step(0.0))
    assert_allclose(f / ig._SCALE, 0.0, atol=1e-6)
    assert y0[4] == pytest.approx(-PAPER_VALVE.spool.spring_preload / 23.18e3)


def test_linearised_model_runs_and_agrees_near_null():
    # small current: the linearised pilot matches the orifice model closely
    cmd = cm.CurrentCommand.step(0.01)
    a = d.simulate(PAPER_VALVE, cmd, 0.05, points=51)
    b = d.simulate(PAPER_VALVE, cmd, 0.05, points=51, model="linearised")
    assert b.model == "linearised"
    assert_allclose(b.flapper_offset[-1], a.flapper_offset[-1], rtol=0.05)


def test_settled_state_matches_long_dynamic_hold():
    # a step settles inside the hysteresis band between the two quasi-static branches
    up = qs.settled_state(PAPER_VALVE, 0.04)
    down = qs.settled_state(PAPER_VALVE, 0.04, branch="falling")
    assert down.brake_pressure - up.brake_pressure == pytest.approx(
        2 * 23.18e3 * PAPER_VALVE.spool.overlap / 3.74e-6, rel=1e-3
    )
    r = d.simulate(PAPER_VALVE, cm.CurrentCommand.step(0.04), 0.5, points=11)
    assert up.brake_pressure - 1e4 <= r.brake_pressure[-1] <= down.brake_pressure + 1e4
    assert_allclose(r.flapper_offset[-1], up.flapper_offset, rtol=0.01)
    f = mo.rhs(0.5, up.state, PAPER_VALVE, None, cm.CurrentCommand.step(0.04))
    assert_allclose(f[[0, 1, 4, 5, 6]] / ig._SCALE[[0, 1, 4, 5, 6]], 0.0, atol=1e-3)


@pytest.mark.parametrize("valve", [PAPER_VALVE, STEEL_VALVE], ids=lambda v: v.name)
def test_static_solver_matches_slow_sweep(valve):
    # the algebraic quasi-static solver against the paper's 1.2 mA/s dynamic sweep
    # 0 -> 60 -> 0 mA (100 s simulated); nfpsv-steel with its spool feedback spring
    from engine.metrics import static_metrics

    cur = np.linspace(0.0, 0.06, 1201)
    sc = qs.static_characteristic(valve, cur)
    r = d.simulate(valve, cm.CurrentCommand.triangle(0.06, 1.2e-3), 100.0, points=20001)
    up, down = r.t <= 50.0, r.t >= 50.0
    rising = np.interp(cur, r.current[up], r.brake_pressure[up])
    falling = np.interp(cur, r.current[down][::-1], r.brake_pressure[down][::-1])
    assert_allclose(rising[80:1100], sc.rising[80:1100], atol=0.01 * 21e6)
    assert_allclose(falling[80:1100], sc.falling[80:1100], atol=0.01 * 21e6)
    dyn = qs.StaticCharacteristic(
        cur, rising, falling, cur * 0, cur * 0, cur * 0, sc.clearance, "nonlinear"
    )
    kw = {"desired_pressure": 21e6, "return_pressure": 0.5e6}
    a, b = static_metrics(sc, **kw), static_metrics(dyn, **kw)
    assert a.dead_zone == pytest.approx(b.dead_zone, abs=0.02e-3)
    assert a.hysteresis == pytest.approx(b.hysteresis, abs=0.002)
    assert a.linearity == pytest.approx(b.linearity, abs=0.002)


def test_integration_failure_raises_not_garbage():
    with pytest.raises(IntegrationError, match="steps"):
        d.simulate(PAPER_VALVE, cm.CurrentCommand.square_wave(), 0.4, max_steps=20)


def test_flapper_contact_bounded():
    # a huge current drives the flapper onto nozzle 1; contact keeps it there
    r = d.simulate(PAPER_VALVE, cm.CurrentCommand.step(0.3), 0.02, points=201)
    assert r.flapper_offset.max() < X0 + 5e-6  # penalty contact: a few um of give
    assert r.flapper_offset[-1] < X0 + 1e-6


@pytest.mark.parametrize("bad", [0.0, -1e-6, 1.01e-4, math.nan, math.inf])
def test_bad_clearance_raises(bad):
    cmd = cm.CurrentCommand.square_wave()
    with pytest.raises(InputRangeError, match="clearance") as info:
        d.simulate(PAPER_VALVE, cmd, 0.4, clearance=bad)
    assert "clearance" in info.value.allowed
    with pytest.raises(InputRangeError, match="clearance"):
        qs.static_characteristic(PAPER_VALVE, [0.0, 0.01], clearance=bad)
    with pytest.raises(InputRangeError, match="clearance"):
        qs.settled_state(PAPER_VALVE, 0.06, bad)
    with pytest.raises(InputRangeError, match="clearance"):
        mo.rhs(0.0, mo.initial_state(PAPER_VALVE), PAPER_VALVE, bad, cmd)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"duration": 0.0}, "duration"),
        ({"duration": math.nan}, "duration"),
        ({"points": 1}, "points"),
        ({"rtol": 0.5}, "rtol"),
        ({"model": "linear"}, "model"),
    ],
)
def test_bad_simulate_arguments_raise(kwargs, name):
    args = {"duration": 0.1, **kwargs}
    with pytest.raises(InputRangeError) as info:
        d.simulate(PAPER_VALVE, cm.CurrentCommand.step(0.06), **args)
    assert info.value.name == name


def test_bad_commands_and_grids_raise():
    with pytest.raises(InputRangeError, match="times"):
        cm.CurrentCommand.piecewise_linear([0.0, 0.2, 0.1], [0, 1, 2])
    with pytest.raises(InputRangeError, match="times"):
        cm.CurrentCommand((0.0, 0.1, 0.1, 0.1), (0, 1, 2, 3))
    with pytest.raises(InputRangeError, match="currents"):
        cm.CurrentCommand((0.0, 0.1), (0.0,))
    with pytest.raises(InputRangeError, match="currents"):
        cm.CurrentCommand((0.0,), (math.nan,))
    with pytest.raises(InputRangeError, match="width"):
        cm.CurrentCommand.square_wave(width=0.0)
    with pytest.raises(InputRangeError, match="rate"):
        cm.CurrentCommand.triangle(0.06, -1.0)
    with pytest.raises(InputRangeError, match="currents"):
        qs.static_characteristic(PAPER_VALVE, [0.0, 0.02, 0.01])
    with pytest.raises(InputRangeError, match="currents"):
        qs.static_characteristic(PAPER_VALVE, [0.0, math.nan])
    with pytest.raises(InputRangeError, match="current"):
        qs.settled_state(PAPER_VALVE, -0.01)
    with pytest.raises(InputRangeError, match="y"):
        mo.rhs(0.0, [0.0] * 6, PAPER_VALVE, None, cm.CurrentCommand.step(0.0))


def test_clearance_limit_follows_the_valve():
    big = with_overrides(PAPER_VALVE, {"pilot.initial_clearance": 80e-6})
    assert mo.check_clearance(big, 150e-6) == 150e-6
    with pytest.raises(InputRangeError):
        mo.check_clearance(PAPER_VALVE, 150e-6)


def test_current_scalar_and_vector_paths_agree():
    commands = (
        cm.CurrentCommand.square_wave(),
        cm.CurrentCommand.triangle(0.06, 1.2e-3),
        cm.CurrentCommand.step(0.03, 0.01),
        cm.CurrentCommand.piecewise_linear([0, 1, 1, 2], [0, 1, 2, 0]),
    )
    for c in commands:
        ts = np.concatenate([np.linspace(-1, 120, 2001), np.array(c.times)])
        scalar = np.array([c.current(float(x)) for x in ts])
        assert_allclose(c.current(ts), scalar, atol=1e-15)


def test_tiny_pulse_width_is_handled():
    # a sub-denormal pulse is a valid (if useless) command: no division by zero
    cmd = cm.CurrentCommand.square_wave(0.06, 1e-320)
    assert cmd.segments(0.0, 0.01)[-1][3] == 0.0
    r = d.simulate(PAPER_VALVE, cmd, 0.01, points=11)
    assert_allclose(r.brake_pressure, PAPER_VALVE.supply.return_pressure, atol=1.0)
    with pytest.raises(InputRangeError, match="duration"):
        d.simulate(PAPER_VALVE, cmd, 1e-12)


def test_rosenbrock_and_bdf_agree():
    cmd = cm.CurrentCommand.square_wave(0.06, 0.05)
    a = d.simulate(PAPER_VALVE, cmd, 0.1, points=201, method="bdf")
    b = d.simulate(PAPER_VALVE, cmd, 0.1, points=201, method="rosenbrock")
    assert a.method == "bdf"
    assert b.method == "rosenbrock"
    assert_allclose(b.brake_pressure, a.brake_pressure, atol=0.03e6)
    assert_allclose(b.flapper_offset, a.flapper_offset, atol=0.3e-6)
    with pytest.raises(IntegrationError, match="steps"):
        d.simulate(PAPER_VALVE, cmd, 0.1, method="rosenbrock", max_steps=20)
    with pytest.raises(InputRangeError, match="method"):
        d.simulate(PAPER_VALVE, cmd, 0.1, method="euler")


def test_rhs_contact_torque_is_the_penalty_law():
    # engine.contact.penalty_force is the law the compiled rhs inlines: on the ramp
    # and past it, the flapper's acceleration carries r * F / J_a of the contact.
    from engine.contact import CONTACT_RAMP, penalty_force

    m = mo._coefficients(PAPER_VALVE, X0, "nonlinear")
    r = m.flapper_length
    for pen in (0.3 * CONTACT_RAMP, 4.0 * CONTACT_RAMP):
        th, om = (X0 + pen) / r, 0.2
        y = np.array([th, om, 9e6, 3e6, 0.0, 0.0, 0.0])
        f = mo.rhs(0.0, y, PAPER_VALVE, None, cm.CurrentCommand.step(0.0))
        free = -m.net_stiffness * th - m.armature_damping * om
        free -= r * m.nozzle_area * (y[2] - y[3])
        force = penalty_force(pen, r * om, m.contact_k, m.contact_c)
        assert force < 0.0
        assert_allclose(f[1], (free + r * force) / m.inertia, rtol=1e-9)
    assert penalty_force(-1e-6, 1.0, 1e6, 1.0) == 0.0
