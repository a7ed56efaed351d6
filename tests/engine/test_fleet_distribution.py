"""The fleet Monte Carlo (engine.fleet.fleet_life_distribution) and the failure
count of failed valves (FleetRemainingLife.failure_flight_cycles)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from engine.fleet import (
    FLEET_DRAWS,
    QUANTILE_LEVELS,
    fleet_life_distribution,
    fleet_remaining_life,
)
from engine.forecast import Forecast, failure_threshold_clearance
from engine.life import valve_depth_per_cycle
from engine.parameters import get_preset
from engine.uncertainty import Uncertainty, remaining_life_distribution
from engine.units import MICROMETRE
from tests import accuracy

VT = get_preset("nfpsv-paper")
TH = failure_threshold_clearance(VT)
K = valve_depth_per_cycle(VT)


def _fleet(n_valves: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    cycles: list[float] = []
    levels: list[float] = []
    offsets = [0]
    as_of = []
    for v in range(n_valves):
        m = 1 + v % 6
        c = np.sort(rng.choice(np.arange(0, 8000, 100), m, replace=False))
        cycles += [float(x) for x in c]
        levels += [float(x) for x in rng.integers(5, 10, m)]
        offsets.append(len(cycles))
        as_of.append(float(c[-1]) + 500.0)
    return cycles, levels, np.asarray(offsets), np.asarray(as_of)


@pytest.mark.parametrize("scenario", ["hold", "schedule"])
def test_fleet_quantiles_agree_with_the_per_valve_monte_carlo(scenario):
    cycles, levels, off, as_of = _fleet(12)
    fc = Forecast(scenario=scenario)  # type: ignore[arg-type]
    res = fleet_life_distribution(
        VT,
        cycles,
        levels,
        off,
        as_of_cycles=as_of,
        forecast=fc,
        threshold=TH,
        depth_per_cycle=K,
    )
    assert res.uncertainty.draws == FLEET_DRAWS
    for v in range(12):
        a, b = off[v], off[v + 1]
        one = remaining_life_distribution(
            VT,
            cycles[a:b],
            levels[a:b],
            as_of_cycles=as_of[v],
            forecast=fc,
            threshold=TH,
            depth_per_cycle=K,
        )
        for q, ref in (
            (0.05, one.remaining_p05),
            (0.5, one.remaining_p50),
            (0.95, one.remaining_p95),
        ):
            got = res.quantile(q)[v]
            assert got == pytest.approx(ref, rel=0.12, abs=400), (v, q)
        # within 3 standard errors of the fleet's plain Monte Carlo share (the
        # per-valve answer is the quasi-Monte Carlo one, accurate to ~0.005)
        p = one.probability_failed
        tol = 3.0 * math.sqrt(max(p * (1.0 - p), 0.01) / FLEET_DRAWS) + 0.005
        assert res.probability_failed[v] == pytest.approx(p, abs=tol)
        assert res.deterministic.remaining_flight_cycles_exact[v] == pytest.approx(
            one.deterministic.remaining_flight_cycles, abs=1.0
        )


def test_blocks_change_nothing_and_the_grid_is_monotone():
    cycles, levels, off, as_of = _fleet(40, seed=3)
    kw = {"as_of_cycles": as_of, "threshold": TH, "depth_per_cycle": K}
    one = fleet_life_distribution(VT, cycles, levels, off, block=1, **kw)
    big = fleet_life_distribution(VT, cycles, levels, off, block=512, **kw)
    np.testing.assert_array_equal(one.quantiles, big.quantiles)
    assert np.all(np.diff(big.quantiles, axis=1) >= 0)
    np.testing.assert_array_equal(big.levels, QUANTILE_LEVELS)
    np.testing.assert_allclose(big.quantile(0.05), big.quantiles[:, 5])


def test_probability_within_inverts_the_quantiles():
    cycles, levels, off, as_of = _fleet(20, seed=5)
    res = fleet_life_distribution(
        VT, cycles, levels, off, as_of_cycles=as_of, threshold=TH, depth_per_cycle=K
    )
    for q in (0.1, 0.3, 0.5, 0.9):
        p = res.probability_within(res.quantile(q))
        alive = res.quantile(q) > 0
        np.testing.assert_allclose(p[alive], q, atol=0.011)
    assert np.all(res.probability_within(1e12) == 1.0)
    np.testing.assert_array_equal(res.probability_within(-1.0), res.probability_failed)


def test_probability_within_matches_a_count_of_the_draws():
    """One valve, hold: P(remaining <= n) against the draws recomputed by hand."""
    u = Uncertainty(draws=FLEET_DRAWS)
    res = fleet_life_distribution(
        VT,
        [0.0, 2000.0],
        [7.0, 8.0],
        np.array([0, 2]),
        as_of_cycles=2500.0,
        threshold=TH,
        depth_per_cycle=K,
        uncertainty=u,
    )
    rng = np.random.default_rng(u.seed)
    f = np.exp(u.erosion_sigma_ln * rng.standard_normal(u.draws))
    th = TH + u.threshold_sigma * rng.standard_normal(u.draws)
    e = u.level_halfwidth * rng.uniform(-1.0, 1.0, u.draws)
    ln2 = np.log(2.0)
    between = 2000.0 * 2.0 ** (7 - 6) * (2.0 - 1.0) / ln2  # level 7 -> 8 linearly
    expo = between + 500.0 * 2.0 ** (8 + e - 6)
    x = VT.pilot.initial_clearance + K * f * expo
    left = np.maximum((th - x) / (K * f), 0.0) / 2.0 ** (8 + e - 6)
    for n in (500.0, 2000.0, 6000.0):
        assert res.probability_within(n)[0] == pytest.approx(
            np.mean(left <= n), abs=0.012
        )


def _exposure_to(t: float, c0: float, c1: float, a: float, b: float) -> float:
    def rate(c: float) -> float:
        return 2.0 ** (a + (b - a) * (c - c0) / (c1 - c0) - 6.0)

    return quad(rate, c0, t)[0]


def test_failure_count_of_a_failed_valve_is_where_the_threshold_was_crossed():
    x0 = VT.pilot.initial_clearance
    target = (TH - x0) / K  # level-6 cycles of exposure to the threshold
    # valve 0: level 6 from install: crosses at target cycles exactly
    # valve 1: level 6 at 1000, level 10 at c1: crosses between the samples
    c1 = 1000.0 + 0.4 * target
    # valve 2: one sample at level 9 (8x the level-6 rate since install), long
    # after: crosses in the tail
    cycles = [0.0, 1000.0, c1, 100.0]
    levels = [6.0, 6.0, 10.0, 9.0]
    off = np.array([0, 1, 3, 4])
    as_of = np.array([2.0 * target, c1, 100.0 + target])
    res = fleet_remaining_life(
        VT, cycles, levels, off, as_of_cycles=as_of, threshold=TH, depth_per_cycle=K
    )
    assert res.failed.tolist() == [True, True, True]
    assert res.failure_flight_cycles[0] == pytest.approx(target, rel=1e-9)
    expected1 = brentq(
        lambda t: 1000.0 + _exposure_to(t, 1000.0, c1, 6.0, 10.0) - target,
        1000.0,
        c1,
        xtol=1e-6,
    )
    assert res.failure_flight_cycles[1] == pytest.approx(expected1, rel=1e-7)
    assert res.failure_flight_cycles[2] == pytest.approx(
        100.0 * 2.0**3 / 2.0**3 + (target - 100.0 * 8.0) / 8.0, rel=1e-9
    )
    # a valve not failed: the as-of count plus the remaining cycles
    ok = fleet_remaining_life(
        VT,
        [0.0],
        [6.0],
        np.array([0, 1]),
        as_of_cycles=100.0,
        threshold=TH,
        depth_per_cycle=K,
    )
    assert ok.failure_flight_cycles[0] == pytest.approx(
        100.0 + ok.remaining_flight_cycles_exact[0]
    )
    # the shipped tables' 61.0156 um, to the point search's bracket
    assert TH / MICROMETRE == pytest.approx(61.015625, abs=accuracy.SEARCH_UM)
