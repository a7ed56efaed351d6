"""Fleet learning of the erosion-rate factor (engine.population)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.assimilation import LOG_FACTOR_GRID, FactorEvidence, Prior
from engine.exceptions import InputRangeError
from engine.population import MIN_VALVES, fit_population


def _fleet(n: int, mu: float, tau: float, seed: int = 1) -> list[FactorEvidence]:
    rng = np.random.default_rng(seed)
    truth = mu + tau * rng.standard_normal(n)
    sd = rng.uniform(0.1, 0.4, n)
    seen = truth + sd * rng.standard_normal(n)
    return [FactorEvidence.gaussian(m, s, 3) for m, s in zip(seen, sd, strict=True)]


def test_recovers_a_known_population_with_an_honest_interval() -> None:
    pop = fit_population(_fleet(2000, math.log(1.6), 0.5))
    assert pop.median == pytest.approx(1.6, rel=0.04)
    assert pop.log_sigma == pytest.approx(0.5, rel=0.06)
    assert pop.median_p05 < 1.6 * 1.02
    assert pop.median_p95 > 1.6 * 0.98
    assert pop.median_p05 < pop.median < pop.median_p95
    assert pop.log_sigma_p05 < pop.log_sigma < pop.log_sigma_p95
    assert pop.valves == 2000
    assert pop.measurements == 6000
    assert pop.active


def test_few_valves_stay_near_the_default() -> None:
    ev = _fleet(3, math.log(2.5), 0.3, seed=4)
    pop = fit_population(ev)
    mean_seen = float(np.mean([e.mean for e in ev]))
    assert 0.0 < math.log(pop.median) < mean_seen  # shrunk towards the default
    assert not pop.active
    assert pop.valves == 3 < MIN_VALVES
    assert pop.prior().source == "default"
    assert pop.prior().erosion_factor_median == 1.0
    empty = fit_population([])
    assert empty.median == 1.0
    assert empty.log_sigma == 0.35
    assert not empty.active


def test_removed_for_cause_are_left_out() -> None:
    base = _fleet(400, math.log(1.6), 0.5)
    biased = _fleet(100, math.log(4.0), 0.2, seed=9)
    flags = [False] * 400 + [True] * 100
    kept = fit_population(base + biased, removed_for_cause=flags)
    alone = fit_population(base)
    assert kept.median == pytest.approx(alone.median, rel=1e-9)
    assert kept.excluded == 100
    assert kept.valves == 400
    naive = fit_population(
        base + biased, removed_for_cause=flags, exclude_removed_for_cause=False
    )
    assert naive.median > 1.15 * alone.median
    with pytest.raises(InputRangeError, match="removed_for_cause"):
        fit_population(base, removed_for_cause=[True])


def test_one_sided_evidence_is_used_whole() -> None:
    """Lower bounds only (failures, no teardown): a Gaussian summary would be
    wrong; the grid likelihood is censored data, as it should be."""
    rng = np.random.default_rng(3)
    truth = math.log(1.6) + 0.5 * rng.standard_normal(3000)
    bound = truth - np.abs(0.3 * rng.standard_normal(3000))  # ln f > bound
    from scipy.special import log_ndtr

    ev = []
    for b in bound:
        ll = log_ndtr((LOG_FACTOR_GRID - b) / 0.05)
        ev.append(FactorEvidence(tuple((ll - ll.max()).tolist()), float(b), 1.0, 1))
    pop = fit_population(ev, prior_valves=0.0)
    # the bounds alone fix the lower side; the upper side comes from the prior
    # shape (normal): the median is not below the bounds' centre
    assert math.log(pop.median) > float(np.median(bound))


def test_the_population_is_the_prior_of_every_valve() -> None:
    pop = fit_population(_fleet(50, math.log(1.6), 0.5))
    prior = pop.prior(Prior(draws=4096))
    assert prior.source == "fleet"
    assert prior.draws == 4096
    assert prior.erosion_factor_median == pop.median
    assert prior.erosion_sigma_ln == pop.log_sigma
