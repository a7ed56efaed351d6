"""Progress reports of the threshold distribution: each stage in order, counts
that end at their totals, in the calling process and through the worker pool,
and the same table as without reporting."""

from __future__ import annotations

import numpy as np
import pytest

from engine import threshold_distribution as td
from engine.parameters import PAPER_VALVE, with_overrides

SCREENING, DRAWS = "acceptance_screening", "threshold_draws"


def _reported(**kwargs: object) -> tuple[td.ThresholdDistribution, list[tuple]]:
    reports: list[tuple] = []
    dist = td.threshold_distribution(
        PAPER_VALVE,
        n_calibration=2,
        n_unit=4,
        progress=lambda *r: reports.append(r),
        **kwargs,
    )
    return dist, reports


@pytest.fixture(scope="module")
def plain() -> td.ThresholdDistribution:
    return td.threshold_distribution(PAPER_VALVE, n_calibration=2, n_unit=4)


def _check(dist: td.ThresholdDistribution, reports: list[tuple], chunk: int) -> None:
    stages = [r[0] for r in reports]
    n_screen = stages.count(SCREENING)
    # the screening first (nfpsv-paper has an acceptance test), then the draws
    assert n_screen >= 1
    assert stages == [SCREENING] * n_screen + [DRAWS] * (len(stages) - n_screen)
    screening, draws = reports[:n_screen], reports[n_screen:]
    # the first two rounds (2 rows x 2 rounds x 4 units) are one batch
    first = [r for r in screening if r[2] == dist.screened]
    assert first[-1] == (SCREENING, 16, 16)
    for _, done, total in screening:
        assert 0 < done <= total
    assert [r[1] for r in screening] == sorted(r[1] for r in screening)
    # a batch of further rounds for rows still short: whole rounds of 4 units
    assert all(total % 4 == 0 for _, _, total in screening)
    # the draws: 0 at the start, after every chunk, and all at the end
    n = dist.draws.size
    want = sorted({0, *range(chunk, n + 1, chunk), n})
    assert draws == [(DRAWS, k, n) for k in want]


def test_progress_in_this_process(plain, monkeypatch):
    monkeypatch.setattr(td, "_CHUNK", 2)
    dist, reports = _reported()
    _check(dist, reports, 2)
    # reporting changes nothing of the table
    assert np.array_equal(dist.draws, plain.draws)
    assert dist.governing == plain.governing


def test_progress_through_the_worker_pool(plain, monkeypatch):
    # the production path (two spawned workers) with the pool's lower limit
    # removed: results come back in draw order, chunk by chunk
    monkeypatch.setattr(td, "_PARALLEL_FROM", 1)
    dist, reports = _reported(processes=2)
    _check(dist, reports, td._CHUNK)
    assert np.array_equal(dist.draws, plain.draws)


def test_fixed_threshold_reports_nothing():
    reports: list[tuple] = []
    fixed = with_overrides(PAPER_VALVE, {"wear.failure_threshold": 65e-6})
    td.threshold_distribution(
        fixed, n_calibration=2, n_unit=2, progress=lambda *r: reports.append(r)
    )
    assert reports == []
