"""Eq 24 threshold distribution: interface, round trip, and the direct check."""

import json

import numpy as np
import pytest

from engine import threshold_distribution as td
from engine.exceptions import InputRangeError
from engine.metrics import pulse_metrics
from engine.parameters import PAPER_VALVE, with_overrides
from engine.threshold import CRITERIA, failure_threshold

UM = 1e-6


def test_regulation_time_is_not_monotone_in_clearance():
    # the reason for the 0.25 um scan (issue 10): 50 ms at 52.5 um, 97 at 53,
    # 73 at 58.5, 107 at 59, against a limit of 2 x 56.4 = 112.9 ms
    rt = {
        x: pulse_metrics(PAPER_VALVE, x * UM, duration=0.2).regulation_time * 1e3
        for x in (50.0, 52.5, 53.0, 58.5, 59.0)
    }
    assert rt[50.0] == pytest.approx(56.4, abs=0.2)
    assert rt[52.5] == pytest.approx(50.3, abs=1.0)
    assert rt[53.0] == pytest.approx(97.2, abs=1.0)
    assert rt[58.5] == pytest.approx(72.5, abs=1.0)
    assert rt[59.0] == pytest.approx(107.2, abs=1.0)


def test_first_only_search_gives_the_same_threshold():
    for over in ({}, {"spool.feedback_area": 3.74e-6 * 1.05}):
        v = with_overrides(PAPER_VALVE, over)
        full = failure_threshold(v)
        quick = failure_threshold(v, report_all=False)
        assert quick.clearance == full.clearance
        assert quick.governing_criterion == full.governing_criterion


def test_fast_threshold_matches_the_point_search():
    # nominal, and +5 % feedback area, where the regulation time governs at 56.3 um
    for over in ({}, {"spool.feedback_area": 3.74e-6 * 1.05}):
        v = with_overrides(PAPER_VALVE, over)
        x, gov = td.fast_threshold(v)
        ref = failure_threshold(v)
        assert gov == ref.governing_criterion
        assert x == pytest.approx(ref.clearance, abs=0.06 * UM)
    fixed = with_overrides(PAPER_VALVE, {"wear.failure_threshold": 65e-6})
    assert td.fast_threshold(fixed) == (65e-6, "fixed")


@pytest.fixture(scope="module")
def small():
    return td.threshold_distribution(PAPER_VALVE, n_calibration=2, n_unit=4)


def test_small_distribution_shape_and_order(small):
    assert small.nominal == pytest.approx(61.02 * UM, abs=0.01 * UM)
    assert small.draws.shape == (2, 4)
    assert np.all(np.diff(small.draws, axis=1) >= 0.0)  # rows sorted
    med = np.median(small.draws, axis=1)
    assert np.all(np.diff(med) >= 0.0)  # rows ordered by median
    assert len(small.governing) == 8
    assert set(small.governing) <= set(CRITERIA)
    assert 50 * UM < small.draws.min()
    assert small.draws.max() < 75 * UM
    assert sum(small.governing_shares().values()) == pytest.approx(1.0)


def test_round_trip_through_json(small):
    data = json.loads(json.dumps(small.to_dict()))
    back = td.ThresholdDistribution.from_dict(data)
    assert back.nominal == small.nominal
    assert np.array_equal(back.draws, small.draws)
    assert back.governing == small.governing
    with pytest.raises(InputRangeError):
        td.ThresholdDistribution.from_dict({"format": "other"})
    with pytest.raises(InputRangeError):
        td.ThresholdDistribution(61e-6, np.array([[60e-6, -1.0]]))


def test_sample_and_quantile(small):
    d = small.draws
    assert small.sample(0.0, 0.0) == d[0, 0]
    assert small.sample(0.999, 0.9999) == pytest.approx(d[1, 3], rel=1e-3)
    u = np.linspace(0, 0.999, 50)
    s = small.sample(0.7, u)
    assert np.all(np.diff(s) >= 0.0)  # inverse CDF: monotone in u
    assert s.shape == (50,)
    assert small.sample(np.array([0.1, 0.9]), 0.5).shape == (2,)
    assert small.quantile(0.5) == pytest.approx(np.median(d.ravel()))
    assert small.quantile([0.0, 1.0]).tolist() == [d.min(), d.max()]
    with pytest.raises(InputRangeError):
        small.quantile(1.5)
    with pytest.raises(InputRangeError):
        small.sample(1.2, 0.5)


def test_same_seed_same_distribution(small):
    again = td.threshold_distribution(PAPER_VALVE, n_calibration=2, n_unit=4)
    assert np.array_equal(again.draws, small.draws)


def test_fixed_threshold_type_has_a_point_distribution():
    v = with_overrides(PAPER_VALVE, {"wear.failure_threshold": 65e-6})
    dist = td.threshold_distribution(v, n_calibration=2, n_unit=3)
    assert np.all(dist.draws == 65e-6)
    assert dist.governing_shares() == {"fixed": 1.0}


def test_unit_draws_stay_within_the_declared_tolerance():
    rows = td.draw_valves(PAPER_VALVE, 2, 16)
    tc = PAPER_VALVE.torque_motor.torque_constant
    for row in rows:
        cal_tcs = [v.torque_motor.torque_constant for v in row]
        # the calibration draw moves K_t for the row; units within +-5 % of it
        assert max(cal_tcs) / min(cal_tcs) < 1.05 / 0.95 + 1e-12
        assert abs(np.mean(cal_tcs) / tc - 1) < 0.1
        areas = [v.spool.feedback_area / 3.74e-6 for v in row]
        assert min(areas) >= 0.95 - 1e-12
        assert max(areas) <= 1.05 + 1e-12


@pytest.mark.slow
def test_200_draws_by_direct_simulation_agree():
    # issue 10: a 200-draw version of bench/threshold.py's direct check: the
    # point search (0.25 um regulation-time scan, bisection to 0.05 um) on the
    # same 200 parameter draws as the distribution, quantiles within 1.0 um
    dist = td.threshold_distribution(PAPER_VALVE, n_calibration=8, n_unit=25)
    rows = td.draw_valves(PAPER_VALVE, 8, 25)
    direct = np.array(
        [failure_threshold(v, report_all=False).clearance for r in rows for v in r]
    )
    q = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    assert np.abs(dist.quantile(q) - np.quantile(direct, q)).max() < 1.0 * UM
    # and it is not a lucky pooling: 98 % of the draws within 0.25 um one by one
    fast = np.array([td.fast_threshold(v)[0] for r in rows for v in r])
    assert np.mean(np.abs(fast - direct) < 0.25 * UM) >= 0.98
    # the spread is the audit's: sd 3-4.5 um, p05-p95 about 55.6-66.9 um
    assert 3.0 * UM < direct.std() < 4.5 * UM
    assert 54 * UM < np.quantile(direct, 0.05) < 57.5 * UM
    assert 64.5 * UM < np.quantile(direct, 0.95) < 68.5 * UM
