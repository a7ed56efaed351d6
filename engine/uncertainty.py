"""Monte Carlo uncertainty of a valve's clearance and remaining life (model.md sec 7).

:func:`remaining_life_distribution` draws the erosion-rate factor, the threshold
(from the type's threshold distribution) and each oil sample's level error
(:class:`Uncertainty`) on scrambled Sobol points and returns p05/p50/p95 of
clearance, remaining cycles and health (:class:`LifeDistribution`) with the
deterministic answer of :func:`engine.forecast.remaining_life`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.special import ndtr, ndtri
from scipy.stats import qmc

from engine.conditioned import conditioned_answer
from engine.exceptions import InputRangeError
from engine.forecast import (
    HOLD,
    Forecast,
    RemainingLife,
    _crossing,
    _deterministic,
    _prepare,
    _Prepared,
)
from engine.history import OilHistory, _Segments
from engine.life import FloatArray, WearMap, _exposure
from engine.parameters import ValveType
from engine.threshold import health_index
from engine.units import MICROMETRE

__all__ = [
    "CLASS_READINGS",
    "DEFAULT_DRAWS",
    "DEFAULT_SEED",
    "LifeDistribution",
    "OrderedThreshold",
    "Uncertainty",
    "remaining_life_distribution",
]

DEFAULT_DRAWS = 512
"""Default number of Monte Carlo draws (scrambled Sobol points; a power of 2)."""
DEFAULT_SEED = 20_261_213
"""Fixed seed of the Monte Carlo draws (answers are reproducible)."""
TAIL_SAMPLES = 8
"""Samples before the as-of count whose level noise is drawn exactly (see
:func:`remaining_life_distribution`)."""
SOBOL_SAMPLES = 60
"""Sample-level errors drawn from the Sobol sequence (the latest first); errors of
further samples (a long known future) are pseudo-random."""
CLASS_READINGS: tuple[str, ...] = ("centred", "upper_bound")
"""How a sample given only as a class is read in the Monte Carlo.

``"centred"``: level :math:`k \\pm` ``level_halfwidth`` (``nfpsv-paper``'s reading);
``"upper_bound"``: level uniform in :math:`(k-1, k]` (a class is an upper bound on
the counts; the consistent preset ``nfpsv-steel``)."""

_HEAD = 4  # Sobol dimensions before the sample errors
_U_EPS = 1e-12


class _ThresholdSampler(Protocol):
    """What the Monte Carlo needs of a threshold distribution.

    :class:`engine.threshold_distribution.ThresholdDistribution` is one: a point
    (nominal) threshold and a map from two uniforms, the calibration's and the
    unit's, to thresholds. Hashable (by identity: the draws it gives are cached
    per distribution object).
    """

    def __hash__(self) -> int:
        """Identity hash (frozen dataclasses with ``eq=False`` have it)."""
        ...

    @property
    def nominal(self) -> float:
        """The point eq 24 threshold. [m]"""
        ...

    def sample(
        self, u_calibration: npt.NDArray[np.float64], u_unit: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """Thresholds for uniforms in [0, 1). [m]"""
        ...


class _ThresholdTable(Protocol):
    """A threshold distribution as a table of draws (what
    :class:`OrderedThreshold` is made from)."""

    @property
    def nominal(self) -> float:
        """The point eq 24 threshold. [m]"""
        ...

    @property
    def draws(self) -> npt.NDArray[np.float64]:
        """Thresholds, shape (n_calibration, n_unit): a row shares one calibration
        draw. [m]"""
        ...


@dataclass(frozen=True, slots=True, eq=False)
class OrderedThreshold:
    """A threshold distribution laid out for quasi-Monte Carlo sampling.

    The same distribution as the table it is made from (a calibration row
    uniformly, then a unit draw within it), but with the rows ordered by their
    median and each row sorted, so that a draw's threshold is monotone in its
    unit coordinate (linear between the row's order statistics) and nearly so
    in its calibration coordinate: the Sobol points then integrate it well.

    Attributes
    ----------
    nominal : float
        The point eq 24 threshold. [m]
    table : ndarray
        Thresholds, shape (n_calibration, n_unit), rows by median, each sorted. [m]
    """

    nominal: float
    table: npt.NDArray[np.float64]

    @classmethod
    def of(cls, distribution: _ThresholdTable) -> OrderedThreshold:
        """Lay out a threshold distribution's table (do it once per type).

        Parameters
        ----------
        distribution : ThresholdDistribution
            E.g. :class:`engine.threshold_distribution.ThresholdDistribution`.

        Returns
        -------
        OrderedThreshold
            The same draws, ordered.

        Raises
        ------
        InputRangeError
            If the table is empty, not two-dimensional, or not finite and positive.
        """
        draws = np.array(distribution.draws, dtype=np.float64)
        if draws.ndim != 2 or draws.size == 0 or not np.all(np.isfinite(draws)):
            raise InputRangeError(
                "threshold_distribution", draws.shape, "a finite 2-D table of draws"
            )
        if np.any(draws <= 0.0):
            raise InputRangeError(
                "threshold_distribution", float(draws.min()), "thresholds > 0 m"
            )
        draws.sort(axis=1)
        order = np.argsort(np.median(draws, axis=1), kind="stable")
        table = np.ascontiguousarray(draws[order])
        table.setflags(write=False)
        return cls(float(distribution.nominal), table)

    def sample(
        self, u_calibration: npt.NDArray[np.float64], u_unit: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """Draw thresholds for uniforms in [0, 1).

        Parameters
        ----------
        u_calibration, u_unit : ndarray
            Uniforms: the calibration's (which row) and the unit's (where in it).

        Returns
        -------
        ndarray
            Thresholds. [m]
        """
        n_cal, n_unit = self.table.shape
        row = np.minimum((np.asarray(u_calibration) * n_cal).astype(np.intp), n_cal - 1)
        pos = np.clip(np.asarray(u_unit), 0.0, 1.0) * (n_unit - 1)
        lo = np.minimum(pos.astype(np.intp), max(n_unit - 2, 0))
        hi = np.minimum(lo + 1, n_unit - 1)
        w = pos - lo
        out: npt.NDArray[np.float64] = (
            self.table[row, lo] * (1.0 - w) + self.table[row, hi] * w
        )
        return out


# ------------------------------------------------------------------ Monte Carlo
@dataclass(frozen=True, slots=True)
class Uncertainty:
    """Settings of the Monte Carlo uncertainty (model.md sec 7).

    Attributes
    ----------
    draws : int
        Number of draws, 16 to 1e6 (default 512): the first ``draws`` points of a
        scrambled Sobol sequence (``scipy.stats.qmc.Sobol``; a power of 2 keeps its
        balance).
    seed : int
        Seed of the scrambling (fixed: answers are reproducible).
    erosion_sigma_ln : float
        Log-standard deviation of the erosion-rate factor, lognormal with median 1
        (default 0.35). [1]
    threshold_sigma : float
        Standard deviation of the threshold, normal (default 1 µm), used only when
        no threshold distribution is given. [m]
    level_halfwidth : float
        Half-width of a class-only sample's level error under the ``"centred"``
        reading, uniform (default 0.5, the lab's class resolution). [1]
    class_reading : {"centred", "upper_bound"}
        How a sample given only as a class is read (:data:`CLASS_READINGS`):
        ``"centred"`` (default) level :math:`k \\pm` ``level_halfwidth``;
        ``"upper_bound"`` level uniform in :math:`(k-1, k]`. The deterministic
        answer uses :math:`k` in both.
    measured_halfwidth : float
        Half-width of the level error of a sample whose level comes from particle
        counts, uniform (default 0: the level as measured). [1]
    """

    draws: int = DEFAULT_DRAWS
    seed: int = DEFAULT_SEED
    erosion_sigma_ln: float = 0.35
    threshold_sigma: float = 1.0 * MICROMETRE
    level_halfwidth: float = 0.5
    class_reading: str = "centred"
    measured_halfwidth: float = 0.0

    def __post_init__(self) -> None:
        if (
            isinstance(self.draws, bool)
            or not isinstance(self.draws, int)
            or not (16 <= self.draws <= 1_000_000)
        ):
            raise InputRangeError("draws", self.draws, "an integer 16 to 1e6")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or self.seed < 0
        ):
            raise InputRangeError("seed", self.seed, "an integer >= 0")
        for name in (
            "erosion_sigma_ln",
            "threshold_sigma",
            "level_halfwidth",
            "measured_halfwidth",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InputRangeError(name, value, "a finite number >= 0")
        for name in ("level_halfwidth", "measured_halfwidth"):
            if getattr(self, name) > 2.0:
                raise InputRangeError(name, getattr(self, name), "<= 2 levels")
        if self.class_reading not in CLASS_READINGS:
            raise InputRangeError(
                "class_reading", self.class_reading, "'centred' or 'upper_bound'"
            )


@dataclass(frozen=True, slots=True)
class LifeDistribution:
    """Result of :func:`remaining_life_distribution`.

    Attributes
    ----------
    deterministic : RemainingLife
        The answer with erosion factor 1, the threshold as computed and the levels
        as reported.
    clearance_p05, clearance_p50, clearance_p95 : float
        Quantiles of the present clearance. [m]
    remaining_p05, remaining_p50, remaining_p95 : float
        Quantiles of the remaining flight cycles. [flight cycles]
    health_p05, health_p50, health_p95 : float
        Quantiles of the health index. [1]
    probability_failed : float
        Probability that the threshold is already reached (given survival to
        ``survived_to_cycles`` when that is set: 0 when it is the as-of count). [1]
    uncertainty : Uncertainty
        The settings used.
    probability_failed_unconditioned : float
        The same without the survival condition (the prior's share of draws
        already past their threshold). [1]
    survived_to_cycles : float or None
        The count the answer is conditioned on having survived to (None: not
        conditioned). [flight cycles]
    """

    deterministic: RemainingLife
    clearance_p05: float
    clearance_p50: float
    clearance_p95: float
    remaining_p05: float
    remaining_p50: float
    remaining_p95: float
    health_p05: float
    health_p50: float
    health_p95: float
    probability_failed: float
    uncertainty: Uncertainty
    probability_failed_unconditioned: float = math.nan
    survived_to_cycles: float | None = None


_GL_NODE = 1.0 / math.sqrt(3.0)
"""Node of the two-point Gauss-Legendre rule on [-1, 1] (weights 1/2 each)."""


@dataclass(frozen=True, slots=True, eq=False)
class _Draws:
    """The standard draws of one seed and count (read-only arrays).

    ``z_factor``, ``z_early``: standard normals; ``u_calibration``, ``u_unit``:
    uniforms on (0, 1); ``z_threshold``: the normal quantiles of
    ``u_calibration`` (the threshold without a distribution; computed when
    needed if None); ``errors``:
    :math:`1 - 2u` on (-1, 1), one column per sample counted back from the
    latest (``SOBOL_SAMPLES`` columns)."""

    z_factor: FloatArray
    u_calibration: FloatArray
    u_unit: FloatArray
    z_early: FloatArray
    errors: FloatArray
    z_threshold: FloatArray | None = None


def _sobol_width(width: int) -> int:
    """Sample columns of the Sobol block for ``width`` sampled errors (8, 16, 32
    or ``SOBOL_SAMPLES``: few cached blocks)."""
    cap = 8
    while cap < width and cap < SOBOL_SAMPLES:
        cap *= 2
    return min(cap, SOBOL_SAMPLES)


@functools.lru_cache(maxsize=16)
def _sobol_draws(seed: int, n_draws: int, columns: int) -> _Draws:
    """Scrambled Sobol points (the first ``n_draws`` of ``2**ceil(log2 n)``) in
    ``4 + columns`` dimensions, transformed; the same on every call, so cached
    (0.5 MB for 1024 draws and 60 columns)."""
    sobol = qmc.Sobol(d=_HEAD + columns, scramble=True, seed=seed)
    m = max(4, math.ceil(math.log2(n_draws)))
    u = sobol.random_base2(m)[:n_draws]
    np.clip(u, _U_EPS, 1.0 - _U_EPS, out=u)
    errors = np.ascontiguousarray((1.0 - 2.0 * u[:, _HEAD:]).T)
    u_calibration = np.ascontiguousarray(u[:, 1])
    z_threshold = ndtri(u_calibration)
    out = _Draws(
        z_factor=ndtri(u[:, 0]),
        u_calibration=u_calibration,
        u_unit=np.ascontiguousarray(u[:, 2]),
        z_early=ndtri(u[:, 3]),
        errors=errors,
        z_threshold=z_threshold,
    )
    for arr in (
        out.z_factor,
        out.u_calibration,
        out.u_unit,
        out.z_early,
        errors,
        z_threshold,
    ):
        arr.setflags(write=False)
    return out


@functools.lru_cache(maxsize=16)
def _threshold_draws(sampler: _ThresholdSampler, d: _Draws) -> FloatArray:
    """The thresholds a type's distribution gives the draws ``d`` (read-only):
    they depend on the type and the draws only, so cached (keyed on the two
    objects, which compare by identity)."""
    th = np.asarray(sampler.sample(d.u_calibration, d.u_unit), dtype=np.float64)
    th.setflags(write=False)
    return th


def _unit_errors(seed: int, d: _Draws, width: int) -> FloatArray:
    """Errors on (-1, 1) for ``width`` samples in sample order (the last one
    latest), plus a final zero row; beyond the block's columns pseudo-random."""
    n = d.z_factor.size
    out = np.zeros((width + 1, n))
    k = min(width, d.errors.shape[0])
    out[width - k : width] = d.errors[:k][::-1]
    if width > k:
        rng = np.random.default_rng((seed, width))
        out[: width - k] = rng.uniform(-1.0, 1.0, size=(width - k, n))
    return out


def _quantiles(rows: FloatArray, qs: tuple[float, ...]) -> FloatArray:
    """Quantiles of each row by numpy's default ("linear") definition, shaped
    (rows, quantiles); one sort is faster than numpy.quantile's selection here."""
    ordered = np.sort(rows, axis=1)
    n = ordered.shape[1]
    pos = np.asarray(qs) * (n - 1)
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, n - 1)
    w = pos - lo
    out: FloatArray = ordered[:, lo] * (1.0 - w) + ordered[:, hi] * w
    return out


def _early_moments(
    h: OilHistory,
    end_sample: int,
    halfwidth: float | FloatArray,
    offset: float | FloatArray = 0.0,
) -> tuple[float, float]:
    """Mean and variance of the exposure up to sample ``end_sample`` under
    independent uniform level errors (sample ``i``'s on ``offset[i] +-
    halfwidth[i]``), by two-point Gauss-Legendre quadrature per error (exact for
    cubics; the exposure is an exponential of the errors, relative error < 1e-5
    at +-0.5)."""
    c, lv = h.cycles, h.levels
    m = end_sample + 1
    hw = _per_sample(halfwidth, lv.shape)[:m]
    off = _per_sample(offset, lv.shape)[:m]
    n = np.empty(m)
    n[0] = c[0] - h.install_cycles
    np.subtract(c[1:m], c[: m - 1], out=n[1:])
    base = lv[:m] + off
    node = _GL_NODE * hw
    lo = base - node  # each sample's level at the two nodes
    hi = base + node
    # interval i >= 1 runs from sample i-1 to i: (start node, end node) pairs
    a = np.empty((4, m - 1))
    a[0] = a[1] = lo[:-1]
    a[2] = a[3] = hi[:-1]
    b = np.empty((4, m - 1))
    b[0] = b[2] = lo[1:]
    b[1] = b[3] = hi[1:]
    f = _exposure(n[1:], a, b)
    # the pre-install interval depends on the first sample's error only (its end)
    pre = n[0] * np.exp2(np.array([lo[0], hi[0]]) - 6.0)
    mean = np.concatenate(([0.5 * (pre[0] + pre[1])], 0.25 * f.sum(axis=0)))
    second = np.concatenate(
        ([0.5 * (pre[0] ** 2 + pre[1] ** 2)], 0.25 * (f * f).sum(axis=0))
    )
    # conditional means: on the end's node (interval i), on the start's (i + 1)
    end_lo = np.concatenate(([pre[0]], 0.5 * (f[0] + f[2])))
    end_hi = np.concatenate(([pre[1]], 0.5 * (f[1] + f[3])))
    start_lo = 0.5 * (f[0] + f[1])
    start_hi = 0.5 * (f[2] + f[3])
    cov = 0.5 * (end_lo[:-1] * start_lo + end_hi[:-1] * start_hi) - mean[:-1] * mean[1:]
    variance = float(np.sum(second - mean * mean) + 2.0 * np.sum(cov))
    return float(np.sum(mean)), max(variance, 0.0)


def _per_sample(value: float | FloatArray, shape: tuple[int, ...]) -> FloatArray:
    """``value`` as a float array of ``shape`` (broadcast when not already)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == shape:
        return arr
    out: FloatArray = np.broadcast_to(arr, shape)
    return out


def _error_model(
    h: OilHistory, measured: FloatArray | None, u: Uncertainty
) -> tuple[FloatArray, FloatArray]:
    """Per-sample (offset, half-width) of the level error, in history order: a
    sample's level error is ``offset + halfwidth * e`` with ``e`` on (-1, 1)."""
    m = h.cycles.size
    if u.class_reading == "upper_bound":
        off = np.full(m, -0.5)
        hw = np.full(m, 0.5)
    else:
        off = np.zeros(m)
        hw = np.full(m, u.level_halfwidth)
    if measured is not None:
        off[measured] = 0.0
        hw[measured] = u.measured_halfwidth
    return off, hw


def _measured(
    measured: npt.ArrayLike | None, h: OilHistory, n_input: int
) -> FloatArray | None:
    if measured is None:
        return None
    arr = np.asarray(measured).reshape(-1)
    if arr.size != n_input or arr.dtype.kind not in "bi":
        raise InputRangeError(
            "measured", arr.shape, f"one boolean per sample ({n_input} given)"
        )
    out: FloatArray = arr.astype(bool)[h.order]
    return out


_LEVELS = np.array([0.05, 0.5, 0.95])
_AROUND = (-0.03, -0.01, 0.0, 0.01, 0.03)
"""Probability offsets of the grid on which the smoothed CDF is evaluated."""
_NEAR = (-0.01, 0.0, 0.01)
"""The offsets evaluated first (see :meth:`_Sample.quantiles`)."""
_AROUND_CONDITIONED = (-0.1, -0.03, -0.01, 0.0, 0.01, 0.03, 0.1)
"""Probability offsets of the conditioned CDF's grid (the raw draws' weighted
order statistics approximate the conditioned quantiles, so the grid is wider)."""
_NEAR_FROM = 256
"""Draws from which the near offsets' order statistics are distinct from the
farther ones' (below, the whole grid is evaluated at once)."""


_CDF_LO, _CDF_N = -8.5, 4096
_CDF_STEP = 17.0 / _CDF_N
_CDF_TABLE = ndtr(_CDF_LO + _CDF_STEP * np.arange(_CDF_N + 2))
_CDF_TABLE.setflags(write=False)
_CDF_DIFF = _CDF_TABLE[1:] - _CDF_TABLE[:-1]
_CDF_DIFF.setflags(write=False)


def _normal_cdf(t: FloatArray) -> FloatArray:
    """The standard normal CDF, interpolated in a table on [-8.5, 8.5] (error
    < 1e-6; five times faster than ``scipy.special.ndtr``), of ``z`` given as the
    table position ``t = (z + 8.5) / step`` (:func:`_table_position`: the
    callers fold the scaling into their own subtraction). ``t`` is overwritten."""
    np.maximum(t, 0.0, out=t)  # np.clip's result, without its Python wrapper
    np.minimum(t, float(_CDF_N), out=t)
    i = t.astype(np.intp)
    t -= i
    t *= _CDF_DIFF[i]  # the same differences as table[i + 1] - table[i]
    t += _CDF_TABLE[i]
    return t


def _table_position(have: FloatArray, needed: FloatArray, sigma: float) -> FloatArray:
    """Table position (see :func:`_normal_cdf`) of ``z = (have - needed) /
    sigma`` for broadcastable ``have`` and ``needed``: both scaled first (the
    smaller arrays), then one subtraction makes the result."""
    scale = 1.0 / (sigma * _CDF_STEP)
    a = np.multiply(have, scale)
    a -= _CDF_LO / _CDF_STEP
    b = np.multiply(needed, scale)
    out: FloatArray = np.subtract(a, b)
    return out


@functools.lru_cache(maxsize=32)
def _grid_index(
    n: int, levels: tuple[float, ...], around: tuple[float, ...] = _AROUND
) -> npt.NDArray[np.intp]:
    """Indices of the order statistics on which :meth:`_Sample.quantiles`
    evaluates the smoothed CDF (``around`` each level, and both ends with the
    whole grid), sorted and unique; they depend on the draw count only, so
    cached."""
    lv = np.asarray(levels, dtype=np.float64)
    probs = (lv[:, None] + np.asarray(around)).ravel()
    if around == _AROUND:
        probs = np.concatenate(([0.0, 1.0], probs))
    index = np.unique(np.clip(np.rint(probs * (n - 1)), 0, n - 1).astype(np.intp))
    index.setflags(write=False)
    return index


def _bracketed(p: FloatArray, levels: FloatArray) -> bool:
    """Whether each level lies within the CDF values ``p`` of its own three
    near points (``p`` in grid order: three per level, fewer where order
    statistics tie, which then falls back to the whole grid)."""
    if p.size != 3 * levels.size:
        return False
    tri = p.reshape(levels.size, 3)
    return bool(np.all((tri[:, 0] <= levels) & (levels <= tri[:, 2])))


def _weighted_quantile(
    values: FloatArray, weights: FloatArray, probs: FloatArray
) -> FloatArray:
    """Quantiles of ``values`` weighted by ``weights`` (mid-point rule)."""
    order = np.argsort(values)
    w = weights[order]
    cw = np.cumsum(w) - 0.5 * w
    cw /= float(cw[-1] + 0.5 * w[-1])
    out: FloatArray = np.interp(probs, cw, values[order])
    return out


def _sorted_unique(v: FloatArray) -> FloatArray:
    """``numpy.unique`` of an ascending array (the same result, without its
    sort)."""
    if v.size < 2 or np.isnan(v[-1]):
        out: FloatArray = np.unique(v)
        return out
    keep = np.empty(v.size, dtype=bool)
    keep[0] = True
    np.not_equal(v[1:], v[:-1], out=keep[1:])
    return v[keep]


def _row_mean(p: FloatArray) -> FloatArray:
    """``p.mean(axis=1)`` as numpy computes it (the sum, then one division by
    the count), without ``ndarray.mean``'s Python wrapper."""
    out: FloatArray = np.add.reduce(p, axis=1)
    out /= p.shape[1]
    return out


_TINY = 1e-300


def _log(x: FloatArray) -> FloatArray:
    """ln(max(x, 1e-300)): an exposure of 0 becomes a very small one (no -inf,
    so no NaN in differences)."""
    out: FloatArray = np.maximum(x, _TINY)
    np.log(out, out=out)
    return out


def _conditioned_probs(levels: FloatArray) -> FloatArray:
    """Probabilities of the weighted order statistics the conditioned CDFs are
    evaluated at: both ends and :data:`_AROUND_CONDITIONED` around each level."""
    probs: FloatArray = np.clip(
        np.concatenate(
            (
                [0.0, 1.0],
                (levels[:, None] + np.asarray(_AROUND_CONDITIONED)).ravel(),
            )
        ),
        0.0,
        1.0,
    )
    return probs


@dataclass(frozen=True, slots=True, eq=False)
class _Sample:
    """The draws of one answer, and their quantiles by conditional Monte Carlo.

    Given every coordinate but the erosion factor :math:`f` (lognormal,
    :math:`\\sigma`), each answer is monotone in :math:`f`, so its conditional
    CDF is a normal CDF in closed form: with :math:`E` the draw's past exposure,
    :math:`G_f = G(x_{fail}) - G(x_0)` and :math:`F(q)` its future exposure over
    :math:`q` cycles, ``clearance <= q`` iff :math:`fE \\le G(q) - G(x_0)`, and
    ``remaining <= q`` iff :math:`f (E + F(q)) \\ge G_f`. The quantiles solve
    mean conditional CDF = level (a smooth function of the other coordinates,
    which the Sobol points integrate far better than the indicator of plain
    sampling).

    Survival to a count (``survival_exposure`` :math:`E_s`, the draw's
    exposure there) is the event :math:`f E_s < G_f`, also closed form in
    :math:`f`: each CDF becomes the joint probability of its event and survival
    divided by the mean survival probability (:meth:`quantiles`)."""

    det: RemainingLife
    x: FloatArray
    left: FloatArray
    health: FloatArray
    threshold: FloatArray
    sigma: float
    x0: float
    wear: WearMap
    exposure: FloatArray
    failure_exposure: FloatArray
    future_length: FloatArray
    future_a: FloatArray
    future_b: FloatArray
    survival_exposure: FloatArray | None = None

    def _above(self, log_needed: FloatArray, log_have: FloatArray) -> FloatArray:
        """P(f * have >= needed) per element (f lognormal, median 1), from the
        logarithms (see :func:`_log`)."""
        return _normal_cdf(_table_position(log_have, log_needed, self.sigma))

    def _future_exposure(self, q: FloatArray) -> FloatArray:
        """Future exposure over ``q`` cycles (``q >= 0``), shape (len(q), draws)."""
        length = self.future_length
        if length.size == 1 and not math.isfinite(float(length[0])):
            # one open-ended segment at a constant level (``hold``, or after the
            # last known level): the general path below reduces to exactly this
            # product (its level difference is 0, so expm1(y)/y is 1)
            rate = np.subtract(self.future_a[0], 6.0)
            np.exp2(rate, out=rate)
            out1: FloatArray = rate[None, :] * q[:, None]
            return out1
        finite = length[:-1]
        before = np.concatenate(([0.0], np.cumsum(finite)))
        # exposure of the whole segments before each one (segments x draws)
        whole = _exposure(finite[:, None], self.future_a[:-1], self.future_b[:-1])
        cum = np.concatenate((np.zeros((1, whole.shape[1])), np.cumsum(whole, axis=0)))
        j = np.searchsorted(before, q, side="right") - 1  # the segment of each q
        t = q - before[j]
        seg = length[j]
        bounded = np.isfinite(seg)
        t = np.where(bounded, np.minimum(t, seg), t)
        frac = np.where(bounded, t / np.where(bounded & (seg > 0), seg, 1.0), 0.0)
        a = self.future_a[j]
        end = a + (self.future_b[j] - a) * frac[:, None]
        out: FloatArray = cum[j] + _exposure(t[:, None], a, end)
        return out

    def _cdf_clearance(self, q: FloatArray, log_e: FloatArray) -> FloatArray:
        g = np.asarray(self.wear.exposure_between(self.x0, q), dtype=np.float64)
        p = 1.0 - self._above(_log(g)[:, None], log_e[None, :])
        return _row_mean(p)

    def _cdf_health(self, q: FloatArray, log_e: FloatArray) -> FloatArray:
        # health <= q iff the clearance >= th - q (th - x0), per draw
        qc = np.minimum(np.maximum(q, 0.0), 1.0)
        if self.wear.depth_per_cycle is not None:
            # paper mode: the exposure to there is (th - x0)(1 - q)/k, so its
            # logarithm is a sum of a per-draw and a per-grid-point term
            span = _log(self.threshold - self.x0)
            span -= math.log(self.wear.depth_per_cycle)
            log_g = _log(1.0 - qc)[:, None] + span[None, :]
        else:
            th = self.threshold[None, :]
            xq = th - qc[:, None] * (th - self.x0)
            log_g = _log(
                np.asarray(self.wear.exposure_between(self.x0, xq), dtype=np.float64)
            )
        p = self._above(log_g, log_e[None, :])
        p[q >= 1.0] = 1.0
        return _row_mean(p)

    def _cdf_remaining(self, q: FloatArray, log_e: FloatArray) -> FloatArray:
        have = self._future_exposure(np.maximum(q, 0.0))
        have += self.exposure[None, :]
        p = self._above(_log(self.failure_exposure)[None, :], _log(have))
        return _row_mean(p)

    def quantiles(self, levels: FloatArray) -> tuple[FloatArray, ...]:
        """Quantiles of clearance, remaining cycles and health at ``levels``.

        The smoothed CDF is evaluated on a grid of order statistics around each
        level (offsets :data:`_AROUND`) and at the smallest and largest draw, and
        interpolated at the level. The interpolation uses only the two grid
        points around the level, so the points at the near offsets
        (:data:`_NEAR`) are evaluated first; when they bracket every level the
        answer is the one the whole grid gives, and the rest of the grid is
        evaluated only when they do not (a level beyond them, e.g. remaining 0
        at p05)."""
        ordered = np.sort(np.stack((self.x, self.left, self.health)), axis=1)
        n = ordered.shape[1]
        lv = tuple(float(v) for v in levels)
        if self.sigma == 0.0:
            raw = _quantiles(ordered, lv)
            return raw[0], raw[1], raw[2]
        index = _grid_index(n, lv)
        near = _grid_index(n, lv, _NEAR) if n >= _NEAR_FROM else None
        log_e = _log(self.exposure)
        out = []
        for row, cdf in zip(
            ordered,
            (self._cdf_clearance, self._cdf_remaining, self._cdf_health),
            strict=True,
        ):
            if near is not None:
                at = _sorted_unique(row[near])
                p_at = cdf(at, log_e)
                p_near = np.maximum.accumulate(p_at)
                if _bracketed(p_near, levels):
                    out.append(np.interp(levels, p_near, at))
                    continue
            grid = _sorted_unique(row[index])
            if near is None:
                p = cdf(grid, log_e)
            else:
                # the rest of the grid (each point's CDF is its own mean)
                p = np.empty(grid.size)
                inner = np.isin(grid, at, assume_unique=True)
                p[inner] = p_at
                p[~inner] = cdf(grid[~inner], log_e)
            p = np.maximum.accumulate(p)
            # beyond the grid's ends (the smallest and largest draw) the answer
            # is the end itself: e.g. remaining 0 when the smoothed share of
            # draws already failed exceeds the level
            out.append(np.interp(levels, p, grid))
        return out[0], out[1], out[2]

    def _failed_by_survival(self) -> FloatArray:
        """P(f E_s >= G_f) per draw: failed by the survival count."""
        assert self.survival_exposure is not None
        return self._above(_log(self.failure_exposure), _log(self.survival_exposure))

    def _joint_cdfs(
        self, gone: FloatArray
    ) -> tuple[
        Callable[[FloatArray, FloatArray], FloatArray],
        Callable[[FloatArray, FloatArray], FloatArray],
        Callable[[FloatArray, FloatArray], FloatArray],
    ]:
        """The three CDFs jointly with survival (``gone``: per draw, failed by
        the survival count), unnormalised: each the draws' mean of
        P(answer <= q and f E_s < G_f)."""
        assert self.survival_exposure is not None
        log_s = _log(self.survival_exposure)
        log_gf = _log(self.failure_exposure)
        bound = log_gf - log_s  # survival: ln f < bound

        def clearance(q: FloatArray, log_e: FloatArray) -> FloatArray:
            g = np.asarray(self.wear.exposure_between(self.x0, q), dtype=np.float64)
            t = np.minimum(_log(g)[:, None] - log_e[None, :], bound[None, :])
            p = 1.0 - self._above(t, np.zeros(1))
            return _row_mean(p)

        def remaining(q: FloatArray, log_e: FloatArray) -> FloatArray:
            have = self._future_exposure(np.maximum(q, 0.0))
            have += self.exposure[None, :]
            p = self._above(log_gf[None, :], _log(have))
            p -= gone[None, :]
            np.maximum(p, 0.0, out=p)
            return _row_mean(p)

        def health(q: FloatArray, log_e: FloatArray) -> FloatArray:
            qc = np.minimum(np.maximum(q, 0.0), 1.0)
            th = self.threshold[None, :]
            xq = th - qc[:, None] * (th - self.x0)
            log_g = _log(
                np.asarray(self.wear.exposure_between(self.x0, xq), dtype=np.float64)
            )
            p = self._above(log_g, log_e[None, :])
            p -= gone[None, :]
            np.maximum(p, 0.0, out=p)
            return _row_mean(p)

        return clearance, remaining, health

    def conditioned_quantiles(self, levels: FloatArray) -> tuple[FloatArray, ...]:
        """:meth:`quantiles` given survival to the survival count.

        Each draw weighs by its survival probability :math:`1 - P(f E_s \\ge
        G_f)`; the smoothed joint CDF (:meth:`_joint_cdfs`) divided by the mean
        survival probability is evaluated at the weighted order statistics of
        the raw draws around each level (offsets :data:`_AROUND_CONDITIONED`)
        and at the ends, and interpolated at the level."""
        gone = self._failed_by_survival()
        keep = 1.0 - gone
        total = float(np.add.reduce(keep))
        if self.sigma == 0.0 or total <= 0.0:
            alive = (
                (self.x < self.threshold).astype(np.float64)
                if (self.sigma == 0.0)
                else np.ones(self.x.size)
            )
            if self.sigma == 0.0 and self.survival_exposure is not None:
                xs = self.wear.clearance_after(self.x0, self.survival_exposure)
                alive = (np.asarray(xs) < self.threshold).astype(np.float64)
            if not alive.any():
                alive = np.ones(self.x.size)
            return tuple(
                _weighted_quantile(row, alive, levels)
                for row in (self.x, self.left, self.health)
            )
        norm = total / keep.size
        probs = _conditioned_probs(levels)
        log_e = _log(self.exposure)
        out = []
        for row, cdf in zip(
            (self.x, self.left, self.health), self._joint_cdfs(gone), strict=True
        ):
            grid = np.unique(_weighted_quantile(row, keep, probs))
            p = np.maximum.accumulate(np.minimum(cdf(grid, log_e) / norm, 1.0))
            out.append(np.interp(levels, p, grid))
        return out[0], out[1], out[2]

    def compiled_conditioned(
        self, levels: FloatArray
    ) -> tuple[tuple[FloatArray, ...], float, float] | None:
        """:meth:`conditioned_quantiles`, :meth:`conditioned_probability_failed`
        and :meth:`probability_failed` in one compiled call
        (:func:`engine.conditioned.conditioned_answer`) for the answer it
        mirrors: conditioned on survival, paper mode, the future one open-ended
        segment; else (or when no draw survives) None."""
        length = self.future_length
        k = self.wear.depth_per_cycle
        if (
            self.survival_exposure is None
            or self.sigma == 0.0
            or k is None
            or length.size != 1
            or math.isfinite(float(length[0]))
        ):
            return None
        d = self.x.size
        per_draw = [
            np.ascontiguousarray(a, dtype=np.float64)
            for a in (
                self.x,
                self.left,
                self.health,
                self.exposure,
                self.survival_exposure,
                self.failure_exposure,
                self.threshold,
                np.exp2(np.subtract(self.future_a[0], 6.0)),
            )
        ]
        if any(a.shape != (d,) for a in per_draw):
            return None
        x, left, health, expo, expo_s, expo_f, th, rate = per_draw
        res = conditioned_answer(
            x,
            left,
            health,
            expo,
            expo_s,
            expo_f,
            th,
            rate,
            x0=self.x0,
            depth_per_cycle=k,
            sigma=self.sigma,
            levels=np.ascontiguousarray(levels, dtype=np.float64),
            probs=_conditioned_probs(levels),
            table=_CDF_TABLE,
            diff=_CDF_DIFF,
            lo=_CDF_LO,
            step=_CDF_STEP,
        )
        if res is None:
            return None
        q, failed, unconditioned = res
        return (q[0], q[1], q[2]), failed, unconditioned

    def conditioned_probability_failed(self) -> float:
        """P(threshold reached by the as-of count | survived to the survival
        count)."""
        gone = self._failed_by_survival()
        keep = float(np.add.reduce(1.0 - gone))
        if keep <= 0.0:
            return 1.0
        now = self._above(_log(self.failure_exposure), _log(self.exposure))
        return float(np.add.reduce(np.maximum(now - gone, 0.0)) / keep)

    def probability_failed(self) -> float:
        """Share of draws already past their threshold."""
        if self.sigma == 0.0:
            return float(np.mean(self.x >= self.threshold))
        p = self._above(_log(self.failure_exposure), _log(self.exposure))
        return float(np.add.reduce(p) / p.size)  # p.mean(), without its wrapper


def remaining_life_distribution(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    *,
    install_cycles: float = 0.0,
    initial_clearance: float | None = None,
    as_of_cycles: float | None = None,
    forecast: Forecast = HOLD,
    feedback: bool = False,
    threshold: float | None = None,
    depth_per_cycle: float | None = None,
    sample_ids: Sequence[str] | None = None,
    uncertainty: Uncertainty | None = None,
    measured: npt.ArrayLike | None = None,
    threshold_distribution: _ThresholdSampler | None = None,
    level_steps: npt.ArrayLike | None = None,
    survived_to_cycles: float | None = None,
) -> LifeDistribution:
    """Remaining life with Monte Carlo uncertainty (model.md sec 7).

    The arguments before ``uncertainty`` are those of
    :func:`engine.forecast.remaining_life` (described there), which gives the
    deterministic answer.

    Parameters
    ----------
    valve : ValveType or None
        Valve type.
    cycles, levels : array_like
        Oil samples: flight-cycle counts and levels. [flight cycles], [1]
    install_cycles : float, optional
        Count at install. [flight cycles]
    initial_clearance : float or None, optional
        Clearance at install. [m]
    as_of_cycles : float or None, optional
        Count to forecast from. [flight cycles]
    forecast : Forecast, optional
        Levels after the last sample.
    feedback : bool, optional
        Clearance feedback (eq 19).
    threshold : float or None, optional
        Failure clearance (the deterministic answer's). [m]
    depth_per_cycle : float or None, optional
        :math:`k` at level 6. [m per flight cycle]
    sample_ids : sequence of str, optional
        Sample identifiers for error messages.
    uncertainty : Uncertainty, optional
        Draws, seed, spreads and the class reading (default
        :class:`Uncertainty()`: 512 Sobol draws, erosion factor lognormal
        sigma_ln 0.35, levels of class-only samples +-0.5 uniform).
    measured : array_like of bool, optional
        Per sample (input order): True when its level comes from particle counts
        (a continuous level, :func:`engine.contamination.measured_level`), which
        is then drawn with ``measured_halfwidth``; default: every level is a class.
    threshold_distribution : OrderedThreshold or ThresholdDistribution, optional
        The type's threshold distribution
        (:class:`engine.threshold_distribution.ThresholdDistribution`): each draw
        takes its threshold from it, calibration and unit parts from two Sobol
        coordinates, shifted by ``threshold - nominal`` when a threshold is
        given. Default: normal around the threshold with ``threshold_sigma``.
    level_steps : array_like, optional
        Counts where the level steps (flush, fluid change); see
        :func:`engine.history.validate_history`. [flight cycles]
    survived_to_cycles : float or None, optional
        A count the valve is known to have survived to (in service without a
        failure report, where a failure would be seen): the answer is
        conditioned on its threshold exceeding its clearance there. From the
        last sample to the as-of count; default None (not conditioned).
        [flight cycles]

    Returns
    -------
    LifeDistribution
        The deterministic answer and p05/p50/p95 of clearance, remaining cycles and
        health.

    Raises
    ------
    InputRangeError
        For a bad history or argument.

    Notes
    -----
    The draws are the first ``draws`` points of a scrambled Sobol sequence
    (randomised quasi-Monte Carlo): coordinates 1-4 give the erosion-rate factor
    :math:`f` (lognormal, multiplying the rate in the past and the future), the
    threshold's calibration and unit parts, and the early block below; the next
    ones the level errors of the samples, the latest first. The quantiles are
    found by conditional Monte Carlo (:class:`_Sample`): the erosion factor is
    integrated in closed form, so each draw contributes a smooth conditional CDF
    rather than a step. At the default 512 draws the 10^6-draw reference CDF at
    each reported quantile lies within +-0.004 of its level (tested to +-0.005;
    plain Monte Carlo at 512 draws has a CDF standard error of 0.022 at the
    median).

    The level errors of the ``TAIL_SAMPLES`` (8) samples before the as-of count and
    of every later one are drawn exactly; the exposure of the earlier intervals, a
    sum of many independent bounded terms, is drawn from a normal distribution with
    its exact mean and variance under the uniform errors (Gauss-Legendre
    quadrature, neighbour covariances included). With 9 samples or fewer every
    error is drawn exactly. The one neglected covariance (between the last early
    interval and the first drawn one) is below the sampling noise.
    """
    u = Uncertainty() if uncertainty is None else uncertainty
    survived = None if survived_to_cycles is None else float(survived_to_cycles)
    s = _draws(
        valve,
        cycles,
        levels,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        forecast,
        feedback,
        threshold,
        depth_per_cycle,
        sample_ids,
        u,
        measured,
        threshold_distribution,
        level_steps,
        survived_to_cycles,
    )
    compiled = s.compiled_conditioned(_LEVELS)
    if compiled is not None:
        (cq, rq, hq), failed, unconditioned = compiled
    elif s.survival_exposure is None:
        unconditioned = s.probability_failed()
        cq, rq, hq = s.quantiles(_LEVELS)
        failed = unconditioned
    else:
        unconditioned = s.probability_failed()
        cq, rq, hq = s.conditioned_quantiles(_LEVELS)
        failed = s.conditioned_probability_failed()
    return LifeDistribution(
        deterministic=s.det,
        clearance_p05=float(cq[0]),
        clearance_p50=float(cq[1]),
        clearance_p95=float(cq[2]),
        remaining_p05=float(rq[0]),
        remaining_p50=float(rq[1]),
        remaining_p95=float(rq[2]),
        health_p05=float(hq[0]),
        health_p50=float(hq[1]),
        health_p95=float(hq[2]),
        probability_failed=failed,
        uncertainty=u,
        probability_failed_unconditioned=unconditioned,
        survived_to_cycles=None if s.survival_exposure is None else survived,
    )


def _draws(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    install_cycles: float,
    initial_clearance: float | None,
    as_of_cycles: float | None,
    forecast: Forecast,
    feedback: bool,
    threshold: float | None,
    depth_per_cycle: float | None,
    sample_ids: Sequence[str] | None,
    u: Uncertainty,
    measured: npt.ArrayLike | None,
    threshold_distribution: _ThresholdSampler | None,
    level_steps: npt.ArrayLike | None = None,
    survived_to_cycles: float | None = None,
) -> _Sample:
    """The deterministic answer and the draws (see
    :func:`remaining_life_distribution`)."""
    p = _prepare(
        valve,
        cycles,
        levels,
        install_cycles,
        initial_clearance,
        as_of_cycles,
        forecast,
        feedback,
        threshold,
        depth_per_cycle,
        sample_ids,
        level_steps,
    )
    det = _deterministic(p)
    h, past, x0, wm = p.history, p.past, p.initial_clearance, p.wear
    n_input = int(np.asarray(cycles).size)
    offset, halfwidth = _error_model(h, _measured(measured, h, n_input), u)
    m = h.cycles.size
    n_draws = u.draws
    i_as_of = int(np.searchsorted(h.cycles, p.as_of, side="right")) - 1
    first = max(0, i_as_of - TAIL_SAMPLES)
    if h.level_steps.size and h.level_steps[0] <= h.cycles[first]:
        first = 0  # the early moments assume no level step: draw every error
    d = _sobol_draws(u.seed, n_draws, _sobol_width(m - first))
    factor = np.exp(u.erosion_sigma_ln * d.z_factor)
    if threshold_distribution is None:
        z = d.z_threshold if d.z_threshold is not None else ndtri(d.u_calibration)
        th = p.threshold + u.threshold_sigma * z
    else:
        th = _threshold_draws(threshold_distribution, d)
        th = th + (p.threshold - float(threshold_distribution.nominal))
    early = np.zeros(n_draws)
    noise = _unit_errors(u.seed, d, m - first)
    noise[:-1] *= halfwidth[first:, None]
    noise[:-1] += offset[first:, None]
    sub = past
    if first >= 1:
        # intervals up to sample ``first``: a normal with their exact moments
        mean, var = _early_moments(h, first, halfwidth, offset)
        early = np.maximum(mean + math.sqrt(var) * d.z_early, 0.0)
        exact = past.start + past.length > h.cycles[first]
        # the segments are in time order, so ``exact`` is a tail: slice it
        k = int(np.argmax(exact)) if exact.any() else exact.size
        pick: slice | npt.NDArray[np.bool_] = slice(k, None)
        if not exact[k:].all():
            pick = exact
        sub = _Segments(
            *(
                getattr(past, f)[pick]
                for f in ("start", "length", "base_a", "base_b", "ia", "ib", "fs", "fe")
            )
        )
    la, lb = sub.levels(noise, first)
    expo = early + np.sum(_exposure(sub.length[:, None], la, lb), axis=0)
    expo_s = None
    if survived_to_cycles is not None:
        expo_s = expo - _exposure_after(
            sub, la, lb, _survival_count(p, survived_to_cycles)
        )
    x = wm.clearance_after(x0, factor * expo)
    needed = wm.exposure_between(x, th) / factor
    fa, fb = p.future.levels(noise, first)
    left = _crossing(p.future, needed, noise, first, (fa, fb))
    health = health_index(x, x0, th)
    if fa.ndim == 1:
        fa = np.broadcast_to(fa[:, None], (fa.size, n_draws))
        fb = np.broadcast_to(fb[:, None], (fb.size, n_draws))
    return _Sample(
        det=det,
        x=x,
        left=left,
        health=health,
        threshold=th,
        sigma=u.erosion_sigma_ln,
        x0=x0,
        wear=wm,
        exposure=expo,
        failure_exposure=np.asarray(wm.exposure_between(x0, th), dtype=np.float64),
        future_length=p.future.length,
        future_a=fa,
        future_b=fb,
        survival_exposure=expo_s,
    )


def _survival_count(p: _Prepared, survived_to_cycles: float) -> float:
    """The survival count, checked: from the last sample to the as-of count."""
    s = float(survived_to_cycles)
    last = float(p.history.cycles[-1])
    if not (math.isfinite(s) and min(last, p.as_of) <= s <= p.as_of):
        raise InputRangeError(
            "survived_to_cycles",
            survived_to_cycles,
            f"a count from the last sample ({last:g}) to the as-of count ({p.as_of:g})",
        )
    return s


def _exposure_after(
    seg: _Segments, la: FloatArray, lb: FloatArray, count: float
) -> FloatArray:
    """Exposure of the past segments after ``count`` per draw (levels ``la``,
    ``lb`` at the segments' ends, linear between)."""
    end = seg.start + seg.length
    after = end > count
    if not after.any():
        return np.zeros(la.shape[1] if la.ndim == 2 else 1)
    st, ln = seg.start[after], seg.length[after]
    a, b = la[after], lb[after]
    frac = np.clip((count - st) / np.where(ln > 0, ln, 1.0), 0.0, 1.0)
    start = a + (b - a) * frac[:, None]
    out: FloatArray = np.sum(_exposure((ln * (1.0 - frac))[:, None], start, b), axis=0)
    return out
