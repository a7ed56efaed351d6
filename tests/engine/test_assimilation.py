"""Posterior of a valve given its measurements (engine.assimilation), against
hand-built cases of known posterior and a brute-force reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.assimilation import (
    FAILURE_KIND,
    INCONSISTENT_BELOW,
    LOG_FACTOR_GRID,
    OUTLIER_SHARE,
    REMAINING_LEVELS,
    Measurement,
    Prior,
    assimilate,
)
from engine.exceptions import InputRangeError
from engine.forecast import Forecast, remaining_life
from engine.life import paper_depth_per_cycle
from engine.parameters import PAPER_VALVE
from engine.threshold_distribution import ThresholdDistribution
from engine.uncertainty import remaining_life_distribution
from tests.engine._measurement_tables import small_table

UM = 1e-6
K = paper_depth_per_cycle()  # 3.07873e-10 m per cycle at level 6
X0 = 50 * UM
TH = 61 * UM
FIXED = Prior(initial_clearance_sigma=0.0, threshold_sigma=0.0, level_halfwidth=0.0)


def _run(
    ms: list[Measurement], prior: Prior, cycles=(0.0, 4000.0), levels=(6.0, 8.0), **kw
):  # type: ignore[no-untyped-def]
    return assimilate(
        None,
        list(cycles),
        list(levels),
        ms,
        initial_clearance=X0,
        threshold=TH,
        depth_per_cycle=K,
        prior=prior,
        **kw,
    )


def _exposure_worked_example() -> float:
    # 0-4000 from level 6 to 8, then 1000 at level 8 (docs/model.md sec 4)
    return 4000 * 3 / (2 * math.log(2)) + 1000 * 4


def test_without_measurements_it_is_the_open_loop_monte_carlo() -> None:
    p = _run(
        [],
        Prior(initial_clearance_sigma=0.0, threshold_sigma=1 * UM),
        as_of_cycles=5000,
    )
    d = remaining_life_distribution(
        None,
        [0, 4000],
        [6, 8],
        as_of_cycles=5000,
        initial_clearance=X0,
        threshold=TH,
        depth_per_cycle=K,
    )
    assert p.clearance_p50 == pytest.approx(d.clearance_p50, rel=2e-3)
    assert p.remaining_p50 == pytest.approx(d.remaining_p50, rel=0.03)
    assert p.remaining_p05 == pytest.approx(d.remaining_p05, rel=0.05)
    assert p.remaining_p95 == pytest.approx(d.remaining_p95, rel=0.05)
    assert p.ess == pytest.approx(p.draws)
    assert p.measurements_used == 0
    assert p.checks == ()


@pytest.mark.parametrize(
    ("measured_um", "sigma_um"),
    # the last two far in the prior's tail (ln f at 3.1 and 4.2 prior sigmas)
    [(53.0, 0.5), (54.5, 0.3), (52.2, 1.0), (59.0, 0.5), (62.0, 0.5)],
)
def test_log_factor_posterior_is_the_analytic_product(
    measured_um: float, sigma_um: float
) -> None:
    """Initial clearance, threshold and levels fixed: the posterior of ln f is the
    normal prior times the likelihood of the clearance, exactly (1-D): the
    normal's, mixed with the flat outlier density over 0 to twice the initial
    clearance (share OUTLIER_SHARE)."""
    lam = _exposure_worked_example()
    p = _run([Measurement("clearance_um", measured_um, 5000.0, sigma_um)], FIXED)
    theta = np.linspace(-3, 3, 200_001)
    z = (measured_um - (50.0 + K / UM * lam * np.exp(theta))) / sigma_um
    eps = OUTLIER_SHARE
    lik = (1 - eps) * np.exp(-0.5 * z**2) / (sigma_um * math.sqrt(2 * math.pi))
    dens = np.exp(-0.5 * (theta / 0.35) ** 2) * (lik + eps / (2 * X0 / UM))
    cdf = np.cumsum(dens)
    cdf /= cdf[-1]
    for q, got in zip(
        (0.05, 0.5, 0.95),
        (p.erosion_factor_p05, p.erosion_factor_p50, p.erosion_factor_p95),
        strict=True,
    ):
        want = math.exp(float(np.interp(q, cdf, theta)))
        assert got == pytest.approx(want, rel=0.01), q
    assert p.ess >= 500


def test_measuring_the_prior_median_narrows_as_analytic() -> None:
    prior = Prior()
    before = _run([], prior, as_of_cycles=5000)
    erosion = before.clearance_p50 - X0
    sd_prior = (before.clearance_p95 - before.clearance_p05) / (2 * 1.6448536)
    sigma = 0.5 * UM
    after = _run(
        [Measurement("clearance_um", before.clearance_p50 / UM, 5000.0, sigma / UM)],
        prior,
    )
    assert abs(after.clearance_p50 - before.clearance_p50) < 0.01 * erosion
    sd_post = (sd_prior**-2 + sigma**-2) ** -0.5
    width = after.clearance_p95 - after.clearance_p05
    assert width == pytest.approx(2 * 1.6448536 * sd_post, rel=0.10)
    assert after.ess >= 500  # a precise teardown does not degenerate the answer


def _reference(
    n: int, measured_um: float, sigma_um: float, seed: int = 5, th_draws=None
):  # type: ignore[no-untyped-def]
    """Brute force: 1e6 prior draws of the same model, importance weighted
    (written independently of the engine's exposure code); the threshold
    normal about 61 um, or drawn uniformly from ``th_draws``."""
    rng = np.random.default_rng(seed)
    x0 = X0 + 1 * UM * rng.standard_normal(n)
    f = np.exp(0.35 * rng.standard_normal(n))
    th = TH + 0.5 * UM * rng.standard_normal(n)
    if th_draws is not None:
        th = np.asarray(th_draws)[rng.integers(0, np.size(th_draws), n)]
    e0, e1 = rng.uniform(-0.5, 0.5, (2, n))
    a, b = 6.0 + e0, 8.0 + e1
    lam_hist = 4000 * (2 ** (b - 6) - 2 ** (a - 6)) / (
        (b - a) * math.log(2)
    ) + 1000 * 2 ** (b - 6)
    x = x0 + K * f * lam_hist
    w = np.exp(-0.5 * ((measured_um * UM - x) / (sigma_um * UM)) ** 2)
    remaining = np.maximum(th - x, 0) / (K * f * 2 ** (b - 6))
    return w / w.sum(), x, remaining, f


def _weighted_cdf(values: np.ndarray, w: np.ndarray, at: float) -> float:
    return float(np.sum(w * (values <= at)))


@pytest.mark.parametrize("measured_um", [53.0, 55.0])
def test_quantiles_against_brute_force(measured_um: float) -> None:
    p = _run([Measurement("clearance_um", measured_um, 5000.0, 0.5)], Prior())
    w, x, remaining, f = _reference(1_000_000, measured_um, 0.5)
    for values, qs in (
        (x, (p.clearance_p05, p.clearance_p50, p.clearance_p95)),
        (remaining, (p.remaining_p05, p.remaining_p50, p.remaining_p95)),
        (f, (p.erosion_factor_p05, p.erosion_factor_p50, p.erosion_factor_p95)),
    ):
        for level, q in zip((0.05, 0.5, 0.95), qs, strict=True):
            assert _weighted_cdf(values, w, q) == pytest.approx(level, abs=0.01)
    assert p.ess >= 500


def test_long_history_matches_brute_force() -> None:
    """100 samples (the older ones through the moment-matched normal)."""
    rng = np.random.default_rng(11)
    c = np.arange(1, 101) * 60.0
    lv = np.clip(
        np.round(6.5 + 0.8 * np.sin(c / 900.0) + 0.3 * rng.standard_normal(100)), 0, 12
    )
    as_of = 6000.0
    prior = Prior(initial_clearance_sigma=0.0, threshold_sigma=0.0)
    ms = [Measurement("clearance_um", 51.4, 3000.0, 0.5)]
    p = assimilate(
        None,
        c,
        lv,
        ms,
        initial_clearance=X0,
        threshold=TH,
        depth_per_cycle=K,
        prior=prior,
        as_of_cycles=as_of,
    )
    n = 40_000
    e = rng.uniform(-0.5, 0.5, (n, 100))
    levels = lv[None, :] + e

    def expo(upto: float) -> np.ndarray:
        cc = np.concatenate(([0.0], c[c <= upto], [upto]))
        ll = np.concatenate(
            (levels[:, :1], levels[:, c <= upto], levels[:, c <= upto][:, -1:]), axis=1
        )
        if upto < c[-1]:
            j = np.searchsorted(c, upto)
            frac = (upto - c[j - 1]) / (c[j] - c[j - 1])
            ll[:, -1] = levels[:, j - 1] + (levels[:, j] - levels[:, j - 1]) * frac
        nn = np.diff(cc)
        a, b = ll[:, :-1], ll[:, 1:]
        d = (b - a) * math.log(2)
        phi = np.where(np.abs(d) < 1e-12, 1.0, np.expm1(d) / np.where(d == 0, 1, d))
        return np.sum(nn * 2 ** (a - 6) * phi, axis=1)

    f = np.exp(0.35 * rng.standard_normal(n))
    x_m = X0 + K * f * expo(3000.0)
    x_now = X0 + K * f * expo(as_of)
    w = np.exp(-0.5 * ((51.4 * UM - x_m) / (0.5 * UM)) ** 2)
    w /= w.sum()
    for level, q in zip(
        (0.05, 0.5, 0.95),
        (p.clearance_p05, p.clearance_p50, p.clearance_p95),
        strict=True,
    ):
        assert _weighted_cdf(x_now, w, q) == pytest.approx(level, abs=0.02)


def test_inconsistent_measurement_is_flagged_and_kept() -> None:
    # the oil says 53.9 +- 1.5 um at 5000 cycles; 47 um is below any new valve
    odd = [Measurement("clearance_um", 47.0, 5000.0, 0.2, measurement_id="odd")]
    p = _run(odd, Prior())
    assert p.checks[0].inconsistent
    assert p.checks[0].tail_probability < INCONSISTENT_BELOW
    assert p.inconsistent_with_history
    assert p.measurements_used == 1
    good = [
        Measurement("clearance_um", 53.2, 4500.0, 0.5, measurement_id="a"),
        Measurement("clearance_um", 53.9, 5000.0, 0.5, measurement_id="b"),
    ]
    q = _run(good, Prior())
    assert not q.inconsistent_with_history
    assert all(c.tail_probability > 0.05 for c in q.checks)
    # leave-one-out: each is predicted from the other and the oil
    assert q.checks[1].predicted_mean == pytest.approx(53.2 + 0.7 * 0.5, abs=0.5)


def test_bench_verdict_and_failure_time() -> None:
    # a confirmed failure at 5000 cycles: the clearance had reached the threshold
    fail = [Measurement(FAILURE_KIND, 1.0, 5000.0, measurement_id="bench")]
    p = _run(fail, Prior(), as_of_cycles=5000)
    open_loop = _run([], Prior(), as_of_cycles=5000)
    assert p.probability_failed > 0.8 > open_loop.probability_failed
    assert p.erosion_factor_p50 > 2.0 * open_loop.erosion_factor_p50
    passed = _run([Measurement(FAILURE_KIND, 0.0, 5000.0)], Prior(), as_of_cycles=5000)
    assert passed.probability_failed < open_loop.probability_failed
    with pytest.raises(InputRangeError, match="1 or 0"):
        _run([Measurement(FAILURE_KIND, 0.5, 5000.0)], Prior())


def test_evidence_is_the_likelihood_of_the_log_factor() -> None:
    ms = [Measurement("clearance_um", 54.0, 5000.0, 0.3)]
    p = _run(
        ms,
        Prior(
            erosion_sigma_ln=1.0,
            initial_clearance_sigma=0.0,
            threshold_sigma=0.0,
            level_halfwidth=0.0,
        ),
        with_evidence=True,
    )
    assert p.evidence is not None
    lam = _exposure_worked_example()
    want = -0.5 * ((54.0 - (50.0 + K / UM * lam * np.exp(LOG_FACTOR_GRID))) / 0.3) ** 2
    want -= want.max()
    got = np.array(p.evidence.log_likelihood)
    near = want > -3.0
    assert np.max(np.abs(got[near] - want[near])) < 0.3
    assert LOG_FACTOR_GRID[int(np.argmax(got))] == pytest.approx(
        LOG_FACTOR_GRID[int(np.argmax(want))], abs=0.06
    )
    assert p.evidence.mean == pytest.approx(
        math.log((54.0 - 50.0) / (K / UM * lam)), abs=0.03
    )
    assert _run(ms, Prior()).evidence is None  # only when asked


def test_measurements_through_the_table_inform_the_threshold() -> None:
    t = small_table()
    c, lv = [0.0, 6000.0, 12000.0], [6.0, 6.0, 6.0]
    base = assimilate(PAPER_VALVE, c, lv, table=t)
    x_now = base.clearance_p50
    nominal, _ = t.predict("brake_pressure_mpa", x_now, current_ma=60.0)
    low = float(nominal) - 1.0
    high = float(nominal) + 1.0
    common = [Measurement("clearance_um", x_now / UM, 12000.0, 0.3)]
    weak = assimilate(
        PAPER_VALVE,
        c,
        lv,
        [*common, Measurement("brake_pressure_mpa", low, 12000.0, current_ma=60.0)],
        table=t,
    )
    strong = assimilate(
        PAPER_VALVE,
        c,
        lv,
        [*common, Measurement("brake_pressure_mpa", high, 12000.0, current_ma=60.0)],
        table=t,
    )
    # a unit that gives less pressure at rated current reaches eq 24 sooner
    assert weak.threshold_p50 < base.threshold_p50 < strong.threshold_p50
    assert (
        weak.threshold_p95 - weak.threshold_p05
        < base.threshold_p95 - base.threshold_p05
    )
    assert weak.remaining_p50 < strong.remaining_p50
    assert weak.ess >= 500
    assert strong.ess >= 500
    # a value the model cannot give is kept, flagged, not used
    odd = assimilate(
        PAPER_VALVE,
        c,
        lv,
        [Measurement("brake_pressure_mpa", 30.0, 12000.0, current_ma=60.0)],
        table=t,
    )
    assert odd.measurements_used == 0
    assert not odd.checks[0].in_range
    assert odd.remaining_p50 == pytest.approx(base.remaining_p50)


@pytest.mark.parametrize("measured_um", [59.0, 62.0, 64.0])
def test_a_teardown_far_in_the_prior_tail_keeps_the_answer(measured_um: float) -> None:
    """A precise teardown (sigma 0.5 um) far above the oil history's 53.9 um: the
    plain adaptation's weights collapse onto the most extreme prior draws (the
    clearance stuck near 60 um, ESS 1-450); the robust fit, conditional on each
    draw's exposure and tempered while collapsed, follows the reading."""
    p = _run([Measurement("clearance_um", measured_um, 5000.0, 0.5)], Prior())
    assert p.clearance_p50 / UM == pytest.approx(measured_um, abs=0.35)
    assert p.clearance_p05 < p.clearance_p50 < p.clearance_p95
    # no wider than the reading alone (to Monte Carlo noise)
    assert (p.clearance_p95 - p.clearance_p05) / UM < 1.1 * 2 * 1.645 * 0.5
    # (the reading's outlier floor flattens the tempered fits' target: fewer
    # effective draws than the pure Gaussian's 500, the same quantiles)
    assert p.ess >= (500 if measured_um < 60 else 100)
    # ln f moves from the prior towards what the reading needs
    lam = _exposure_worked_example()
    needed = (measured_um - 50.0) / (K / UM * lam)
    assert 1.0 < p.erosion_factor_p50 < needed


def test_collapsed_pilot_hands_over_to_all_draws() -> None:
    """A valve of the benchmark (bench/assimilation.py) whose teardown pulls
    against its oil history and bench readings: the prior pilot's weights
    collapse, and adapting on all the draws keeps the answer smooth (the pilot
    alone left it at an ESS of 4)."""
    readings = [
        ("clearance_um", 55.2603, None),
        ("dead_zone_ma", 3.7027, None),
        ("brake_pressure_mpa", 19.215, 60.0),
        ("brake_pressure_mpa", 9.0312, 30.0),
        ("quiescent_flow_lpm", 0.5301, None),
        ("rise_time_ms", 38.1549, None),
        ("fall_time_ms", 42.8204, None),
    ]
    ms = [Measurement(k, v, 1984.0, current_ma=cur) for k, v, cur in readings]
    p = assimilate(
        PAPER_VALVE,
        [500.0, 1000.0, 1500.0, 2000.0, 2500.0],
        [7.0, 6.0, 6.0, 7.0, 5.0],
        ms,
        as_of_cycles=2603.9,
        table=small_table(),
    )
    assert p.ess >= 500
    assert p.adaptations >= 1
    # the teardown is in tension with the rest, not flagged
    assert 0.001 < p.checks[0].tail_probability < 0.05
    assert not p.inconsistent_with_history


def test_bad_input_is_refused() -> None:
    with pytest.raises(InputRangeError, match="no measurement tables"):
        _run([Measurement("dead_zone_ma", 3.2, 5000.0)], Prior())
    with pytest.raises(InputRangeError, match="flight_cycles"):
        _run([Measurement("clearance_um", 53.0, 9000.0)], Prior(), as_of_cycles=5000)
    with pytest.raises(InputRangeError, match="kind"):
        _run([Measurement("colour", 1.0, 5000.0)], Prior())
    with pytest.raises(InputRangeError, match="sigma"):
        _run([Measurement("clearance_um", 53.0, 5000.0, sigma=0.0)], Prior())
    with pytest.raises(InputRangeError, match=r"conditions\.current_ma"):
        assimilate(
            PAPER_VALVE,
            [0.0],
            [6.0],
            [Measurement("brake_pressure_mpa", 20.0, 0.0, current_ma=33.0)],
            table=small_table(),
        )
    with pytest.raises(InputRangeError, match="'hold' or 'schedule'"):
        _run(
            [],
            Prior(),
            forecast=Forecast(
                scenario="future", future_cycles=[6000.0], future_levels=[9.0]
            ),
        )
    with pytest.raises(InputRangeError, match="draws"):
        Prior(draws=10)


# ------------------------------------------------------------------ schedule
FAST = Forecast(scenario="schedule", flights_per_maintenance=100)  # a step per 1000
NO_SPREAD = Prior(
    erosion_sigma_ln=0.0,
    initial_clearance_sigma=0.0,
    threshold_sigma=0.0,
    level_halfwidth=0.0,
    draws=64,
)


def _fast_cycles(exposure: float) -> float:
    """Cycles after 6500 of the fast schedule (level 10 to 7000, then 11 to
    8000, ...) to gather ``exposure`` level-6 cycles, by hand."""
    if exposure <= 500 * 16:
        return exposure / 16
    if exposure <= 500 * 16 + 1000 * 32:
        return 500 + (exposure - 500 * 16) / 32
    return 1500 + (exposure - 500 * 16 - 1000 * 32) / 64


@pytest.mark.parametrize("as_of", [4000.0, 4700.0, 6500.0])
@pytest.mark.parametrize("forecast", [Forecast(scenario="schedule"), FAST])
def test_schedule_without_spread_is_the_deterministic_schedule(
    as_of: float, forecast: Forecast
) -> None:
    """Every spread zero: each draw is the deterministic schedule answer, the
    levels after the last sample (4000) stepping up in the past (an as-of count
    past a step) as in the future."""
    p = _run([], NO_SPREAD, as_of_cycles=as_of, forecast=forecast)
    d = remaining_life(
        None,
        [0.0, 4000.0],
        [6.0, 8.0],
        initial_clearance=X0,
        threshold=TH,
        depth_per_cycle=K,
        as_of_cycles=as_of,
        forecast=forecast,
    )
    assert p.remaining_p50 == pytest.approx(d.remaining_flight_cycles_exact, rel=1e-9)
    assert p.clearance_p50 == pytest.approx(d.clearance, rel=1e-12)
    # by hand, the fast schedule: from 4000 level 8, 9 at 5000, 10 at 6000 ...
    if forecast is FAST and as_of == 6500.0:
        lam = 4000 * 3 / (2 * math.log(2)) + 1000 * 4 + 1000 * 8 + 500 * 16
        assert p.clearance_p50 == pytest.approx(X0 + K * lam, rel=1e-12)
        left = (TH - X0) / K - lam  # exposure still to go
        assert p.remaining_p50 == pytest.approx(_fast_cycles(left), rel=1e-9)


def test_schedule_without_measurements_is_the_open_loop_schedule() -> None:
    sched = Forecast(scenario="schedule")
    p = _run(
        [],
        Prior(initial_clearance_sigma=0.0, threshold_sigma=1 * UM),
        as_of_cycles=5000,
        forecast=sched,
    )
    d = remaining_life_distribution(
        None,
        [0, 4000],
        [6, 8],
        as_of_cycles=5000,
        initial_clearance=X0,
        threshold=TH,
        depth_per_cycle=K,
        forecast=sched,
    )
    assert p.clearance_p50 == pytest.approx(d.clearance_p50, rel=2e-3)
    assert p.remaining_p50 == pytest.approx(d.remaining_p50, rel=0.03)
    assert p.remaining_p05 == pytest.approx(d.remaining_p05, rel=0.05)
    assert p.remaining_p95 == pytest.approx(d.remaining_p95, rel=0.05)
    hold = _run([], Prior(initial_clearance_sigma=0.0, threshold_sigma=1 * UM))
    assert p.remaining_p50 < hold.remaining_p50  # the oil gets worse


def test_schedule_posterior_of_the_log_factor_is_the_analytic_product() -> None:
    """A teardown after the last sample, past a step of the schedule: the
    posterior of ln f is the prior times the likelihood of the clearance whose
    exposure carries the scheduled levels; the remaining life follows the
    schedule from the posterior's clearance."""
    lam = 4000 * 3 / (2 * math.log(2)) + 1000 * 4 + 1000 * 8 + 500 * 16
    p = _run([Measurement("clearance_um", 57.0, 6500.0, 0.5)], FIXED, forecast=FAST)
    assert p.as_of_flight_cycles == 6500.0
    theta = np.linspace(-3, 3, 200_001)
    dens = np.exp(-0.5 * (theta / 0.35) ** 2) * np.exp(
        -0.5 * ((57.0 - (50.0 + K / UM * lam * np.exp(theta))) / 0.5) ** 2
    )
    cdf = np.cumsum(dens)
    cdf /= cdf[-1]
    want = math.exp(float(np.interp(0.5, cdf, theta)))
    assert p.erosion_factor_p50 == pytest.approx(want, rel=0.01)
    # the median draw: its clearance and what the schedule leaves it
    f = p.erosion_factor_p50
    assert p.clearance_p50 == pytest.approx(X0 + K * f * lam, rel=2e-3)
    left = _fast_cycles((TH - X0) / (K * f) - lam)
    assert p.remaining_p50 == pytest.approx(left, rel=0.02)


def test_point_remaining_hold_and_schedule_by_hand() -> None:
    """The deterministic answer at the posterior medians: hold at the last level;
    the schedule one level worse every 5000 cycles from the last sample."""
    p = _run([Measurement("clearance_um", 54.0, 5000.0, 0.5)], Prior())
    rate8 = K * p.erosion_factor_p50 * 4.0  # level 8, m per cycle
    left = (TH - p.clearance_p50) / rate8
    assert p.point_remaining(TH, K, 8.0) == pytest.approx(left, rel=1e-12)
    # as of 1000 cycles after the last sample: 4000 more at level 8, then level 9
    sched = p.point_remaining(TH, K, 8.0, Forecast(scenario="schedule"), 1000.0)
    want = left if left <= 4000 else 4000 + (left - 4000) / 2
    assert left > 4000  # the step is crossed
    assert sched == pytest.approx(want, rel=1e-9)
    # past the threshold: how long ago, at the present rate
    assert p.point_remaining(p.clearance_p50 - 1 * UM, K, 8.0) == pytest.approx(
        -1 * UM / rate8, rel=1e-12
    )


def _remaining_cdf_gap(a, b) -> float:  # type: ignore[no-untyped-def]
    """Largest gap in CDF between two posteriors' remaining life: answer ``a``'s
    CDF at ``b``'s quantiles, against their levels (interior levels)."""
    qa, qb = np.array(a.remaining_quantiles), np.array(b.remaining_quantiles)
    cdf = np.interp(qb[1:-1], qa, REMAINING_LEVELS)
    return float(np.max(np.abs(cdf - REMAINING_LEVELS[1:-1])))


@pytest.mark.parametrize(
    "reading",
    [
        Measurement("clearance_um", 55.0, 4500.0, 1e4),
        Measurement("rise_time_ms", 44.0, 4500.0, 1e4),
        Measurement("brake_pressure_mpa", 21.0, 4500.0, 1e4, current_ma=60.0),
    ],
    ids=lambda m: m.kind,
)
def test_a_reading_that_says_nothing_leaves_the_answer(reading: Measurement) -> None:
    """Measured and unmeasured share one prior: a reading of sigma 1e4 leaves
    every quantile within 0.001 in CDF of the answer without it, on the same
    draws (the threshold draws of the table's accepted units, jointly with
    their deviations)."""
    t = small_table()
    c, lv = [0.0, 2000.0, 4000.0], [6.0, 7.0, 8.0]
    base = assimilate(PAPER_VALVE, c, lv, table=t, as_of_cycles=5000)
    p = assimilate(PAPER_VALVE, c, lv, [reading], table=t, as_of_cycles=5000)
    assert _remaining_cdf_gap(base, p) <= 1e-3
    assert _remaining_cdf_gap(p, base) <= 1e-3
    # clearance and threshold: three quantiles each; 0.001 in CDF at the
    # central 90 %'s mean density
    for qa, qb in (
        (
            (base.clearance_p05, base.clearance_p50, base.clearance_p95),
            (p.clearance_p05, p.clearance_p50, p.clearance_p95),
        ),
        (
            (base.threshold_p05, base.threshold_p50, base.threshold_p95),
            (p.threshold_p05, p.threshold_p50, p.threshold_p95),
        ),
    ):
        tol = 1e-3 * (qa[2] - qa[0]) / 0.9
        np.testing.assert_allclose(qb, qa, rtol=0, atol=tol)


def test_the_threshold_prior_is_the_distribution_not_a_shifted_normal() -> None:
    """With a table, a teardown's posterior draws the threshold from the type's
    distribution as it is (skewed, its mean away from the nominal): against
    brute force, 1e6 prior draws of the same model weighted by the reading."""
    t = small_table()
    rng = np.random.default_rng(3)
    # a skewed distribution, its mean 1.4 um below the table's units'
    draws = (58.0 + rng.gamma(2.0, 1.3, (16, 16))) * UM
    dist = ThresholdDistribution(61.0 * UM, np.sort(draws, axis=1))
    c, lv = [0.0, 4000.0], [6.0, 8.0]
    ms = [Measurement("clearance_um", 55.0, 5000.0, 0.5)]
    p = assimilate(
        None,
        c,
        lv,
        ms,
        initial_clearance=X0,
        threshold=dist,
        depth_per_cycle=K,
        table=t,
    )
    th = dist.draws.ravel()
    w, _x, remaining, _f = _reference(1_000_000, 55.0, 0.5, th_draws=th)
    # (the reference's threshold draws: the same stream again)
    rng = np.random.default_rng(5)
    rng.standard_normal((3, w.size))
    th_ref = th[rng.integers(0, th.size, w.size)]
    for values, qs in (
        (th_ref, (p.threshold_p05, p.threshold_p50, p.threshold_p95)),
        (remaining, (p.remaining_p05, p.remaining_p50, p.remaining_p95)),
    ):
        for level, q in zip((0.05, 0.5, 0.95), qs, strict=True):
            assert _weighted_cdf(values, w, q) == pytest.approx(level, abs=0.01)
