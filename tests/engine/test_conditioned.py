"""The compiled conditioned answer (:mod:`engine.conditioned`) is the numpy
path's (:meth:`engine.uncertainty._Sample.conditioned_quantiles` and the failed
probabilities), and it applies exactly where it mirrors that path."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

import engine.uncertainty as uncertainty
from engine.conditioned import conditioned_answer
from engine.forecast import Forecast
from engine.uncertainty import Uncertainty
from tests.engine.test_uncertainty import CASES, TH, X0, K

LEVELS = np.array([0.05, 0.5, 0.95])
REL = 1e-12
"""The two paths differ only in their sums' rounding (pairwise in numpy, in
sequence compiled): about 1e-16 per term over 512 draws."""


def _survived_sample(case: dict[str, Any], back: float, **u: Any) -> Any:
    kw = dict(case)
    kw.pop("reading", None)
    cycles, levels = kw.pop("cycles"), kw.pop("levels")
    as_of = float(kw.pop("as_of_cycles"))
    return uncertainty._draws(
        None,
        cycles,
        levels,
        0.0,
        kw.pop("initial_clearance", X0),
        as_of,
        kw.pop("forecast", uncertainty.HOLD),
        False,
        kw.pop("threshold", TH),
        kw.pop("depth_per_cycle", K),
        None,
        Uncertainty(**u),
        kw.pop("measured", None),
        kw.pop("threshold_distribution", None),
        None,
        max(as_of - back, float(max(cycles))),  # from the last sample
    )


HOLD = {n: c for n, c in CASES.items() if "forecast" not in c} | {
    # near its end: over a quarter of the draws failed before the survival
    # count, the p05 and p50 of remaining cycles 0 (below the grid's first CDF)
    "near-failure": {
        "cycles": [0, 1000, 2000],
        "levels": [10, 11, 11],
        "as_of_cycles": 2600,
    },
    # every draw past its threshold by the as-of count
    "worn-out": {
        "cycles": [0, 2000, 4000],
        "levels": [9, 10, 11],
        "as_of_cycles": 6000,
    },
}


@pytest.mark.parametrize("name", sorted(HOLD))
@pytest.mark.parametrize("back", [0.0, 500.0])
def test_compiled_is_the_numpy_answer(name: str, back: float) -> None:
    s = _survived_sample(HOLD[name], back)
    got = s.compiled_conditioned(LEVELS)
    assert got is not None
    quantiles, failed, unconditioned = got
    want = s.conditioned_quantiles(LEVELS)
    for g, w in zip(quantiles, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=REL, atol=0.0)
    assert math.isclose(
        failed, s.conditioned_probability_failed(), rel_tol=REL, abs_tol=1e-15
    )
    assert math.isclose(
        unconditioned, s.probability_failed(), rel_tol=REL, abs_tol=1e-15
    )


def test_near_failure_answer_is_zero_remaining_at_p05() -> None:
    """The case the stepping search leaves below the grid: p05 and p50 of
    remaining cycles are 0 (the conditioned share failed exceeds one half)."""
    s = _survived_sample(HOLD["near-failure"], 500.0)
    got = s.compiled_conditioned(LEVELS)
    assert got is not None
    (_, remaining, _), failed, _ = got
    assert remaining[0] == 0.0
    assert remaining[1] == 0.0
    assert remaining[2] > 0.0
    assert failed > 0.5


@pytest.mark.parametrize(
    ("change", "value"),
    [("forecast", Forecast(scenario="schedule")), ("survival", None)],
)
def test_compiled_applies_only_where_it_mirrors(change: str, value: Any) -> None:
    """A scheduled future (several segments) and an answer not conditioned on
    survival take the numpy path."""
    case = dict(CASES["worked-hold"])
    if change == "forecast":
        case["forecast"] = value
        s = _survived_sample(case, 0.0)
    else:
        s = dataclasses.replace(_survived_sample(case, 0.0), survival_exposure=None)
    assert s.compiled_conditioned(LEVELS) is None


def test_no_surviving_draw_falls_back() -> None:
    """Every draw failed by the survival count: no answer from the kernel."""
    n = 8
    ones = np.ones(n)
    assert (
        conditioned_answer(
            *(ones,) * 4,
            1e6 * ones,  # survival exposure far past the failure exposure
            ones,
            61e-6 * ones,
            ones,
            x0=50e-6,
            depth_per_cycle=1e-9,
            sigma=0.35,
            levels=LEVELS,
            probs=uncertainty._conditioned_probs(LEVELS),
            table=uncertainty._CDF_TABLE,
            diff=uncertainty._CDF_DIFF,
            lo=uncertainty._CDF_LO,
            step=uncertainty._CDF_STEP,
        )
        is None
    )
