"""Eq 24 threshold distribution: interface, round trip, and the direct check."""

import json
from pathlib import Path

import numpy as np
import pytest

from engine import threshold_distribution as td
from engine.exceptions import InputRangeError
from engine.metrics import pulse_metrics
from engine.parameters import PAPER_VALVE, with_overrides
from engine.threshold import CRITERIA, failure_threshold
from tests import accuracy

UM = 1e-6


def test_regulation_time_is_not_monotone_in_clearance():
    # the reason for the 0.25 um scan: 50 ms at 52.5 um, 97 at 53,
    # 73 at 58.5, 107 at 59.1, against a limit of 2 x 56.4 = 112.9 ms (the jump
    # lies between 59.0 and 59.1 um: converged, 71.3 ms at 59.0 and 107.5 at 59.1)
    rt = {
        x: pulse_metrics(PAPER_VALVE, x * UM, duration=0.2).regulation_time * 1e3
        for x in (50.0, 52.5, 53.0, 58.5, 59.1)
    }
    assert rt[50.0] == pytest.approx(56.4, abs=0.2)
    assert rt[52.5] == pytest.approx(50.3, abs=1.0)
    assert rt[53.0] == pytest.approx(97.2, abs=1.0)
    assert rt[58.5] == pytest.approx(72.5, abs=1.0)
    assert rt[59.1] == pytest.approx(107.5, abs=1.0)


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
    # the shipped tables' 61.0156 um, to the point search's bracket
    assert small.nominal == pytest.approx(61.015625 * UM, abs=accuracy.SEARCH_UM * UM)
    # a calibration draw under which fewer than a sixth of its units pass the
    # acceptance test is left out
    assert small.draws.shape == (2 - small.rows_dropped, 4)
    assert small.deviations is not None
    assert small.deviations.shape == (*small.draws.shape, 9)
    assert small.screened == 2 * 2 * 4
    assert small.acceptance_yield is not None
    assert np.all(np.diff(small.draws, axis=1) >= 0.0)  # rows sorted
    med = np.median(small.draws, axis=1)
    assert np.all(np.diff(med) >= 0.0)  # rows ordered by median
    assert len(small.governing) == small.draws.size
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
    assert np.allclose(back.deviations, small.deviations, rtol=0, atol=1e-7)
    assert (back.acceptance_yield, back.screened, back.rows_dropped) == (
        small.acceptance_yield,
        small.screened,
        small.rows_dropped,
    )
    with pytest.raises(InputRangeError):
        td.ThresholdDistribution.from_dict({"format": "other"})
    with pytest.raises(InputRangeError):
        td.ThresholdDistribution(61e-6, np.array([[60e-6, -1.0]]))


def test_sample_and_quantile(small):
    d = small.draws
    assert small.sample(0.0, 0.0) == d[0, 0]
    assert small.sample(0.999, 0.9999) == pytest.approx(d[-1, 3], rel=1e-3)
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


def test_worker_processes_give_the_same_distribution(small, monkeypatch):
    # the draws' searches shared by two spawned workers (the defaults' 2048
    # draws are; here the 8-draw table with the pool's lower limit removed):
    # the same table, bit for bit, and the same governing criteria
    monkeypatch.setattr(td, "_PARALLEL_FROM", 1)
    two = td.threshold_distribution(PAPER_VALVE, n_calibration=2, n_unit=4, processes=2)
    assert np.array_equal(two.draws, small.draws)
    assert two.governing == small.governing
    assert np.array_equal(two.deviations, small.deviations)
    assert two.acceptance_yield == small.acceptance_yield
    with pytest.raises(InputRangeError):
        td.threshold_distribution(PAPER_VALVE, n_calibration=2, processes=0)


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


# Draws of bench/threshold.py's direct check (2048 draws, seed 11) where the old
# fast search (a scan of at least 1 um, assuming the regulation-time margin rises
# at most 0.01 per um) stepped over a regulation-time window just above the
# install clearance and reported the next failure 4-7.6 um later: the point
# search fails #73 at 50.38 um, #169 at 50.41, #753 at 50.03, #1582 at 50.16.
MISSED_BY_THE_OLD_SCAN = (73, 169, 753, 1582)


def test_direct_simulation_agrees_draw_by_draw():
    # the direct check in small (the full one, 2048 draws with quantiles
    # within 0.5 um, is bench/threshold.py): the point search (0.25 um
    # regulation-time scan, bisection to 0.05 um) against the fast search of the
    # distribution, draw by draw, on 16 draws of the distribution (2 x 8, the
    # default seed) and on the four draws above
    rows = td.draw_valves(PAPER_VALVE, 2, 8)
    bench = [v for row in td.draw_valves(PAPER_VALVE, 26, 64, seed=11) for v in row]
    valves = [v for row in rows for v in row] + [
        bench[i] for i in MISSED_BY_THE_OLD_SCAN
    ]
    direct = np.array(
        [failure_threshold(v, report_all=False).clearance for v in valves]
    )
    fast = np.array([td.fast_threshold(v)[0] for v in valves])
    # the point search reports the upper end of its 0.05 um bracket
    assert np.abs(fast - direct).max() < 0.25 * UM
    assert np.all(direct[-4:] < 50.5 * UM)  # the windows are there
    q = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    assert np.abs(np.quantile(fast, q) - np.quantile(direct, q)).max() < 1.0 * UM


def test_the_shipped_distribution_has_the_audits_spread():
    # the audit of the units that pass a factory test (194 of 300 units drawn
    # within +-5 % on nine parameters): p05 57.1, p50 61.9, sd 3.1 um, none
    # within 0.8 um of install; the shipped nfpsv-paper table (its accepted
    # units; tests/app/test_preset_tables.py checks it against the code) with
    # the calibration part on top
    path = Path(__file__).resolve().parents[2] / "app" / "data" / "preset_tables.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    derived = data["presets"]["nfpsv-paper"]["derived"]["threshold_distribution"]
    dist = td.ThresholdDistribution.from_dict(derived)
    flat = dist.draws.ravel()
    assert 2.5 * UM < flat.std() < 3.6 * UM
    assert 56.0 * UM < dist.quantile(0.05) < 58.0 * UM
    assert 60.5 * UM < dist.quantile(0.5) < 62.5 * UM
    assert 65.0 * UM < dist.quantile(0.95) < 68.5 * UM
    assert np.mean(flat < 50.8 * UM) < 0.002  # no near-install cluster
    assert dist.acceptance_yield is not None
    assert 0.5 < dist.acceptance_yield < 0.85
    assert 0.1 < dist.governing_shares()["regulation_time"] < 0.4
