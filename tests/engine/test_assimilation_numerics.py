"""The assimilation's fast numerical kernels (engine.assimilation) against their
reference definitions: numpy, scipy and hand-built level paths."""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from engine.assimilation import _cumsum_rows, _fast_ndtr, _logaddexp, _pieces


def test_the_single_precision_normal_cdf_is_scipys_to_3e_7() -> None:
    x = np.concatenate(
        (np.linspace(-9.0, 9.0, 20_001), [0.0, -0.0, 40.0, -40.0, np.inf, -np.inf])
    ).astype(np.float32)
    got = _fast_ndtr(x.copy())
    assert got.dtype == np.float32
    want = ndtr(x.astype(np.float64))
    assert np.max(np.abs(got - want)) < 3e-7
    # the branch-free select: the upper half is 1 - tail, the lower the tail
    assert got[-2] == 1.0
    assert got[-1] == 0.0
    assert got[-6] == got[-5] == np.float32(0.5)
    mid = np.abs(x[:20_001]) < 5.0
    assert np.max(np.abs(got[:20_001] + got[20_000::-1] - 1.0)[mid]) < 2e-7


def test_logaddexp_is_numpys() -> None:
    rng = np.random.default_rng(3)
    a = 50.0 * rng.standard_normal(4096)
    b = 50.0 * rng.standard_normal(4096)
    b[:10] = a[:10]  # equal: a + ln 2
    b[10:20] = a[10:20] - 800.0  # the smaller one underflows
    want = np.logaddexp(a, b)
    np.testing.assert_allclose(_logaddexp(a, b), want, rtol=1e-14, atol=0.0)
    np.testing.assert_array_equal(_logaddexp(a[10:20], b[10:20]), a[10:20])


def test_row_cumsum_is_numpys_bit_for_bit() -> None:
    g = np.random.default_rng(4).standard_normal((21, 333))
    np.testing.assert_array_equal(_cumsum_rows(g.copy()), np.cumsum(g, axis=0))


def test_pieces_of_a_level_path_by_hand() -> None:
    """Install at 0, samples at 100 and 200, stops at 150 and 250: before the
    first sample the level is the first's, a stop cuts the interval halfway,
    after the last sample the level is the last's."""
    p = _pieces(np.array([100.0, 200.0]), 0.0, np.array([150.0, 250.0]))
    np.testing.assert_array_equal(p.n, [100.0, 50.0, 50.0, 50.0])
    np.testing.assert_array_equal(p.end, [100.0, 150.0, 200.0, 250.0])
    np.testing.assert_array_equal(p.ia, [0, 0, 0, 1])
    np.testing.assert_array_equal(p.ib, [0, 1, 1, 1])
    np.testing.assert_array_equal(p.fs, [0.0, 0.0, 0.5, 0.0])
    np.testing.assert_array_equal(p.fe, [0.0, 0.5, 1.0, 0.0])
