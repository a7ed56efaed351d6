"""Monte Carlo accuracy and the threshold and level draws."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import engine.uncertainty as uncertainty
from engine.forecast import Forecast
from engine.life import paper_depth_per_cycle
from engine.uncertainty import Uncertainty, remaining_life_distribution
from tests.engine.threshold_spread import spread_threshold

UM = 1e-6
K = paper_depth_per_cycle()
X0 = 50 * UM
TH = 61 * UM
LEVELS = (0.05, 0.5, 0.95)
SPREAD = spread_threshold()
ORDERED = uncertainty.OrderedThreshold.of(SPREAD)


def _plain(n: int, columns: int) -> uncertainty._Draws:
    """Plain pseudo-random draws (the reference), in the layout of the Sobol ones."""
    rng = np.random.default_rng(99)
    return uncertainty._Draws(
        z_factor=rng.standard_normal(n),
        u_calibration=rng.uniform(size=n),
        u_unit=rng.uniform(size=n),
        z_early=rng.standard_normal(n),
        errors=rng.uniform(-1.0, 1.0, size=(columns, n)),
    )


def _sample(case: dict[str, Any], u: Uncertainty) -> Any:
    kw = dict(case)
    cycles, levels = kw.pop("cycles"), kw.pop("levels")
    kw.setdefault("initial_clearance", X0)
    kw.setdefault("depth_per_cycle", K)
    kw.setdefault("threshold", TH)
    return uncertainty._draws(
        None,
        cycles,
        levels,
        0.0,
        kw["initial_clearance"],
        kw.get("as_of_cycles"),
        kw.get("forecast", Forecast()),
        False,
        kw["threshold"],
        kw["depth_per_cycle"],
        None,
        u,
        kw.get("measured"),
        kw.get("threshold_distribution"),
    )


def _arrays(case: dict[str, Any], u: Uncertainty) -> tuple[np.ndarray, ...]:
    s = _sample(case, u)
    return s.x, s.left, s.health


rng = np.random.default_rng(5)
_LONG_C = np.cumsum(rng.integers(50, 200, 40)).astype(float)
_LONG_L = np.clip(np.round(6 + np.cumsum(rng.normal(0, 0.4, 40))), 4, 9)
CASES: dict[str, dict[str, Any]] = {
    # the README's worked example (BV-0042)
    "worked-hold": {
        "cycles": [0, 2000, 4000],
        "levels": [6, 7, 8],
        "as_of_cycles": 5000,
    },
    "worked-schedule": {
        "cycles": [0, 2000, 4000],
        "levels": [6, 7, 8],
        "as_of_cycles": 5000,
        "forecast": Forecast(scenario="schedule"),
    },
    "worked-distribution": {
        "cycles": [0, 2000, 4000],
        "levels": [6, 7, 8],
        "as_of_cycles": 5000,
        "threshold_distribution": ORDERED,
    },
    "upper-bound-measured": {
        "cycles": [0, 2000, 4000],
        "levels": [6, 7.3, 8],
        "as_of_cycles": 5000,
        "measured": [False, True, False],
        "threshold_distribution": ORDERED,
        "reading": "upper_bound",
    },
    "long-history": {
        "cycles": _LONG_C,
        "levels": _LONG_L,
        "as_of_cycles": float(_LONG_C[-1]) + 300,
        "threshold_distribution": ORDERED,
    },
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_default_draws_quantiles_within_0005_of_reference_cdf(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    case = dict(CASES[name])
    reading = case.pop("reading", "centred")
    u = Uncertainty(class_reading=reading)
    assert u.draws == uncertainty.DEFAULT_DRAWS
    quantiles = _sample(case, u).quantiles(np.asarray(LEVELS))
    with monkeypatch.context() as mp:
        mp.setattr(uncertainty, "_sobol_draws", lambda seed, n, cols: _plain(n, cols))
        reference = _arrays(case, Uncertainty(draws=1_000_000, class_reading=reading))
    for what, ref, qs in zip(
        ("clearance", "remaining", "health"), reference, quantiles, strict=True
    ):
        ref = np.sort(ref)
        for level, q in zip(LEVELS, qs, strict=True):
            below = np.searchsorted(ref, q, side="left") / ref.size
            at_or_below = np.searchsorted(ref, q, side="right") / ref.size
            # the reference CDF at the estimate (an interval where it has an atom)
            assert below - 0.005 <= level <= at_or_below + 0.005, (what, level)


def test_plain_monte_carlo_at_the_default_count_misses_the_target() -> None:
    # the reason for Sobol: plain draws at 1024 are off by more than 0.005 at the
    # median for some seed (sigma of the CDF is sqrt(0.25 / 1024) = 0.016)
    case = CASES["worked-distribution"]
    ref = np.sort(_arrays_with(case, Uncertainty(draws=1_000_000), _plain)[1])
    worst = 0.0
    for seed in range(5):
        est = _arrays_with(
            case,
            Uncertainty(),
            lambda n, c, s=seed: _reseed(_plain(n, c), s),
        )[1]
        q = np.quantile(est, 0.5)
        worst = max(worst, abs(np.searchsorted(ref, q) / ref.size - 0.5))
    assert worst > 0.005


def _reseed(d: uncertainty._Draws, seed: int) -> uncertainty._Draws:
    r = np.random.default_rng(1000 + seed)
    n = d.z_factor.size
    return uncertainty._Draws(
        r.standard_normal(n),
        r.uniform(size=n),
        r.uniform(size=n),
        r.standard_normal(n),
        r.uniform(-1.0, 1.0, size=d.errors.shape),
    )


def _arrays_with(
    case: dict[str, Any], u: Uncertainty, source: Any
) -> tuple[np.ndarray, ...]:
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(uncertainty, "_sobol_draws", lambda seed, n, cols: source(n, cols))
        return _arrays(case, u)
    finally:
        mp.undo()


def test_threshold_drawn_from_distribution() -> None:
    # with no erosion spread and no level error, the remaining life is a function
    # of the threshold alone, (th - x0) / k: its quantiles are the threshold's
    none = Uncertainty(erosion_sigma_ln=0.0, level_halfwidth=0.0)
    d = remaining_life_distribution(
        None,
        [0],
        [6],
        initial_clearance=X0,
        depth_per_cycle=K,
        threshold=TH,
        uncertainty=none,
        threshold_distribution=ORDERED,
    )
    pooled = np.sort(SPREAD.draws.ravel())
    for level, got in zip(
        LEVELS, (d.remaining_p05, d.remaining_p50, d.remaining_p95), strict=True
    ):
        th = X0 + got * K
        assert np.searchsorted(pooled, th) / pooled.size == pytest.approx(
            level, abs=0.006
        )
    assert np.quantile(pooled, 0.05) < TH - 3 * UM  # wide, skewed low (the jump)
    # the deterministic answer keeps the nominal threshold
    assert d.deterministic.remaining_flight_cycles_exact == pytest.approx((TH - X0) / K)


def test_ordered_threshold_keeps_the_distribution() -> None:
    u = np.linspace(0.0, 1.0, 200, endpoint=False) + 0.0025
    cal, unit = np.meshgrid(u, u, indexing="ij")
    got = np.sort(ORDERED.sample(cal.ravel(), unit.ravel()))
    want = np.sort(SPREAD.draws.ravel())
    assert np.quantile(got, LEVELS) == pytest.approx(
        np.quantile(want, LEVELS), abs=0.05 * UM
    )
    assert ORDERED.nominal == SPREAD.nominal
    # monotone in the unit coordinate within a row
    row = ORDERED.sample(np.full(50, 0.3), np.linspace(0, 0.999, 50))
    assert np.all(np.diff(row) >= 0)
    with pytest.raises(uncertainty.InputRangeError, match="threshold_distribution"):
        uncertainty.OrderedThreshold.of(spread_threshold(nominal=-1.0))


def test_threshold_distribution_is_shifted_to_a_given_threshold() -> None:
    none = Uncertainty(erosion_sigma_ln=0.0, level_halfwidth=0.0)
    kw = {"initial_clearance": X0, "depth_per_cycle": K, "uncertainty": none}
    a = remaining_life_distribution(
        None, [0], [6], threshold=TH, threshold_distribution=ORDERED, **kw
    )
    b = remaining_life_distribution(
        None, [0], [6], threshold=TH + 2 * UM, threshold_distribution=ORDERED, **kw
    )
    assert b.remaining_p50 - a.remaining_p50 == pytest.approx(2 * UM / K, rel=1e-9)


def test_upper_bound_reading_puts_class_levels_in_k_minus_1_to_k() -> None:
    # one class-6 sample held: the level is uniform on (5, 6], so the exposure
    # rate 2**(l - 6) lies in (1/2, 1]: remaining life in [1, 2) times the point
    none = Uncertainty(
        erosion_sigma_ln=0.0, threshold_sigma=0.0, class_reading="upper_bound"
    )
    d = remaining_life_distribution(
        None,
        [0],
        [6],
        initial_clearance=X0,
        depth_per_cycle=K,
        threshold=TH,
        uncertainty=none,
    )
    point = (TH - X0) / K
    assert d.deterministic.remaining_flight_cycles_exact == pytest.approx(point)
    # the median level is 5.5: 2**0.5 times the point's life
    assert d.remaining_p50 == pytest.approx(point * 2**0.5, rel=0.01)
    assert point <= d.remaining_p05 < d.remaining_p95 < 2 * point
    assert d.remaining_p05 == pytest.approx(point * 2**0.05, rel=0.01)
    assert d.remaining_p95 == pytest.approx(point * 2**0.95, rel=0.01)


def test_measured_levels_are_not_blurred() -> None:
    none = Uncertainty(
        erosion_sigma_ln=0.0, threshold_sigma=0.0, class_reading="upper_bound"
    )
    kw = {
        "initial_clearance": X0,
        "depth_per_cycle": K,
        "threshold": TH,
        "uncertainty": none,
    }
    d = remaining_life_distribution(None, [0], [6.4], measured=[True], **kw)
    exact = (TH - X0) / (K * 2**0.4)
    assert d.remaining_p05 == pytest.approx(exact, rel=1e-9)
    assert d.remaining_p95 == pytest.approx(exact, rel=1e-9)
    with pytest.raises(uncertainty.InputRangeError, match="measured"):
        remaining_life_distribution(None, [0, 10], [6, 6], measured=[True], **kw)


def test_sobol_draws_are_balanced_and_reproducible() -> None:
    d = uncertainty._sobol_draws(uncertainty.DEFAULT_SEED, 1024, 8)
    # a scrambled Sobol block of 2**10 points has exactly 1024 / 32 points in each
    # of the 32 equal strata of any one coordinate
    counts = np.bincount((d.u_calibration * 32).astype(int), minlength=32)
    assert counts.tolist() == [32] * 32
    again = uncertainty._sobol_draws.__wrapped__(uncertainty.DEFAULT_SEED, 1024, 8)
    assert np.array_equal(again.u_unit, d.u_unit)
    assert np.array_equal(again.errors, d.errors)


def test_class_reading_is_checked() -> None:
    with pytest.raises(uncertainty.InputRangeError, match="class_reading"):
        Uncertainty(class_reading="middle")
    with pytest.raises(uncertainty.InputRangeError, match="measured_halfwidth"):
        Uncertainty(measured_halfwidth=-0.1)


# ------------------------------------------------- schedule: one path, past and future
def test_schedule_is_one_level_path_for_past_and_future() -> None:
    # one class-6 sample at 0; the schedule steps one level every 1000 cycles
    # (M = 100, n_i = 10); as of 2500, a stale sample. Hand computation in
    # level-6-equivalent cycles (rate 2**(l - 6)): the past is 1000 x 1 (level 6)
    # + 1000 x 2 (7) + 500 x 4 (8) = 5000, not 2500 x 1 (the old reading, which
    # held level 6 for the past and then started the forecast at level 8).
    from engine.forecast import remaining_life

    f = Forecast(
        scenario="schedule", flights_per_maintenance=100, maintenances_per_level=10
    )
    budget = (TH - X0) / K  # exposure to the threshold, 35,729.6 cycles at level 6
    past = 1000 * 1 + 1000 * 2 + 500 * 4
    rest = budget - past - 500 * 4 - 1000 * 8 - 1000 * 16  # after levels 8, 9, 10
    expected = 500 + 1000 + 1000 + rest / 32  # into level 11: 2647.8 cycles
    r = remaining_life(
        None,
        [0],
        [6],
        initial_clearance=X0,
        depth_per_cycle=K,
        threshold=TH,
        as_of_cycles=2500,
        forecast=f,
    )
    assert r.clearance == pytest.approx(X0 + K * past, rel=1e-12)
    assert r.remaining_flight_cycles_exact == pytest.approx(expected, rel=1e-12)
    assert math.floor(expected) == 2647
    # so the predicted failure count does not depend on the as-of count
    for as_of in (0, 700, 1000, 2500, 4321):
        other = remaining_life(
            None,
            [0],
            [6],
            initial_clearance=X0,
            depth_per_cycle=K,
            threshold=TH,
            as_of_cycles=as_of,
            forecast=f,
        )
        assert other.predicted_failure_flight_cycles == pytest.approx(2500 + expected)
    # the fleet (vectorised) agrees
    from engine.fleet import fleet_remaining_life

    res = fleet_remaining_life(
        None,
        np.array([0.0]),
        np.array([6.0]),
        np.array([0, 1]),
        install_cycles=np.array([0.0]),
        initial_clearance=np.array([X0]),
        as_of_cycles=np.array([2500.0]),
        forecast=f,
        threshold=TH,
        depth_per_cycle=np.array([K]),
    )
    assert res.remaining_flight_cycles_exact[0] == pytest.approx(expected, rel=1e-12)
    assert res.clearance[0] == pytest.approx(X0 + K * past, rel=1e-12)
    # and the Monte Carlo's median follows the same path
    d = remaining_life_distribution(
        None,
        [0],
        [6],
        initial_clearance=X0,
        depth_per_cycle=K,
        threshold=TH,
        as_of_cycles=2500,
        forecast=f,
    )
    assert d.deterministic.remaining_flight_cycles_exact == pytest.approx(expected)
    assert d.clearance_p50 == pytest.approx(X0 + K * past, rel=0.05)


_FAILED_EARLY = {
    # half-failed at the as-of count: remaining p05 is 0, beyond the near points
    "cycles": [0, 2000, 4000],
    "levels": [8, 9, 10],
    "as_of_cycles": 9000,
    "threshold_distribution": ORDERED,
}


@pytest.mark.parametrize("name", [*sorted(CASES), "failed-early"])
def test_near_points_first_give_the_whole_grid_quantiles(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the quantiles evaluate the smoothed CDF at the order statistics next to each
    # level first and the rest of the grid only when those do not bracket it:
    # the answer must be the one of the whole grid evaluated at once
    case = dict(_FAILED_EARLY if name == "failed-early" else CASES[name])
    reading = case.pop("reading", "centred")
    s = _sample(case, Uncertainty(class_reading=reading))
    calls = {"bracketed": 0, "beyond": 0}
    bracketed = uncertainty._bracketed

    def counting(p: np.ndarray, levels: np.ndarray) -> bool:
        inside = bracketed(p, levels)
        calls["bracketed" if inside else "beyond"] += 1
        return inside

    with monkeypatch.context() as mp:
        mp.setattr(uncertainty, "_bracketed", counting)
        lazy = s.quantiles(np.asarray(LEVELS))
    with monkeypatch.context() as mp:
        mp.setattr(uncertainty, "_NEAR_FROM", 10**9)
        whole = s.quantiles(np.asarray(LEVELS))
    assert calls["bracketed"] + calls["beyond"] == 3
    if name == "failed-early":
        assert calls["beyond"] >= 1  # remaining p05 = 0: the whole grid was needed
        assert lazy[1][0] == 0.0
    for a, b in zip(lazy, whole, strict=True):
        np.testing.assert_array_equal(a, b)


def test_health_cdf_is_the_mean_conditional_normal_cdf() -> None:
    # P(health <= q) = mean over draws of P(f E >= G(x_fail - q (x_fail - x0))),
    # f lognormal: Phi((ln E - ln g) / sigma), here with scipy's exact ndtr
    from scipy.special import ndtr

    s = _sample(dict(CASES["worked-distribution"]), Uncertainty())
    q = np.array([0.0, 0.2, 0.5, 0.8, 0.99])
    th = s.threshold[None, :]
    # (a draw whose threshold is at or below x0 needs no exposure: g <= 0, P = 1)
    g = np.maximum((th - q[:, None] * (th - X0) - X0) / K, 1e-300)
    expected = ndtr((np.log(s.exposure)[None, :] - np.log(g)) / s.sigma).mean(axis=1)
    got = s._cdf_health(q, np.log(s.exposure))
    np.testing.assert_allclose(got, expected, atol=2e-6)
