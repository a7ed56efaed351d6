"""Long series thinned to what a picture can show: a min/max envelope per column.

A clearance history of 50,000 samples drawn point by point is 50,000 path
vertices (SVG text, Agg work) for an axis about 700 pixels wide. Within one
pixel column a line is drawn from where it enters to where it leaves, through
its lowest and highest point there; those four points per column (the M4
reduction: first, minimum, maximum, last, in the order of ``x``) draw the same
line at that resolution. :func:`envelope_indices` picks them, vectorised, in
``O(n log n)`` for ``n`` points.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

COLUMNS = 1600
"""Columns the envelope keeps (twice a figure's width in pixels at 100 dpi, so an
SVG enlarged twice looks the same). [1]"""


def envelope_indices(x: ArrayLike, y: ArrayLike, columns: int = COLUMNS) -> NDArray:
    """Indices of the points that draw ``(x, y)`` as a line at ``columns`` columns.

    Parameters
    ----------
    x : array_like
        Abscissae, non-decreasing (flight cycles). [any]
    y : array_like
        Ordinates, same length as ``x``; NaN is kept where it falls. [any]
    columns : int, optional
        Columns of equal width across ``[x[0], x[-1]]``.

    Returns
    -------
    ndarray of int
        Increasing indices into ``x``: every point when there are at most
        ``4 * columns``; otherwise per column its first, lowest, highest and last
        point (each once), so the line keeps its ends, every extreme and its
        order.
    """
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    n = xs.size
    if ys.shape != xs.shape:
        raise ValueError(f"x and y differ in shape: {xs.shape} and {ys.shape}")
    if n <= 4 * columns or not (np.isfinite(xs[0]) and np.isfinite(xs[-1])):
        return np.arange(n)
    span = xs[-1] - xs[0]
    if span <= 0.0:
        col = np.zeros(n, dtype=np.int64)
    else:
        col = np.minimum(
            ((xs - xs[0]) * (columns / span)).astype(np.int64), columns - 1
        )
    # Columns are contiguous runs (x is sorted): their starts and ends.
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    ends = np.r_[starts[1:], n] - 1
    # Within each column, points by y (NaN last): the first is the lowest, the
    # last finite one the highest.
    order = np.lexsort((ys, col))
    lowest = order[starts]
    finite = np.isfinite(ys[order])
    last_finite = np.maximum.accumulate(np.where(finite, np.arange(n), -1))
    top = last_finite[ends]
    highest = np.where(top >= starts, order[np.maximum(top, 0)], lowest)
    keep = np.concatenate((starts, lowest, highest, ends))
    if not np.all(np.isfinite(ys)):
        keep = np.concatenate((keep, np.flatnonzero(~np.isfinite(ys))))
    return np.unique(keep)
