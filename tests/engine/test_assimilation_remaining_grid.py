"""The posterior's remaining-life quantile grid (engine.assimilation), which the
fleet's due list reads its probabilities off."""

from __future__ import annotations

import numpy as np

from engine.assimilation import REMAINING_LEVELS, Measurement, Prior, assimilate
from engine.life import paper_depth_per_cycle

UM = 1e-6


def test_the_grid_holds_the_reported_quantiles_and_the_weighted_cdf() -> None:
    p = assimilate(
        None,
        [0.0, 4000.0],
        [6.0, 8.0],
        [Measurement("clearance_um", 53.0, 4000.0, sigma=0.5)],
        initial_clearance=50 * UM,
        threshold=61 * UM,
        depth_per_cycle=paper_depth_per_cycle(),
        prior=Prior(),
        as_of_cycles=5000,
    )
    q = np.asarray(p.remaining_quantiles)
    assert q.shape == REMAINING_LEVELS.shape == (101,)
    assert np.all(np.diff(q) >= 0)
    # the reported quantiles are the grid's nodes at 0.05, 0.5, 0.95
    np.testing.assert_allclose(
        q[[5, 50, 95]], [p.remaining_p05, p.remaining_p50, p.remaining_p95], rtol=1e-9
    )
    # a measured clearance of 53 um with 61 um to go: thousands of cycles left
    assert 1000 < p.remaining_p50 < 1e6
