"""The compiled model and integrator (engine.compiled) mirror the reference path.

The right-hand side and Jacobian are compared with the pure-Python reference at
random states of every preset (so a change of the reference equations that is not
mirrored in the compiled module fails here); the compiled Rosenbrock pair with the
pure-Python one, both against a run at a hundredth of the tolerance.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose

from engine import commands as cm
from engine import compiled
from engine import dynamics as d
from engine import integrators as ig
from engine import jacobian as ja
from engine import model as mo
from engine.exceptions import InputRangeError, IntegrationError
from engine.parameters import PAPER_VALVE, PRESETS, with_overrides

# the same formulas in the same order: agreement to a few units of round-off
ROUNDING = 1e-12

VARIANTS = [
    (name, model, gaps)
    for name in sorted(PRESETS)
    for model in ("nonlinear", "linearised")
    for gaps in ("initial", "two-gap")
]


def _states(valve, gaps, rng: np.random.Generator, n: int) -> np.ndarray:
    """Random states across contact, both stops, both edges and beyond the supply."""
    r = valve.pilot.flapper_length
    x0 = max(gaps)
    sp = valve.spool
    ph, pr = valve.supply.supply_pressure, valve.supply.return_pressure
    lo = np.array([-1.5 * x0 / r, -50.0, pr - 1e6, pr - 1e6, 0.0, -0.2, pr - 1e6])
    hi = np.array([1.5 * x0 / r, 50.0, ph + 1e6, ph + 1e6, 0.0, 0.2, ph + 1e6])
    lo[4] = -1.5 * sp.stroke_negative
    hi[4] = 1.5 * sp.stroke_positive
    y = lo + (hi - lo) * rng.random((n, 7))
    # a few exactly at rest and just inside the contact and stop ramps
    y[0] = mo._initial(mo._coefficients(valve, gaps, "nonlinear"))
    y[1, 0] = (gaps[0] + 0.3e-6) / r
    y[1, 4] = sp.stroke_positive + 0.4e-6
    y[2, 0] = -(gaps[1] + 0.6e-6) / r
    y[2, 4] = -sp.stroke_negative - 0.2e-6
    return y


def _gaps(valve, kind: str) -> tuple[float, float]:
    x = valve.pilot.initial_clearance
    return (x, x) if kind == "initial" else (1.3 * x, 0.9 * x)


@pytest.mark.parametrize(("name", "model", "gaps"), VARIANTS)
def test_compiled_rhs_and_jacobian_mirror_the_reference(name, model, gaps) -> None:
    rng = np.random.default_rng(VARIANTS.index((name, model, gaps)))
    for valve in (
        PRESETS[name],
        with_overrides(PRESETS[name], {"spool.friction_force": 3.0}),
    ):
        g = _gaps(valve, gaps)
        m = mo._coefficients(valve, g, model)
        k = compiled.fold(compiled.pack(m))
        f = np.empty(7)
        j = np.empty((7, 7))
        for y in _states(valve, g, rng, 40):
            t, i0, slope, t0 = 0.013, 0.021, 0.6, 0.004
            ref_f = np.array(mo._rhs_t(y, t, i0, slope, t0, m))
            compiled.rhs(y, t, i0, slope, t0, k, f)
            # round-off of a sum scales with its largest term: the state's rate
            assert_allclose(
                f, ref_f, rtol=ROUNDING, atol=ROUNDING * np.abs(ref_f).max()
            )
            ref_j = ja._jac_t(y, t, i0, slope, t0, m)
            compiled.jac(y, k, j)
            scale = np.abs(ref_j).max(axis=1, keepdims=True)
            assert np.all(np.abs(j - ref_j) <= ROUNDING * scale)


def _units(valve, n: int, seed: int):
    """``n`` units of a type: its toleranced parameters each within ±15 %."""
    rng = np.random.default_rng(seed)
    names = ("torque_motor.spool_feedback_stiffness", *valve.tolerances.parameters)
    out = [valve]
    for _ in range(n - 1):
        factors = 1.0 + 0.15 * (2.0 * rng.random(len(names)) - 1.0)
        values = {p: _value(valve, p) * f for p, f in zip(names, factors, strict=True)}
        out.append(with_overrides(valve, values))
    return out


def _value(valve, dotted: str) -> float:
    component, attr = dotted.split(".")
    return float(getattr(getattr(valve, component), attr))


@pytest.mark.parametrize(("name", "model", "gaps"), VARIANTS)
def test_compiled_rest_state_mirrors_the_reference(name, model, gaps) -> None:
    # the nested bisection of the rest with a spool feedback spring: the same
    # steps (a square differing in its last bit, libm's pow against a product,
    # may move a halving's side at the root)
    for valve in _units(PRESETS[name], 6, VARIANTS.index((name, model, gaps))):
        m = mo._coefficients(valve, _gaps(valve, gaps), model)
        th, xv = mo._wired_rest_angle(m)
        got_th, got_xv = compiled.rest_angle(compiled.pack(m))
        assert got_th == pytest.approx(th, rel=ROUNDING, abs=1e-15)
        assert got_xv == pytest.approx(xv, rel=ROUNDING, abs=1e-18)
        # the rest state uses it with a spring (without one the flapper is centred)
        assert mo._initial(m)[0] == (got_th if m.spool_feedback else 0.0)


@pytest.mark.parametrize(("name", "model", "gaps"), VARIANTS)
def test_compiled_equilibrium_angle_mirrors_the_reference(name, model, gaps) -> None:
    # bisection then Newton steps against the reference's 60 halvings: the same
    # root to its last bits, through contact (beyond +-120 mA) and at 0 mA
    from engine import quasi_static as qs

    currents = np.concatenate([np.linspace(-0.2, 0.2, 801), [0.0, 0.06]])
    for valve in _units(PRESETS[name], 4, VARIANTS.index((name, model, gaps))):
        m = mo._coefficients(valve, _gaps(valve, gaps), model)
        ref = qs._equilibrium_angle_reference(currents, m)
        got = qs._equilibrium_angle(currents, m)
        assert np.all(np.abs(got - ref) <= ROUNDING * np.abs(ref).max())
        assert got[-2] == pytest.approx(ref[-2], abs=ROUNDING * abs(ref[-1]))


@pytest.mark.parametrize(("model", "gaps"), [v[1:] for v in VARIANTS[:4]])
def test_compiled_wired_sweep_mirrors_the_reference(model, gaps) -> None:
    # the quasi-static sweep with a spool feedback spring: the compiled angles
    # and branches against the numpy reference, both branches, past the rated
    # current (the cavity at the supply) and back
    from engine import quasi_static as qs

    steel = PRESETS["nfpsv-steel"]
    currents = np.linspace(0.0, 0.09, 241)
    for valve in _units(steel, 4, VARIANTS.index(("nfpsv-steel", model, gaps))):
        m = mo._coefficients(valve, _gaps(valve, gaps), model)
        pb0 = mo._initial(m)[6]
        ref = qs._wired_sweep(currents, m, pb0, True, reference=True)
        got = qs._wired_sweep(currents, m, pb0, True)
        for a, b in zip(got, ref, strict=True):
            assert np.all(np.abs(a - b) <= ROUNDING * np.abs(b).max())


def _err(res, ref) -> np.ndarray:
    """Largest deviation of each state, relative to its range in the reference."""
    span = np.ptp(ref.states, axis=0) + ig._SCALE * 1e-9
    return np.abs(res.states - ref.states).max(axis=0) / span


@pytest.mark.parametrize(
    ("valve", "clearance", "model"),
    [
        (PAPER_VALVE, None, "nonlinear"),
        (PAPER_VALVE, (58e-6, 49e-6), "nonlinear"),
        (PRESETS["nfpsv-steel"], None, "linearised"),
    ],
)
@pytest.mark.parametrize("tol", [1e-3, 1e-4])
def test_compiled_pair_equals_the_reference_pair_within_its_error(
    valve, clearance, model, tol
) -> None:
    cmd = cm.CurrentCommand.square_wave(0.06, 0.05)
    kw = {"clearance": clearance, "model": model, "points": 401}
    fine = d.simulate(
        valve, cmd, 0.1, rtol=tol / 100, atol=tol / 100, method="bdf", **kw
    )
    py = d.simulate(valve, cmd, 0.1, rtol=tol, atol=tol, method="rosenbrock", **kw)
    cc = d.simulate(valve, cmd, 0.1, rtol=tol, atol=tol, method="compiled", **kw)
    assert cc.method == "compiled"
    err_py = _err(py, fine)
    # the two run the same scheme: they differ by far less than its own error
    assert np.all(_err(cc, py) <= 0.1 * err_py.max())
    assert _err(cc, fine).max() <= 1.1 * err_py.max()
    assert cc.steps == pytest.approx(py.steps, rel=0.02)
    assert np.array_equal(cc.current, cmd.current(cc.t))


@pytest.mark.parametrize("tol", [1e-3, 1e-4])
def test_compiled_error_is_no_larger_than_lsoda_at_the_same_tolerance(tol) -> None:
    # the local tolerance c tol^1.5 (integrators._local_tolerance) makes the
    # order-2 pair's global error on the paper's pulse about LSODA's
    cmd = cm.CurrentCommand.square_wave()
    fine = d.simulate(
        PAPER_VALVE, cmd, 0.4, rtol=tol / 100, atol=tol / 100, method="bdf"
    )
    bdf = d.simulate(PAPER_VALVE, cmd, 0.4, rtol=tol, atol=tol, method="bdf")
    cc = d.simulate(PAPER_VALVE, cmd, 0.4, rtol=tol, atol=tol)
    e_bdf = np.abs(bdf.brake_pressure - fine.brake_pressure).max()
    e_cc = np.abs(cc.brake_pressure - fine.brake_pressure).max()
    assert e_cc <= 1.25 * e_bdf


def test_breakpoints_and_dense_output() -> None:
    # jumps, ramps and a breakpoint on an output time: the current is sampled as
    # the command's, and the states agree with the reference pair through them
    cmd = cm.CurrentCommand.piecewise_linear(
        [0.0, 0.01, 0.01, 0.025, 0.04, 0.04], [0.0, 0.02, 0.05, 0.05, -0.01, 0.03]
    )
    fine = d.simulate(
        PAPER_VALVE, cmd, 0.05, points=501, rtol=1e-6, atol=1e-6, method="bdf"
    )
    py = d.simulate(PAPER_VALVE, cmd, 0.05, points=501, method="rosenbrock")
    cc = d.simulate(PAPER_VALVE, cmd, 0.05, points=501)
    assert np.array_equal(cc.current, cmd.current(cc.t))
    assert np.all(_err(cc, py) <= 0.1 * _err(py, fine).max())


def test_compiled_failure_raises() -> None:
    cmd = cm.CurrentCommand.square_wave(0.06, 0.05)
    with pytest.raises(IntegrationError, match="more than 20 steps"):
        d.simulate(PAPER_VALVE, cmd, 0.1, points=2, max_steps=20)


def test_batch_equals_one_by_one_whatever_the_thread_count() -> None:
    cmd = cm.CurrentCommand.square_wave(0.06, 0.02)
    gaps = [(x, x) for x in np.linspace(45e-6, 80e-6, 7)] + [(60e-6, 50e-6)]
    ms = [mo._coefficients(PAPER_VALVE, g, "nonlinear") for g in gaps]
    c = np.array([compiled.pack(m) for m in ms])
    y0 = np.array([mo._initial(m) for m in ms])
    seg = compiled.segments_array(cmd.segments(0.0, 0.04))
    t_out = np.linspace(0.0, 0.04, 81)
    tol = ig._local_tolerance(1e-4)
    runs = []
    for threads in (1, numba.config.NUMBA_NUM_THREADS):
        numba.set_num_threads(threads)
        out = np.empty((len(ms), len(t_out), 7))
        counts = np.zeros((len(ms), 5), dtype=np.int64)
        reached = np.empty(len(ms))
        compiled.integrate_batch(
            c, seg, y0, ig._SCALE, tol, tol, 10_000, t_out, out, counts, reached
        )
        runs.append(out)
        assert np.all(counts[:, 4] == compiled.OK)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert np.array_equal(runs[0], runs[1])
    for p, m in enumerate(ms):
        one, *_ = ig._integrate_compiled(
            m, cmd, mo._initial(m), t_out, tol, tol, 10_000
        )
        assert np.array_equal(one, runs[0][p])


def test_simulate_batch_is_simulate_for_each_problem() -> None:
    cmd = cm.CurrentCommand.square_wave(0.06, 0.03)
    steel = PRESETS["nfpsv-steel"]
    problems = [
        (PAPER_VALVE, None),
        (PAPER_VALVE, 63e-6),
        (PAPER_VALVE, (58e-6, 49e-6)),
        (with_overrides(PAPER_VALVE, {"spool.friction_force": 3.0}), 52e-6),
        (steel, None),
    ]
    batch = d.simulate_batch(problems, cmd, 0.05, points=101)
    assert len(batch) == len(problems)
    for (valve, clearance), got in zip(problems, batch, strict=True):
        one = d.simulate(valve, cmd, 0.05, clearance=clearance, points=101)
        assert np.array_equal(got.states, one.states)
        assert np.array_equal(got.current, one.current)
        assert got.clearance_by_nozzle == one.clearance_by_nozzle
        assert (got.steps, got.function_evaluations) == (
            one.steps,
            one.function_evaluations,
        )
    with pytest.raises(InputRangeError, match="clearance"):
        d.simulate_batch([(PAPER_VALVE, None), (PAPER_VALVE, -1e-6)], cmd, 0.05)
    with pytest.raises(InputRangeError, match="problems"):
        d.simulate_batch([], cmd, 0.05)
    with pytest.raises(IntegrationError, match="more than 20 steps"):
        d.simulate_batch([(PAPER_VALVE, None)], cmd, 0.05, points=2, max_steps=20)


def test_measurement_pulses_in_one_batch_are_the_pulses_one_by_one() -> None:
    from engine import measurements

    units = measurements.unit_parameter_draws(PAPER_VALVE, 2)
    problems = [(v, x) for v in (PAPER_VALVE, *units) for x in (50e-6, 57e-6)]
    problems.append((PRESETS["nfpsv-steel"], (55e-6, 47e-6)))
    batch = measurements._pulses(problems)
    assert batch == [measurements._pulse(v, x) for v, x in problems]
