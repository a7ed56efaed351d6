"""Survival conditioning of the unmeasured Monte Carlo: a valve in service
without a failure report has its threshold above its clearance at its latest
recorded count."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import engine.uncertainty as uncertainty
from engine.forecast import Forecast
from engine.uncertainty import Uncertainty, remaining_life_distribution
from tests.engine.test_uncertainty import CASES, LEVELS, TH, X0, K, _plain, _sample

UM = 1e-6


def _kw(case: dict[str, Any]) -> dict[str, Any]:
    kw = {k: v for k, v in case.items() if k not in ("cycles", "levels", "reading")}
    kw.setdefault("initial_clearance", X0)
    kw.setdefault("depth_per_cycle", K)
    kw.setdefault("threshold", TH)
    return kw


def _reference(
    case: dict[str, Any], survived: float, reading: str, mp: pytest.MonkeyPatch
) -> tuple[np.ndarray, ...]:
    """Plain draws (1e6) kept where the clearance at ``survived`` is below the
    threshold: rejection sampling, independent of the closed-form conditioning."""
    mp.setattr(uncertainty, "_sobol_draws", lambda seed, n, cols: _plain(n, cols))
    u = Uncertainty(draws=1_000_000, class_reading=reading)
    now = _sample(case, u)
    then = _sample({**case, "as_of_cycles": survived}, u)
    alive = then.x < then.threshold
    return now.x[alive], now.left[alive], now.health[alive]


@pytest.mark.parametrize(
    "name",
    ["worked-hold", "worked-schedule", "worked-distribution", "upper-bound-measured"],
)
@pytest.mark.parametrize("back", [0.0, 700.0])
def test_conditioned_quantiles_match_rejection_sampling(
    name: str, back: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    case = dict(CASES[name])
    reading = case.pop("reading", "centred")
    survived = float(case["as_of_cycles"]) - back
    got = remaining_life_distribution(
        None,
        case["cycles"],
        case["levels"],
        **_kw(case),
        uncertainty=Uncertainty(class_reading=reading),
        survived_to_cycles=survived,
    )
    with monkeypatch.context() as mp:
        reference = _reference(case, survived, reading, mp)
    quantiles = (
        (got.clearance_p05, got.clearance_p50, got.clearance_p95),
        (got.remaining_p05, got.remaining_p50, got.remaining_p95),
        (got.health_p05, got.health_p50, got.health_p95),
    )
    for what, ref, qs in zip(
        ("clearance", "remaining", "health"), reference, quantiles, strict=True
    ):
        ref = np.sort(ref)
        for level, q in zip(LEVELS, qs, strict=True):
            below = np.searchsorted(ref, q, side="left") / ref.size
            at_or_below = np.searchsorted(ref, q, side="right") / ref.size
            # the Sobol estimate's CDF error at 512 draws (the unconditioned
            # answer's 0.005, the weighted grid adding its interpolation)
            assert below - 0.01 <= level <= at_or_below + 0.01, (what, level, q)
    if back == 0.0:
        assert got.probability_failed == 0.0
    assert got.survived_to_cycles == survived


def test_conditioning_lifts_p05_of_a_valve_near_its_threshold() -> None:
    # a valve whose unconditioned p05 is 0 (over 5 % of its draws already past
    # their threshold) gets a p05 > 0 once known to be working now
    kw = {"initial_clearance": X0, "depth_per_cycle": K, "threshold": TH}
    args = ([0.0, 2000.0, 4000.0, 6000.0], [6.0, 7.0, 8.0, 8.0])
    plain = remaining_life_distribution(None, *args, as_of_cycles=7000.0, **kw)
    alive = remaining_life_distribution(
        None, *args, as_of_cycles=7000.0, survived_to_cycles=7000.0, **kw
    )
    assert plain.remaining_p05 == 0.0
    assert plain.probability_failed >= 0.05
    assert alive.remaining_p05 > 0.0
    assert alive.probability_failed == 0.0
    assert alive.probability_failed_unconditioned == pytest.approx(
        plain.probability_failed
    )
    # conditioning only removes the failed draws' mass: every quantile rises
    assert alive.remaining_p50 >= plain.remaining_p50
    assert alive.clearance_p95 <= plain.clearance_p95


def test_no_condition_is_the_plain_answer() -> None:
    kw = {"initial_clearance": X0, "depth_per_cycle": K, "threshold": TH}
    args = ([0.0, 2000.0, 4000.0], [6.0, 7.0, 8.0])
    plain = remaining_life_distribution(None, *args, as_of_cycles=5000.0, **kw)
    assert plain.survived_to_cycles is None
    assert plain.probability_failed == plain.probability_failed_unconditioned


def test_survival_count_is_checked() -> None:
    kw = {"initial_clearance": X0, "depth_per_cycle": K, "threshold": TH}
    args = ([0.0, 2000.0, 4000.0], [6.0, 7.0, 8.0])
    with pytest.raises(uncertainty.InputRangeError, match="survived_to_cycles"):
        remaining_life_distribution(
            None, *args, as_of_cycles=5000.0, survived_to_cycles=6000.0, **kw
        )
    with pytest.raises(uncertainty.InputRangeError, match="survived_to_cycles"):
        remaining_life_distribution(
            None, *args, as_of_cycles=5000.0, survived_to_cycles=3000.0, **kw
        )
    _ = Forecast
