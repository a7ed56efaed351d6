"""Robust evidence: the outlier mixture, the shared model error of repeated
readings, the unit held to its tolerances, the out-of-range posterior flag and
the survival condition of the posterior."""

from __future__ import annotations

import numpy as np
import pytest

from engine.assimilation import Measurement, Prior, assimilate
from engine.parameters import PAPER_VALVE
from tests.engine._measurement_tables import small_table

UM = 1e-6
HISTORY = ([0.0, 2000.0, 4000.0], [6.0, 7.0, 8.0])


def _post(ms: list[Measurement], **kw):  # type: ignore[no-untyped-def]
    kw.setdefault("as_of_cycles", 5500.0)
    return assimilate(PAPER_VALVE, *HISTORY, ms, **kw)


def _td(value: float, mid: str) -> Measurement:
    return Measurement("clearance_um", value, 5500.0, measurement_id=mid)


def _close(a: float, b: float, rel: float) -> None:
    assert a == pytest.approx(b, rel=rel)


def test_a_wild_teardown_beside_a_good_one_answers_like_the_good_one_alone() -> None:
    good = _post([_td(55.0, "good")])
    both = _post([_td(55.0, "good"), _td(75.0, "wild")])
    # Monte Carlo tolerance: the posterior's quantiles from ~650 effective
    # draws (the CDF's standard error ~0.01 at the median)
    for q in ("clearance_p05", "clearance_p50", "clearance_p95"):
        assert getattr(both, q) == pytest.approx(getattr(good, q), abs=0.1 * UM)
    for q in ("remaining_p05", "remaining_p50", "remaining_p95"):
        _close(getattr(both, q), getattr(good, q), 0.02)
    flags = {c.measurement_id: c.inconsistent for c in both.checks}
    assert flags == {"good": False, "wild": True}
    assert both.inconsistent_with_history


def test_a_teardown_below_the_install_clearance_does_not_steer() -> None:
    # 45 um: below the 50 um install clearance (5 of its sigmas), impossible by
    # erosion: the outlier part carries it, the answer is the oil history's
    oil = _post([])
    low = _post([_td(45.0, "low")])
    _close(low.remaining_p50, oil.remaining_p50, 0.02)
    _close(low.clearance_p50, oil.clearance_p50, 0.005)
    assert low.checks[0].inconsistent


def test_repeated_readings_share_their_model_error() -> None:
    table = small_table()
    prior = Prior(draws=16_384)  # widths to about 1 % (Monte Carlo)
    one = Measurement("rise_time_ms", 44.0, 5500.0)
    hundred = _post([one] * 100, table=table, prior=prior)
    # one reading with no noise at all: the model error's floor alone
    floor = _post(
        [Measurement("rise_time_ms", 44.0, 5500.0, sigma=1e-4)],
        table=table,
        prior=prior,
    )
    width = {
        name: (p.clearance_p95 - p.clearance_p05, p.threshold_p95 - p.threshold_p05)
        for name, p in (("hundred", hundred), ("floor", floor))
    }
    # a hundred copies carry at most the floor's information (to Monte Carlo
    # noise, 3 % of a width): their shared model error is not averaged away
    for k in (0, 1):  # clearance, threshold
        assert width["hundred"][k] >= 0.97 * width["floor"][k]
    # and about that much: the copies' reading noise is averaged
    assert width["hundred"][0] <= 1.05 * width["floor"][0]


@pytest.mark.parametrize("rise_ms", [5.0, 30.0, 80.0])
def test_a_reading_cannot_move_the_unit_outside_its_tolerances(rise_ms: float) -> None:
    table = small_table()
    p = _post([Measurement("rise_time_ms", rise_ms, 5500.0)], table=table)
    units = np.asarray(table.unit_thresholds)
    # the units within the type's tolerances, widened by 3 residual sigmas
    # (Prior().threshold_sigma, 0.5 um)
    assert p.threshold_p05 >= units.min() - 1.5 * UM
    assert p.threshold_p95 <= units.max() + 1.5 * UM
    assert p.threshold_p05 > 50.0 * UM  # never below the install clearance


def test_a_posterior_outside_the_model_range_is_flagged() -> None:
    table = small_table()
    ok = _post([_td(56.0, "td")], table=table)
    assert not ok.out_of_model_range
    # a long run at level 12: the clearance far beyond the tables' grid
    far = assimilate(
        PAPER_VALVE,
        [0.0, 10_000.0, 30_000.0],
        [12.0, 12.0, 12.0],
        [Measurement("dead_zone_ma", 3.3, 30_000.0)],
        table=table,
    )
    grid = np.asarray(table.clearances)
    assert far.clearance_p95 > grid[-1]
    assert far.out_of_model_range


def test_survival_conditions_the_posterior_and_keeps_the_unconditioned() -> None:
    td = [_td(58.0, "td")]
    plain = _post(td)
    alive = _post(td, survived_to_cycles=5500.0)
    assert plain.survived_to_cycles is None
    assert alive.survived_to_cycles == 5500.0
    assert plain.probability_failed > 0.0
    assert alive.probability_failed < 0.1 * plain.probability_failed
    # the unconditioned probability from the same draws, to the weights' noise
    assert alive.probability_failed_unconditioned == pytest.approx(
        plain.probability_failed, abs=0.02
    )
    # conditioning removes only early-failing mass: p05 rises, p95 keeps
    assert alive.remaining_p05 >= plain.remaining_p05
    _close(alive.remaining_p95, plain.remaining_p95, 0.05)
    # the condition is not a reading: no check, not counted
    assert len(alive.checks) == 1
    assert alive.measurements_used == 1
