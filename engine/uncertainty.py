"""Monte Carlo uncertainty of a valve's clearance and remaining life (model.md sec 7).

:func:`remaining_life_distribution` draws the erosion-rate factor, the threshold
and each oil sample's level error (:class:`Uncertainty`) and returns p05/p50/p95 of
clearance, remaining cycles and health (:class:`LifeDistribution`) with the
deterministic answer of :func:`engine.forecast.remaining_life`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from engine.exceptions import InputRangeError
from engine.forecast import (
    HOLD,
    Forecast,
    RemainingLife,
    _crossing,
    _deterministic,
    _prepare,
)
from engine.history import OilHistory, _Segments
from engine.life import FloatArray, _exposure
from engine.parameters import ValveType
from engine.threshold import health_index
from engine.units import MICROMETRE

__all__ = [
    "DEFAULT_DRAWS",
    "DEFAULT_SEED",
    "LifeDistribution",
    "Uncertainty",
    "remaining_life_distribution",
]

DEFAULT_DRAWS = 4096
"""Default number of Monte Carlo draws."""
DEFAULT_SEED = 20_261_213
"""Fixed seed of the Monte Carlo draws (answers are reproducible)."""
TAIL_SAMPLES = 8
"""Samples before the as-of count whose level noise is drawn exactly (see
:func:`remaining_life_distribution`)."""


# ------------------------------------------------------------------ Monte Carlo
@dataclass(frozen=True, slots=True)
class Uncertainty:
    """Settings of the Monte Carlo uncertainty (model.md sec 7).

    Attributes
    ----------
    draws : int
        Number of draws (default 4096).
    seed : int
        Seed of the generator (fixed: answers are reproducible).
    erosion_sigma_ln : float
        Log-standard deviation of the erosion-rate factor, lognormal with median 1
        (default 0.35). [1]
    threshold_sigma : float
        Standard deviation of the threshold, normal (default 1 µm). [m]
    level_halfwidth : float
        Half-width of each sample's level error, uniform (default 0.5, the lab's
        class resolution). [1]
    """

    draws: int = DEFAULT_DRAWS
    seed: int = DEFAULT_SEED
    erosion_sigma_ln: float = 0.35
    threshold_sigma: float = 1.0 * MICROMETRE
    level_halfwidth: float = 0.5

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
        for name in ("erosion_sigma_ln", "threshold_sigma", "level_halfwidth"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InputRangeError(name, value, "a finite number >= 0")
        if self.level_halfwidth > 2.0:
            raise InputRangeError(
                "level_halfwidth", self.level_halfwidth, "<= 2 levels"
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
        Share of draws already past their threshold. [1]
    uncertainty : Uncertainty
        The settings used.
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


_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(4)


def _standard_draws(
    seed: int, n_draws: int, width: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The standard draws, cached when small (at most 35 MB held)."""
    if width <= 32 and n_draws <= 8192:
        return _cached_draws(seed, n_draws, width)
    return _make_draws(seed, n_draws, width)


@functools.lru_cache(maxsize=16)
def _cached_draws(
    seed: int, n_draws: int, width: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    return _make_draws(seed, n_draws, width)


def _make_draws(
    seed: int, n_draws: int, width: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The Monte Carlo's standard draws for a seed (the same on every call, so
    they are cached): normals for the erosion factor and the threshold, uniform
    level errors on [-1, 1) for ``width`` samples (rows, the last sample first in
    the stream, then reversed into sample order; a final zero row), and normals for
    the early block."""
    rng = np.random.default_rng(seed)
    z_factor = rng.standard_normal(n_draws)
    z_threshold = rng.standard_normal(n_draws)
    block = rng.uniform(-1.0, 1.0, size=(width, n_draws))
    unit_noise = np.zeros((width + 1, n_draws))
    unit_noise[:-1] = block[::-1]
    z_early = rng.standard_normal(n_draws)
    for arr in (z_factor, z_threshold, unit_noise, z_early):
        arr.setflags(write=False)
    return z_factor, z_threshold, unit_noise, z_early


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
    h: OilHistory, end_sample: int, halfwidth: float
) -> tuple[float, float]:
    """Mean and variance of the exposure up to sample ``end_sample`` under
    independent uniform level errors, by Gauss-Legendre quadrature."""
    c, lv = h.cycles, h.levels
    z = _GL_NODES * halfwidth
    w = _GL_WEIGHTS / 2.0
    pre_n = c[0] - h.install_cycles
    n = np.concatenate(([pre_n], np.diff(c[: end_sample + 1])))
    ls = np.concatenate(([lv[0]], lv[:end_sample]))
    le = lv[: end_sample + 1]
    a = ls[:, None, None] + z[None, :, None]
    b = le[:, None, None] + z[None, None, :]
    f = _exposure(n[:, None, None], a, b)
    # the pre-install segment depends on the first sample's error only (its end)
    f[0] = n[0] * np.exp2(le[0] + z[None, :] - 6.0)
    w2 = w[:, None] * w[None, :]
    mean = (f * w2).sum(axis=(1, 2))
    second = (f * f * w2).sum(axis=(1, 2))
    by_end = (f * w[None, :, None]).sum(axis=1)  # a function of the end's error
    by_start = (f * w[None, None, :]).sum(axis=2)  # a function of the start's error
    cov = (by_end[:-1] * by_start[1:] * w).sum(axis=1) - mean[:-1] * mean[1:]
    variance = float(np.sum(second - mean * mean) + 2.0 * np.sum(cov))
    return float(np.sum(mean)), max(variance, 0.0)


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
    level_steps: npt.ArrayLike | None = None,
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
        Failure clearance. [m]
    depth_per_cycle : float or None, optional
        :math:`k` at level 6. [m per flight cycle]
    sample_ids : sequence of str, optional
        Sample identifiers for error messages.
    uncertainty : Uncertainty, optional
        Draws, seed and spreads (default :class:`Uncertainty()`: 4096 draws,
        erosion factor lognormal sigma_ln 0.35, threshold sigma 1 µm, levels
        +-0.5 uniform).
    level_steps : array_like, optional
        Counts where the level steps (flush, fluid change); see
        :func:`engine.history.validate_history`. [flight cycles]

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
    Each draw takes an erosion-rate factor :math:`f` (multiplying the rate in the
    past and the future), a threshold, and an error for each sample's level. The
    level errors of the ``TAIL_SAMPLES`` (8) samples before the as-of count and of
    every later one are drawn exactly; the exposure of the earlier intervals,
    a sum of many independent bounded terms, is drawn from a normal distribution
    with its exact mean and variance under the uniform errors (Gauss-Legendre
    quadrature, neighbour covariances included). With 9 samples or fewer every
    error is drawn exactly. This keeps a 1000-sample history at a few
    milliseconds; the one neglected covariance (between the last early interval and
    the first drawn one) is below the Monte Carlo noise.
    """
    u = Uncertainty() if uncertainty is None else uncertainty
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
    m = h.cycles.size
    n_draws = u.draws
    i_as_of = int(np.searchsorted(h.cycles, p.as_of, side="right")) - 1
    first = max(0, i_as_of - TAIL_SAMPLES)
    if h.level_steps.size and h.level_steps[0] <= h.cycles[first]:
        first = 0  # the early moments assume no level step: draw every error
    z_factor, z_threshold, unit_noise, z_early = _standard_draws(
        u.seed, n_draws, m - first
    )
    factor = np.exp(u.erosion_sigma_ln * z_factor)
    th = p.threshold + u.threshold_sigma * z_threshold
    early = np.zeros(n_draws)
    noise = unit_noise * u.level_halfwidth
    sub = past
    if first >= 1:
        # intervals up to sample ``first``: a normal with their exact moments
        mean, var = _early_moments(h, first, u.level_halfwidth)
        early = np.maximum(mean + math.sqrt(var) * z_early, 0.0)
        exact = past.start + past.length > h.cycles[first]
        sub = _Segments(
            *(
                getattr(past, f)[exact]
                for f in ("start", "length", "base_a", "base_b", "ia", "ib", "fs", "fe")
            )
        )
    la, lb = sub.levels(noise, first)
    expo = early + np.sum(_exposure(sub.length[:, None], la, lb), axis=0)
    x = wm.clearance_after(x0, factor * expo)
    needed = wm.exposure_between(x, th) / factor
    left = _crossing(p.future, needed, noise, first)
    health = health_index(x, x0, th)
    cq, rq, hq = _quantiles(np.stack((x, left, health)), (0.05, 0.5, 0.95))
    return LifeDistribution(
        deterministic=det,
        clearance_p05=float(cq[0]),
        clearance_p50=float(cq[1]),
        clearance_p95=float(cq[2]),
        remaining_p05=float(rq[0]),
        remaining_p50=float(rq[1]),
        remaining_p95=float(rq[2]),
        health_p05=float(hq[0]),
        health_p50=float(hq[1]),
        health_p95=float(hq[2]),
        probability_failed=float(np.mean(x >= th)),
        uncertainty=u,
    )
