"""Level steps in a history (a flush or fluid change): no interpolation across."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine import forecast, history, uncertainty
from engine.exceptions import InputRangeError

K = 1e-9  # depth per cycle at level 6 [m]
X0 = 50e-6


def _erosion(cycles, levels, as_of, steps=None):
    return history.clearance_history(
        None,
        cycles,
        levels,
        initial_clearance=X0,
        depth_per_cycle=K,
        as_of_cycles=as_of,
        level_steps=steps,
    ).erosion


def test_wear_before_a_step_is_unchanged_by_a_later_sample():
    before = _erosion([0, 2000], [9, 9], 3000)
    after = _erosion([0, 2000, 4000], [9, 9, 5], 3000, steps=[3000])
    assert after == before == pytest.approx(3000 * K * 8)
    # without the step the clean sample is blended in from 2000 (linear 9 -> 5)
    blended = _erosion([0, 2000, 4000], [9, 9, 5], 3000)
    assert blended < before


def test_step_holds_each_side_and_matches_closed_form():
    got = _erosion([0, 1000, 3000], [6, 8, 4], 3000, steps=[2500])
    # 0-1000: 6 -> 8 linear: 1000 k (4 - 1) / (2 ln 2); 1000-2500 level 8 held;
    # 2500-3000 level 4 held back to the step.
    expected = K * (1000 * 3 / (2 * math.log(2)) + 1500 * 4 + 500 * 0.25)
    assert got == pytest.approx(expected, rel=1e-12)
    # a step at a sample's count: that sample is taken after the event (level 6
    # held to it), then linear 8 -> 4 as usual
    at_sample = _erosion([0, 1000, 3000], [6, 8, 4], 3000, steps=[1000])
    expected = K * (1000 * 1 + 2000 * (4 - 0.25) / (4 * math.log(2)))
    assert at_sample == pytest.approx(expected, rel=1e-12)
    # steps before the first or after the last sample change nothing
    plain = _erosion([0, 1000], [6, 8], 2000)
    assert _erosion([0, 1000], [6, 8], 2000, steps=[-5, 1500]) == plain


def test_steps_reach_the_forecast_and_the_distribution():
    args = {"initial_clearance": X0, "depth_per_cycle": K, "threshold": X0 + 10e-6}
    plain = forecast.remaining_life(
        None, [0, 2000, 4000], [9, 9, 5], as_of_cycles=4000, **args
    )
    stepped = forecast.remaining_life(
        None, [0, 2000, 4000], [9, 9, 5], as_of_cycles=4000, level_steps=[3000], **args
    )
    assert stepped.clearance == pytest.approx(X0 + K * (3000 * 8 + 1000 * 0.5))
    assert stepped.clearance > plain.clearance
    dist = uncertainty.remaining_life_distribution(
        None,
        np.arange(0, 20_000, 1000),
        np.full(20, 7.0),
        as_of_cycles=19_000,
        level_steps=[2500],
        **args,
    )
    assert dist.deterministic.clearance == pytest.approx(X0 + K * 19_000 * 2)
    assert dist.clearance_p05 < dist.deterministic.clearance < dist.clearance_p95


def test_bad_steps_are_refused():
    with pytest.raises(InputRangeError, match="level_steps"):
        history.validate_history([0, 1], [6, 6], level_steps=[float("nan")])
