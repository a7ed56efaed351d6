"""The compiled Jacobian fills one array in place; public results never alias it."""

from __future__ import annotations

import numpy as np
import pytest

from engine import commands as cm
from engine import dynamics as d
from engine import jacobian as jac
from engine import model as mo
from engine.parameters import PAPER_VALVE, with_overrides


def test_jacobian_returns_a_new_array_each_call() -> None:
    cmd = cm.CurrentCommand.step(0.06)
    ya = mo.initial_state(PAPER_VALVE)
    yb = np.array([52.5e-6 / 0.017, 0.3, 6e6, 2e6, 115.5e-6, 0.01, 10e6])
    ja = jac.jacobian(0.1, ya, PAPER_VALVE, None, cmd)
    kept = ja.copy()
    jb = jac.jacobian(0.1, yb, PAPER_VALVE, None, cmd)
    assert ja is not jb
    assert np.array_equal(ja, kept)
    assert not np.array_equal(ja, jb)


def test_jacobian_entries_reset_when_contact_and_edges_release() -> None:
    # In contact, on a stop and with an edge open, then back at rest: the state-
    # dependent entries of the reused array must all be rewritten.
    cmd = cm.CurrentCommand.step(0.06)
    rest = mo.initial_state(PAPER_VALVE)
    before = jac.jacobian(0.0, rest, PAPER_VALVE, None, cmd)
    jac.jacobian(
        0.1,
        [52.5e-6 / 0.017, 0.3, 6e6, 2e6, 115.5e-6, 0.01, 10e6],
        PAPER_VALVE,
        None,
        cmd,
    )
    after = jac.jacobian(0.0, rest, PAPER_VALVE, None, cmd)
    assert np.array_equal(before, after)


@pytest.mark.parametrize("velocity", [1e-5, 0.03, 0.5])
def test_jacobian_with_silting_friction_is_finite_and_exact(velocity) -> None:
    # F_f tanh(v/v0): the derivative F_f sech^2(v/v0)/v0 overflowed through
    # math.cosh beyond v/v0 = 710 (0.5 m/s at v0 = 0.1 mm/s); now it is 0 there.
    valve = with_overrides(PAPER_VALVE, {"spool.friction_force": 5.0})
    y = np.array([1e-4, 0.0, 6e6, 5e6, 20e-6, velocity, 8e6])
    cmd = cm.CurrentCommand.step(0.06)
    j = jac.jacobian(0.1, y, valve, None, cmd)
    assert np.all(np.isfinite(j))
    h = 1e-9
    yp, ym = y.copy(), y.copy()
    yp[5] += h
    ym[5] -= h
    num = (
        mo.rhs(0.1, yp, valve, None, cmd)[5] - mo.rhs(0.1, ym, valve, None, cmd)[5]
    ) / (2 * h)
    m = valve.spool
    u = velocity / m.friction_velocity
    exact = (
        -m.damping / m.mass
        - 5.0 / m.mass / m.friction_velocity / np.cosh(min(u, 300)) ** 2
    )
    assert j[5, 5] == pytest.approx(exact, rel=1e-9)
    assert j[5, 5] == pytest.approx(num, rel=1e-5)


def test_simulation_with_silting_friction_runs() -> None:
    valve = with_overrides(PAPER_VALVE, {"spool.friction_force": 5.0})
    res = d.simulate(valve, cm.CurrentCommand.square_wave(), 0.4)
    free = d.simulate(PAPER_VALVE, cm.CurrentCommand.square_wave(), 0.4)
    assert np.all(np.isfinite(res.states))
    # friction slows the spool: the brake pressure rises later, so its mean over
    # the pulse is lower (by ~15 kPa, ten times the solver's ~1.4 kPa at 1e-4; at
    # the end of the pulse both sit at the supply pressure)
    k = int(np.searchsorted(res.t, 0.2)) - 1
    assert res.brake_pressure[:k].mean() < free.brake_pressure[:k].mean() - 5e3
