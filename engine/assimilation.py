"""Posterior of a valve's wear given its oil history and its measurements.

Each Monte Carlo draw carries the valve's latent quantities: its initial clearance
(normal within its tolerance), its erosion-rate factor (lognormal: the type's
population, :mod:`engine.population`, or the model's default), each oil sample's
level error (uniform, the lab's class resolution), its unit (one of the perturbed
units of the type's :class:`engine.measurements.MeasurementTable`, which carries
the unit's observables and its own eq 24 threshold) and a residual threshold
error. Every measurement of the valve (:class:`Measurement`) weighs the draws by
its likelihood; when the weights collapse (Kish effective sample size below a
target) the draws are moved by adaptive importance sampling (a Gaussian proposal
fitted to the weighted draws, with a defensive share of prior draws), so that a
precise teardown clearance keeps the answer smooth. :func:`assimilate` returns the
posterior quantiles of the clearance, the remaining life and the erosion factor
(:class:`Posterior`), with a leave-one-out posterior-predictive check of each
measurement (:class:`MeasurementCheck`).

See ``docs/model.md``, "Measurements and assimilation".
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from scipy.special import log_ndtr, ndtr, ndtri
from scipy.stats import qmc

from engine.exceptions import InputRangeError
from engine.forecast import HOLD, Forecast
from engine.history import validate_history
from engine.life import MAX_LEVEL, failure_threshold_clearance, valve_depth_per_cycle
from engine.measurements import (
    DEFAULT_SIGMA,
    KINDS,
    MeasurementTable,
    ObservableTable,
)
from engine.parameters import ValveType
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MICROMETRE

__all__ = [
    "DEFAULT_DRAWS",
    "FAILURE_KIND",
    "INCONSISTENT_BELOW",
    "LOG_FACTOR_GRID",
    "OUTLIER_SHARE",
    "REFERENCE_PRIOR_SIGMA_LN",
    "REMAINING_LEVELS",
    "FactorEvidence",
    "Measurement",
    "MeasurementCheck",
    "Posterior",
    "Prior",
    "assimilate",
]

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]

DEFAULT_DRAWS = 2048
"""Default number of Monte Carlo draws of :func:`assimilate`."""
FAILURE_KIND = "threshold_exceeded"
"""Kind of a bench verdict at a flight-cycle count.

Value 1: threshold exceeded (a confirmed failure); 0: passed."""
INCONSISTENT_BELOW = 1e-3
"""Leave-one-out two-sided tail probability under which a measurement is flagged."""
LOG_FACTOR_GRID = np.linspace(-3.0, 3.0, 121)
"""Nodes of :class:`FactorEvidence`'s log-likelihood of the log erosion factor. [1]"""
REFERENCE_PRIOR_SIGMA_LN = 1.0
"""Log-sigma of the wide factor prior for the fleet fit's evidence. [1]

The draws then cover the likelihood's tails."""
REMAINING_LEVELS = np.linspace(0.0, 1.0, 101)
"""Probability levels of :attr:`Posterior.remaining_quantiles`. [1]

The levels of :data:`engine.fleet.QUANTILE_LEVELS`."""
_REMAINING_LEVELS = tuple(REMAINING_LEVELS.tolist())
_KDE_BANDWIDTH = 0.08
_TAIL = 8
_LN2 = math.log(2.0)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(3)  # exact to 1e-8 here
# the 3 x 3 tensor nodes of two errors (rows 1, za, zb; scaled by the half
# width) and their weights (of the uniform densities)
_GL_NODES = np.stack((np.ones(9), np.repeat(_GL_X, 3), np.tile(_GL_X, 3)))
_GL_WEIGHTS = np.repeat(_GL_W / 2.0, 3) * np.tile(_GL_W / 2.0, 3)
OUTLIER_SHARE = 0.001
"""Prior share :math:`\\epsilon` of a reading that the model does not explain.

A wrong unit, a mislabelled part, another failure mode: its likelihood is flat
over the reading's physical range (a clearance: 0 to twice the initial one). [1]
"""
_FAILURE_SIGMA = 0.25  # µm, the bench verdict's softness
_SURVIVAL_SIGMA = 0.05  # µm, the survival condition's (a fact, kept smooth)
_DEFENSIVE = 0.05
_INFLATE = 1.25
_MAX_ADAPT = 3  # per stage: on the pilot, then on all the draws
_PILOT_MIN_ESS = 3.0  # a pilot weighed below this cannot fit a proposal
_TEMPER_BELOW = 0.05  # ESS share under which a proposal is fitted to a tempered target
_TEMPER_ESS = 0.2  # ESS share of the tempered weights the fit is made on
_MAX_TEMPERED = 12  # adaptations per stage while the fits are tempered


@dataclass(frozen=True, slots=True)
class Measurement:
    """One measurement of a valve.

    Attributes
    ----------
    kind : str
        One of :data:`engine.measurements.KINDS`, or :data:`FAILURE_KIND`.
    value : float
        The reading, in the unit of the kind's name (:data:`FAILURE_KIND`: 1 or 0).
    flight_cycles : float
        The valve's flight-cycle count when measured. [flight cycles]
    sigma : float or None
        Standard deviation of the reading, same unit; default
        :data:`engine.measurements.DEFAULT_SIGMA` of the kind.
    current_ma : float or None
        Condition: held current (``brake_pressure_mpa``). [mA]
    supply_pressure_mpa : float or None
        Condition: supply pressure (``quiescent_flow_lpm``). [MPa]
    measurement_id : str or None
        Identifier, echoed in the checks.
    """

    kind: str
    value: float
    flight_cycles: float
    sigma: float | None = None
    current_ma: float | None = None
    supply_pressure_mpa: float | None = None
    measurement_id: str | None = None


@dataclass(frozen=True, slots=True)
class Prior:
    """Prior of a valve's latent quantities and the Monte Carlo settings.

    Attributes
    ----------
    erosion_factor_median : float
        Median of the lognormal erosion-rate factor (default 1, the model's). [1]
    erosion_sigma_ln : float
        Its log-standard deviation (default 0.35). [1]
    initial_clearance_sigma : float
        Standard deviation of the initial clearance about the stated one
        (default 1 µm). [m]
    threshold_sigma : float
        Standard deviation of the threshold about the unit's (with a table) or
        the type's eq 24 value (default 0.5 µm). [m]
    level_halfwidth : float
        Half-width of each sample's uniform level error (default 0.5). [1]
    draws : int
        Number of draws (default 2048).
    seed : int
        Seed (fixed: answers are reproducible).
    ess_target : int
        Kish effective sample size below which the draws are moved (default
        640; at most ``draws``).
    source : str
        Where the factor prior comes from (``"default"`` or ``"fleet"``).
    """

    erosion_factor_median: float = 1.0
    erosion_sigma_ln: float = 0.35
    initial_clearance_sigma: float = 1.0 * MICROMETRE
    threshold_sigma: float = 0.5 * MICROMETRE
    level_halfwidth: float = 0.5
    draws: int = DEFAULT_DRAWS
    seed: int = 20_261_216
    ess_target: int = 640
    source: str = "default"

    def __post_init__(self) -> None:
        d = self.draws
        if isinstance(d, bool) or not isinstance(d, int) or not 64 <= d <= 2_000_000:
            raise InputRangeError("draws", d, "an integer 64 to 2e6")
        if not (
            math.isfinite(self.erosion_factor_median) and self.erosion_factor_median > 0
        ):
            raise InputRangeError(
                "erosion_factor_median", self.erosion_factor_median, "> 0"
            )
        for name in (
            "erosion_sigma_ln",
            "initial_clearance_sigma",
            "threshold_sigma",
            "level_halfwidth",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputRangeError(name, v, "a finite number >= 0")
        if self.level_halfwidth > 2.0:
            raise InputRangeError("level_halfwidth", self.level_halfwidth, "<= 2")


@dataclass(frozen=True, slots=True)
class MeasurementCheck:
    """How one measurement fits the rest of the valve's evidence.

    Attributes
    ----------
    measurement_id : str or None
        Its identifier.
    kind : str
        Its kind.
    value : float
        Its value (kind's unit).
    predicted_mean : float
        Leave-one-out posterior-predictive mean (kind's unit; for a bench verdict
        the probability of exceeding the threshold; NaN when not used).
    tail_probability : float
        Two-sided leave-one-out posterior-predictive tail probability (NaN for a
        measurement not used). [1]
    inconsistent : bool
        ``tail_probability < INCONSISTENT_BELOW``: kept and shown, left out of
        the fleet fit.
    in_range : bool
        False when the value is outside the model's range (then not used).
    used : bool
        Whether it weighs the posterior.
    """

    measurement_id: str | None
    kind: str
    value: float
    predicted_mean: float
    tail_probability: float
    inconsistent: bool
    in_range: bool
    used: bool


@dataclass(frozen=True, slots=True)
class FactorEvidence:
    """What a valve's measurements say about its log erosion factor.

    The likelihood of :math:`\\ln f` (the prior divided out) on the fixed grid
    :data:`LOG_FACTOR_GRID`, the input of
    :func:`engine.population.fit_population`. It is not Gaussian in general: a
    teardown early in life bounds the erosion from below far better than from
    above (the initial clearance's tolerance), so it is kept whole.

    Attributes
    ----------
    log_likelihood : tuple of float
        Log-likelihood at each node of :data:`LOG_FACTOR_GRID`, its maximum 0. [1]
    mean : float
        Mean of :math:`\\ln f` under the normalised likelihood. [1]
    sd : float
        Its standard deviation. [1]
    measurements : int
        Measurements behind it (inconsistent ones left out). [1]
    """

    log_likelihood: tuple[float, ...]
    mean: float
    sd: float
    measurements: int

    @classmethod
    def gaussian(cls, mean: float, sd: float, measurements: int = 1) -> FactorEvidence:
        """Make the evidence of a Gaussian likelihood of the log factor.

        Parameters
        ----------
        mean : float
            Its mean. [1]
        sd : float
            Its standard deviation, > 0. [1]
        measurements : int, optional
            Measurements behind it (default 1).

        Returns
        -------
        FactorEvidence
            The likelihood tabulated on :data:`LOG_FACTOR_GRID`.
        """
        if not (math.isfinite(mean) and math.isfinite(sd) and sd > 0):
            raise InputRangeError("sd", sd, "a finite mean and sd > 0")
        z = (LOG_FACTOR_GRID - mean) / sd
        return cls(tuple((-0.5 * z * z).tolist()), float(mean), float(sd), measurements)


@dataclass(frozen=True, slots=True, eq=False)
class Posterior:
    """Result of :func:`assimilate`.

    Attributes
    ----------
    as_of_flight_cycles : float
        Count of the answer. [flight cycles]
    clearance_p05, clearance_p50, clearance_p95 : float
        Posterior quantiles of the present clearance. [m]
    remaining_p05, remaining_p50, remaining_p95 : float
        Posterior quantiles of the remaining flight cycles. [flight cycles]
    erosion_factor_p05, erosion_factor_p50, erosion_factor_p95 : float
        Posterior quantiles of the valve's erosion-rate factor. [1]
    threshold_p05, threshold_p50, threshold_p95 : float
        Posterior quantiles of the valve's threshold. [m]
    initial_clearance_p50 : float
        Posterior median of the initial clearance. [m]
    probability_failed : float
        Posterior probability that the threshold is already reached. [1]
    ess : float
        Kish effective sample size of the final weights. [1]
    draws : int
        Number of draws.
    adaptations : int
        Adaptive importance-sampling steps taken (0: prior draws). [1]
    measurements_used : int
        Measurements that weigh the posterior. [1]
    checks : tuple of MeasurementCheck
        One per measurement, in input order.
    inconsistent_with_history : bool
        Whether any measurement is flagged inconsistent.
    evidence : FactorEvidence or None
        The factor likelihood for the fleet fit (None unless asked, or without
        consistent measurements).
    prior : Prior
        The prior used.
    remaining_quantiles : tuple of float
        Posterior quantiles of the remaining flight cycles at
        :data:`REMAINING_LEVELS` (the fleet's due list reads the probability of
        failure within a horizon off them). [flight cycles]
    probability_failed_unconditioned : float
        :attr:`probability_failed` without the survival condition. [1]
    survived_to_cycles : float or None
        The count the posterior is conditioned on having survived to (None:
        not conditioned). [flight cycles]
    anchor_flight_cycles : float
        The latest count with evidence (a measurement or the survival
        condition). [flight cycles]
    anchor_clearance_p50 : float
        Posterior median of the clearance there. [m]
    out_of_model_range : bool
        Whether the posterior clearance (p05-p95) leaves the model's range: the
        measurement tables' clearance grid, or 0 to twice the initial clearance
        without tables (the answer is then an extrapolation).
    """

    as_of_flight_cycles: float
    clearance_p05: float
    clearance_p50: float
    clearance_p95: float
    remaining_p05: float
    remaining_p50: float
    remaining_p95: float
    erosion_factor_p05: float
    erosion_factor_p50: float
    erosion_factor_p95: float
    threshold_p05: float
    threshold_p50: float
    threshold_p95: float
    initial_clearance_p50: float
    probability_failed: float
    ess: float
    draws: int
    adaptations: int
    measurements_used: int
    checks: tuple[MeasurementCheck, ...]
    inconsistent_with_history: bool
    evidence: FactorEvidence | None
    prior: Prior
    remaining_quantiles: tuple[float, ...] = ()
    probability_failed_unconditioned: float = math.nan
    survived_to_cycles: float | None = None
    out_of_model_range: bool = False
    anchor_flight_cycles: float = math.nan
    anchor_clearance_p50: float = math.nan

    def point_failure_count(
        self,
        threshold: float,
        depth_per_cycle: float,
        level: float,
        last_sample: float,
        forecast: Forecast = HOLD,
    ) -> float:
        """Deterministic failure count from the latest evidence.

        :meth:`point_remaining` from the anchor (the latest measurement or
        survival count, :attr:`anchor_flight_cycles`) and its median clearance,
        plus the anchor's count: an answer at a later count with no new record
        keeps this failure count (the forecast alone moves the clearance
        there).

        Parameters
        ----------
        threshold : float
            Point failure clearance (eq 24). [m]
        depth_per_cycle : float
            Erosion depth per flight cycle at level 6, before the valve's
            factor. [m per flight cycle]
        level : float
            The last sample's level, where the forecast starts. [1]
        last_sample : float
            Count of the last oil sample. [flight cycles]
        forecast : Forecast, optional
            As :meth:`point_remaining`.

        Returns
        -------
        float
            The flight-cycle count where the median clearance reaches the
            threshold. [flight cycles]
        """
        anchor = self.anchor_flight_cycles
        at = dataclasses.replace(self, clearance_p50=self.anchor_clearance_p50)
        left = at.point_remaining(
            threshold, depth_per_cycle, level, forecast, anchor - last_sample
        )
        return anchor + left

    def point_remaining(
        self,
        threshold: float,
        depth_per_cycle: float,
        level: float,
        forecast: Forecast = HOLD,
        since_last_sample: float = 0.0,
    ) -> float:
        """Deterministic remaining flight cycles at the posterior medians.

        The deterministic answer corrected by the measurements: the present
        clearance at its posterior median erodes at ``depth_per_cycle`` times the
        posterior median erosion factor along the forecast's nominal levels (eq
        19: the rate doubles per level) until it reaches the point ``threshold``.

        Parameters
        ----------
        threshold : float
            Point failure clearance (eq 24). [m]
        depth_per_cycle : float
            Erosion depth per flight cycle at level 6, before the valve's
            factor. [m per flight cycle]
        level : float
            The last sample's level, where the forecast starts. [1]
        forecast : Forecast, optional
            ``hold`` (default: ``level`` from now on) or ``schedule`` (one level
            worse every period from the last sample, as :func:`assimilate`).
        since_last_sample : float, optional
            Flight cycles from the last sample to the answer's count (where the
            schedule stands now). [flight cycles]

        Returns
        -------
        float
            The flight cycles left, negative when the median clearance is past the
            threshold (then how long ago it was crossed at the present rate):
            :math:`(x_{fail} - x_{50}) / (k f_{50} 2^{L - 6})` under ``hold``.
            [flight cycles]
        """
        rate = depth_per_cycle * self.erosion_factor_p50
        if not (math.isfinite(rate) and rate > 0.0):
            raise InputRangeError("depth_per_cycle", depth_per_cycle, "> 0 [m]")
        needed = (threshold - self.clearance_p50) / rate  # level-6 cycles
        future = _Future.of(forecast, float(level))
        since = max(float(since_last_sample), 0.0)
        if needed < 0.0:
            now = float(future.exposure(np.array(since + 1.0)))
            now -= float(future.exposure(np.array(since)))
            return needed / now  # at the present level's rate
        s_now = float(future.exposure(np.array(since)))
        return float(future.cycles(np.array(s_now + needed))) - since


# ---------------------------------------------------------------- exposure paths
def _phi(y: FloatArray) -> FloatArray:
    """:math:`(e^y - 1)/y`, 1 at 0 (``y`` is overwritten)."""
    np.copyto(y, 1e-300, where=y == 0.0)  # expm1(1e-300)/1e-300 is exactly 1
    out = np.expm1(y)
    out /= y
    return out


def _expo(n: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Level-6-equivalent cycles of ``n`` cycles, level linear from a to b."""
    return _expo_rise(n, a, np.subtract(b, a))


def _expo_rise(n: FloatArray, a: FloatArray, rise: FloatArray) -> FloatArray:
    """:func:`_expo` given the level's rise ``b - a`` (``rise`` is overwritten)."""
    y = rise
    y *= _LN2
    out = _phi(y)
    r = np.subtract(a, 6.0)
    np.exp2(r, out=r)
    out *= r
    out *= n
    return out


@dataclass(frozen=True, slots=True, eq=False)
class _Future:
    """The nominal level path after the last sample, as its level-6-equivalent
    exposure :math:`S(\\tau)` over the first :math:`\\tau` cycles after it
    (piecewise linear: the levels are constant between the schedule's steps).

    A draw's exposure is :math:`2^{e} S(\\tau)`, :math:`e` the last sample's
    level error: every later level carries it (``engine.forecast``'s paths).
    """

    knots: FloatArray  # cycles after the last sample where the level steps
    cum: FloatArray  # S at the knots
    rate: float  # 2^(level - 6) after the last knot

    @classmethod
    def of(cls, forecast: Forecast, last_level: float) -> _Future:
        if forecast.scenario == "hold":
            return cls(np.zeros(1), np.zeros(1), 2.0 ** (last_level - 6.0))
        # "schedule": one level worse every period, at most level 12 (as
        # engine.forecast._scenario_segments)
        steps = max(0, math.ceil(MAX_LEVEL - last_level))
        j = np.arange(steps + 1, dtype=np.float64)
        base = np.minimum(last_level + j, max(MAX_LEVEL, last_level))
        knots = j * forecast.period
        rates = np.exp2(base - 6.0)
        cum = np.concatenate(([0.0], np.cumsum(rates[:-1] * forecast.period)))
        return cls(knots, cum, float(rates[-1]))

    def exposure(self, tau: FloatArray) -> FloatArray:
        """:math:`S(\\tau)` for ``tau >= 0`` (any shape)."""
        t = np.asarray(tau, dtype=np.float64)
        last = float(self.knots[-1])
        inside = np.interp(t, self.knots, self.cum) if self.knots.size > 1 else 0.0
        out: FloatArray = np.where(
            t > last, self.cum[-1] + (t - last) * self.rate, inside
        )
        return out

    def cycles(self, s: FloatArray) -> FloatArray:
        """The inverse, :math:`S^{-1}(s)` for ``s >= 0``."""
        top = float(self.cum[-1])
        inside = np.interp(s, self.cum, self.knots) if self.knots.size > 1 else 0.0
        out: FloatArray = np.where(
            s > top, self.knots[-1] + (s - top) / self.rate, inside
        )
        return out


@dataclass(frozen=True, slots=True, eq=False)
class _Pieces:
    n: FloatArray
    ia: npt.NDArray[np.intp]
    ib: npt.NDArray[np.intp]
    fs: FloatArray
    fe: FloatArray
    end: FloatArray


def _pieces(c: FloatArray, install: float, stops: FloatArray) -> _Pieces:
    """The level path cut at every sample and every stop (install to last stop)."""
    last = float(stops[-1])
    b = np.unique(np.concatenate(([install], c[c <= last], stops)))
    s, e = b[:-1], b[1:]
    mid = 0.5 * (s + e)
    m = c.size
    j = np.searchsorted(c, mid, side="right") - 1  # the sample before (-1: none)
    # its samples: the same one (0) before the first, the last one after it
    ia = np.clip(j, 0, m - 1)
    ib = np.clip(j + 1, 0, m - 1)
    same = ia == ib
    ca = c[ia]
    span = c[ib] - ca
    span[same] = 1.0
    fs = (s - ca) / span
    fs[same] = 0.0
    fe = (e - ca) / span
    fe[same] = 0.0
    return _Pieces(e - s, ia, ib, fs, fe, e)


def _cumsum_rows(a: FloatArray) -> FloatArray:
    """Cumulative sum along the first axis, in place.

    Row by row: numpy's ``cumsum(axis=0)`` of a C-ordered array runs a strided
    loop per column, 3-5 times slower at these sizes; the sums are the same bit
    for bit.
    """
    for r in range(1, a.shape[0]):
        a[r] += a[r - 1]
    return a


def _early_moments(
    p: _Pieces, lv: FloatArray, h: float
) -> tuple[FloatArray, FloatArray]:
    """Per-piece mean exposure under the uniform errors (Gauss-Legendre) and the
    gradient wrt each error (pieces x errors, dense in two columns)."""
    same = p.ia == p.ib
    la, lb = lv[p.ia], lv[p.ib]
    s0 = la + (lb - la) * p.fs  # nominal levels at the piece's ends
    e0 = la + (lb - la) * p.fe
    # two independent errors (ends on two samples): 3 x 3 nodes (the exposure
    # is smooth in them: 2^e over +-0.5 to 1e-8); the error at the start is
    # ea (1 - fs) + eb fs, at the end ea (1 - fe) + eb fe
    nodes = _GL_NODES * np.array([[1.0], [h], [h]])  # 1, za, zb
    a = np.stack((s0, 1.0 - p.fs, p.fs), axis=1) @ nodes  # pieces x nodes
    b = np.stack((e0, 1.0 - p.fe, p.fe), axis=1) @ nodes
    mean = np.einsum("pk,k->p", _expo(p.n[:, None], a, b), _GL_WEIGHTS)  # no gemv
    if same.any():
        # one error shifts both ends: the exposure scales by 2^e
        c = h * _LN2
        shift = math.sinh(c) / c if c > 0.0 else 1.0  # E[2^e], e ~ U(-h, h)
        mean[same] = _expo(p.n[same], s0[same], e0[same]) * shift
    d = 1e-5  # central differences, the four shifted exposures in one call
    f4 = _expo(
        np.tile(p.n, 4),
        np.concatenate((s0 + d, s0 - d, s0, s0)),
        np.concatenate((e0, e0, e0 + d, e0 - d)),
    ).reshape(4, -1)
    fa = (f4[0] - f4[1]) / (2 * d)
    fb = (f4[2] - f4[3]) / (2 * d)
    ga = fa * (1.0 - p.fs) + fb * (1.0 - p.fe)
    gb = fa * p.fs + fb * p.fe
    return mean, np.stack((ga, gb))


@functools.lru_cache(maxsize=16)
def _standard(
    seed: int, draws: int, width: int, rows: int
) -> tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
]:
    # every latent on scrambled Sobol points (smaller quantile error than
    # pseudo-random draws): 3 normals, 2 uniforms, the exactly drawn level errors
    # (the last sample first, so that a sample's error does not depend on how
    # many older ones there are) and the normals of the older exposure (with
    # two more rows: see below)
    sob = qmc.Sobol(d=5 + width + rows, scramble=True, seed=seed)
    pts = sob.random_base2(max(1, math.ceil(math.log2(draws))))[:draws].T
    pts = np.clip(pts, 1e-12, 1.0 - 1e-12)
    z = ndtri(pts[:3])
    u_unit, u_mix = pts[3].copy(), pts[4].copy()
    tail = (2.0 * pts[5 : 5 + width] - 1.0)[::-1].copy()
    # the older exposure's normals, then the oldest exactly drawn error's
    # uniform and ones: the older exposure is one product with them (its
    # Cholesky factor, its gradient wrt that error and its mean side by side)
    early = np.vstack((ndtri(pts[5 + width :]), tail[:1], np.ones((1, draws))))
    for arr in (z, u_unit, tail, early, u_mix):
        arr.setflags(write=False)
    return z[0], z[1], z[2], u_unit, u_mix, tail, early


# ------------------------------------------------------------------ the posterior
def _weighted_quantiles(
    values: FloatArray, w: FloatArray, qs: Sequence[float]
) -> FloatArray:
    order = values.argsort()
    wo = w[order]
    cw = wo.cumsum()
    cw -= 0.5 * wo
    cw /= cw[-1] + 0.5 * wo[-1]
    out: FloatArray = np.interp(np.asarray(qs), cw, values[order])
    return out


def _evidence(
    log_f: FloatArray, loglik: FloatArray, log_q: FloatArray, count: int
) -> FactorEvidence | None:
    """Likelihood of the log factor on the grid: the draws' likelihood averaged
    near each node under the prior (Nadaraya-Watson, Gaussian kernel of width
    0.3 times the posterior sd, at most 0.08)."""
    grid = LOG_FACTOR_GRID
    p = np.exp(log_q - log_q.max())
    lik = np.exp(loglik - loglik.max())
    w = p * lik
    w /= w.sum()
    m = float(w @ log_f)
    sd = math.sqrt(max(float(w @ (log_f - m) ** 2), 1e-12))
    h = min(max(0.3 * sd, 0.01), _KDE_BANDWIDTH)
    kern = np.exp(-0.5 * ((grid[:, None] - log_f[None, :]) / h) ** 2)
    den = _gemm(kern, p[:, None])[:, 0]
    num = _gemm(kern, (p * lik)[:, None])[:, 0]
    ok = den > 1e-3 * den.max()
    if ok.sum() < 3:
        return None
    ll = np.full(grid.size, -np.inf)
    ll[ok] = np.log(np.maximum(num[ok] / den[ok], 1e-300))
    ll -= ll[ok].max()
    # beyond the draws' reach: the edge value minus a steep drop
    lo, hi = np.flatnonzero(ok)[[0, -1]]
    drop = 5.0 * np.abs(grid - np.clip(grid, grid[lo], grid[hi])) / h
    ll = np.where(ok, ll, np.where(grid < grid[lo], ll[lo], ll[hi]) - drop)
    ll = np.maximum(ll, -1e3)
    wgt = np.exp(ll)
    wgt /= wgt.sum()
    mean = float(wgt @ grid)
    sd = float(np.sqrt(max(wgt @ (grid - mean) ** 2, 1e-12)))
    return FactorEvidence(tuple(ll.tolist()), mean, sd, count)


_AS_P = 0.3275911
_AS_A = (1.061405429, -1.453152027, 1.421413741, -0.284496736, 0.254829592)


def _fast_ndtr(x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    """Standard normal CDF in single precision, absolute error about 3e-7.

    Abramowitz and Stegun 7.1.26 for erf (error 1.5e-7, halved in the CDF; the
    rest is single precision's): cheaper than scipy's ``ndtr`` for the
    leave-one-out tail probabilities (the caller recomputes tails below 1e-4
    exactly).
    """
    f32 = np.float32
    u = np.abs(x)
    u *= f32(1.0 / math.sqrt(2.0))
    t = u * f32(_AS_P)
    t += f32(1.0)
    np.reciprocal(t, out=t)
    poly = t * f32(_AS_A[0])  # Horner's scheme
    for c in _AS_A[1:]:
        poly += f32(c)
        poly *= t
    np.square(u, out=u)
    np.negative(u, out=u)
    np.exp(u, out=u)
    poly *= u
    poly *= f32(0.5)  # the tail: 0.5 erfc(|x|/sqrt 2)
    # 1 - tail where x >= 0, chosen bit by bit (tail ^ ((tail ^ upper) & mask),
    # mask all ones there; in the buffers of u and t, no longer needed):
    # np.where on a sign mask in random order cost more than all the rest of
    # this function (a mispredicted branch per element)
    mask = np.greater_equal(x, f32(0.0), out=u.view(np.int32))
    np.negative(mask, out=mask)
    bits, alt = poly.view(np.int32), np.subtract(f32(1.0), poly, out=t).view(np.int32)
    np.bitwise_xor(alt, bits, out=alt)
    np.bitwise_and(alt, mask, out=alt)
    np.bitwise_xor(bits, alt, out=bits)
    return poly


_BLAS_SERIAL = 1 << 18  # OpenBLAS threads a gemm from m n k = 4 * 65536


def _gemm(a: npt.NDArray[Any], b: npt.NDArray[Any]) -> FloatArray:
    """``a @ b`` in blocks small enough for a serial BLAS call.

    A multithreaded BLAS call on a machine shared by the service's requests
    costs more than it gains (its threads wait for cores, then spin): the
    product is cut along the shared or the column dimension so that each call
    stays below OpenBLAS's threading threshold (:math:`mnk < 2^{18}`).
    """
    m, k = a.shape
    n = b.shape[1]
    if m * n * k < _BLAS_SERIAL:
        out: FloatArray = a @ b
        return out
    if n >= k:  # cut the columns
        step = max(1, _BLAS_SERIAL // max(m * k, 1) - 1)
        out = np.empty((m, n))
        for j in range(0, n, step):
            np.matmul(a, b[:, j : j + step], out=out[:, j : j + step])
        return out
    step = max(1, _BLAS_SERIAL // max(m * n, 1) - 1)  # cut the shared one
    out = a[:, :step] @ b[:step]
    for j in range(step, k, step):
        out += a[:, j : j + step] @ b[j : j + step]
    return out


def _matmul(a: npt.NDArray[np.floating], b: npt.NDArray[np.floating]) -> FloatArray:
    """Small matrix products by numpy's own loops: multithreaded BLAS costs more
    than it gains at these sizes on a shared machine."""
    out: FloatArray = np.einsum("ij,jk->ik", a, b)
    return out


def _logaddexp(a: FloatArray, b: FloatArray) -> FloatArray:
    """:math:`\\log(e^a + e^b)`, as ``np.logaddexp`` (to 1e-15) without its
    branch per element (which mispredicts on draws in random order)."""
    out = np.abs(a - b)
    np.negative(out, out=out)
    np.exp(out, out=out)
    np.log1p(out, out=out)
    out += np.maximum(a, b)
    return out


def _log_mean_exp(a: FloatArray) -> float:
    r""":math:`\ln` of the mean of :math:`e^a` (the importance-sampling evidence
    estimate from log weights)."""
    top = float(a.max())
    return top + math.log(float(np.mean(np.exp(a - top))))


def _ess(w: FloatArray) -> float:
    return float(w.sum() ** 2 / (w * w).sum())


def _conditional_fit(
    zs: FloatArray, covar: FloatArray, wn: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Weighted Gaussian of the latents ``zs`` (d x m) given covariates ``covar``
    (r x m, fixed per draw): its mean at the covariates' mean, its conditional
    covariance (d x d, floored), the regression gain (d x r) and the covariates'
    mean (r)."""
    d = zs.shape[0]
    joint = np.vstack((zs, covar))
    mean = joint @ wn
    dev = joint - mean[:, None]
    cov = _matmul(dev * wn, dev.T)
    s_zz, s_zc, s_cc = cov[:d, :d], cov[:d, d:], cov[d:, d:]
    if s_cc.size:
        ridge = 1e-9 * (np.trace(s_cc) / s_cc.shape[0] + 1e-300) * np.eye(s_cc.shape[0])
        gain = np.linalg.solve(s_cc + ridge, s_zc.T).T
        s_zz = s_zz - gain @ s_zc.T
    else:
        gain = np.zeros((d, 0))
    return mean[:d], s_zz + 1e-6 * np.eye(d), gain, mean[d:]


def _tempered(loglik: FloatArray, log_q: FloatArray, target: float) -> float:
    """The largest power :math:`\\beta \\le 1` of the likelihood whose weights
    keep an ESS of ``target`` (bisection; 1 if the full weights do)."""

    def ess_at(beta: float) -> float:
        lw = log_q + beta * loglik
        return _ess(np.exp(lw - lw.max()))

    if ess_at(1.0) >= target:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if ess_at(mid) >= target:
            lo = mid
        else:
            hi = mid
    return lo


def _outside(
    low: float, high: float, table: MeasurementTable | None, x0: float
) -> bool:
    """Whether clearances ``low``-``high`` leave the model's range (the table's
    grid; without one, 0 to twice the initial clearance ``x0``). [m]"""
    lo, hi = (
        (0.0, 2.0 * x0)
        if table is None
        else (
            float(table.clearances[0]),
            float(table.clearances[-1]),
        )
    )
    return bool(low < lo or high > hi)


def _check_measurements(
    measurements: Sequence[Measurement],
    table: MeasurementTable | None,
    install: float,
    as_of: float,
    given: int,
) -> list[_Checked]:
    out: list[_Checked] = []
    found: dict[tuple[str, float | None, float | None], ObservableTable | None] = {}
    bounds = _table_pieces(table).bounds if table is not None else {}
    for k, m in enumerate(measurements):
        name = m.measurement_id or f"#{k}"
        field = "flight_cycles" if k < given else "survived_to_cycles"
        if not isinstance(m, Measurement):
            raise InputRangeError("measurements", m, "Measurement objects")
        if m.kind not in (*KINDS, FAILURE_KIND):
            raise InputRangeError(
                "kind", m.kind, f"one of {', '.join(KINDS)}", f"measurement {name}"
            )
        if not (math.isfinite(m.flight_cycles) and install <= m.flight_cycles <= as_of):
            raise InputRangeError(
                field,
                m.flight_cycles,
                f"a count from install ({install:g}) to the as-of count ({as_of:g})",
                f"measurement {name}" if k < given else "",
            )
        sigma = (
            DEFAULT_SIGMA.get(m.kind, _FAILURE_SIGMA) if m.sigma is None else m.sigma
        )
        if not (math.isfinite(sigma) and sigma > 0.0):
            raise InputRangeError("sigma", m.sigma, "> 0", f"measurement {name}")
        if m.kind == FAILURE_KIND:
            if m.value not in (0.0, 1.0):
                raise InputRangeError("value", m.value, "1 or 0", f"measurement {name}")
            out.append((m, float(sigma), None, None, True))
            continue
        if m.kind != "clearance_um" and table is None:
            raise InputRangeError(
                "kind",
                m.kind,
                "clearance_um (this type has no measurement tables)",
                f"measurement {name}",
            )
        obs = None
        in_range = math.isfinite(m.value)
        if table is not None:
            key = (m.kind, m.current_ma, m.supply_pressure_mpa)
            if key not in found:  # (readings of one kind at one condition)
                found[key] = table.observable(
                    m.kind,
                    current_ma=m.current_ma,
                    supply_pressure_mpa=m.supply_pressure_mpa,
                )
            obs = found[key]
            if obs is None:
                in_range = table.in_range(m.kind, m.value)
            else:
                lo, hi = bounds[id(obs)]
                in_range = in_range and lo <= m.value <= hi
        elif m.kind == "clearance_um":
            in_range = math.isfinite(m.value) and 0.0 < m.value < 1000.0
        out.append((m, float(sigma), obs, None, in_range))
    return out


_Checked = tuple["Measurement", float, ObservableTable | None, None, bool]


@dataclass(frozen=True, slots=True, eq=False)
class _TablePieces:
    """What :class:`_Model` needs of a table, computed once per table."""

    th_mean: float
    th_low: float
    th_high: float
    th_load: FloatArray
    th_res_var: float
    n_parameters: int
    # per observable, at its position (by id) in the stacked arrays: ensemble
    # mean (observables x grid), loadings (observables x grid x parameters,
    # times the prior sd of the deviations), regression residual variance and
    # the squared residual floor (observables x grid)
    position: dict[int, int]
    mean: FloatArray
    load: FloatArray
    res_var: FloatArray
    floor_sq: FloatArray
    bounds: dict[int, tuple[float, float]]


@functools.lru_cache(maxsize=16)
def _table_pieces(table: MeasurementTable) -> _TablePieces:
    """The linear unit model of a table (docstring of :class:`_Model`); cached
    per table object (tables are immutable)."""
    r = np.asarray(table.unit_deviations)
    r = r - r.mean(axis=0)
    n_u, n_p = r.shape
    pinv = np.linalg.pinv(r)  # parameters x units
    dof = max(n_u - n_p - 1, 1)
    prior_sd = table.unit_sd
    th_u = np.asarray(table.unit_thresholds)
    th_mean = float(th_u.mean())
    dth = th_u - th_mean
    beta = pinv @ dth
    res = dth - r @ beta
    means, loads, rvs, floors = [], [], [], []
    bounds = {}
    for obs in table.observables:
        units = np.asarray(obs.units)  # unit x grid
        mean = units.mean(axis=0)
        dev = units - mean
        load = pinv @ dev  # parameters x grid
        means.append(mean)
        loads.append((load * prior_sd[:, None]).T)
        rvs.append(((dev - r @ load) ** 2).sum(axis=0) / dof)
        floor = np.asarray(obs.residual)
        floors.append(floor * floor)
        pad = 3.0 * float(np.nanmax(obs.model_error))
        bounds[id(obs)] = (obs.low - pad, obs.high + pad)
    return _TablePieces(
        th_mean=th_mean,
        th_low=float(th_u.min()),
        th_high=float(th_u.max()),
        th_load=beta * prior_sd,
        th_res_var=float(res @ res) / dof,
        n_parameters=n_p,
        position={id(obs): j for j, obs in enumerate(table.observables)},
        mean=np.stack(means),
        load=np.stack(loads),
        res_var=np.stack(rvs),
        floor_sq=np.stack(floors),
        bounds=bounds,
    )


class _Model:
    """The measurements' likelihood given each draw's clearance path.

    The unit's deviations from the type's ensemble mean, of every tabulated
    reading and of its threshold, are linear in its relative parameter
    deviations :math:`\\delta` (least squares on the table's units at each grid
    clearance), :math:`\\delta` Gaussian with the tolerance's variance
    (:math:`t^2/3`, uniform :math:`\\pm t`); the regression's residual adds to
    each reading's variance. So the unit is marginalised exactly (Woodbury, in
    the parameter space) and the threshold is drawn from its conditional given
    the readings.
    """

    def __init__(
        self,
        checked: list[_Checked],
        stops: FloatArray,
        table: MeasurementTable | None,
        threshold_sigma: float,
        typical: FloatArray | None = None,
        outlier_range_um: float = 100.0,
    ) -> None:
        ms = [c[0] for c in checked]
        self.outlier_range_um = float(outlier_range_um)
        self.robust = True  # False: the readings' Gaussian parts alone
        # whether the tabulated readings' mixtures are evaluated (off once the
        # prior's weights show none of them near its outlier part)
        self.tab_robust = True
        self.stop = np.searchsorted(
            stops, np.array([float(m.flight_cycles) for m in ms], dtype=np.float64)
        ).astype(np.intp)
        self.values = np.array([float(m.value) for m in ms])
        self.sigma = np.array([c[1] for c in checked])
        self.used = np.array([c[4] for c in checked], dtype=bool)
        self.failure = np.array([m.kind == FAILURE_KIND for m in ms], dtype=bool)
        self.count = len(ms)
        self.grid = None if table is None else table.clearances
        g = [j for j in range(len(ms)) if self.used[j] and not self.failure[j]]
        self.gauss = np.array(g, dtype=np.intp)
        self.fail = np.flatnonzero(self.failure & self.used)
        self.has_table = table is not None
        self.th_mean = 0.0
        self.th_load = np.zeros(0)
        self.th_var = threshold_sigma**2
        self.th_range = (-math.inf, math.inf)
        self.rank = 0
        self.loo_rows = np.concatenate((self.gauss, self.fail))
        # the prior's threshold draws and whitened unit deviations (parameters x
        # draws), set by :meth:`set_prior_units`; the kept directions of
        # :meth:`_project` (parameters x rank; None: all)
        self.prior_th: FloatArray | None = None
        self.prior_w: FloatArray | None = None
        self.proj: FloatArray | None = None
        if table is None:
            return
        tp = _table_pieces(table)
        # the thresholds of units within the type's tolerances (the table's
        # units), widened by the residual threshold error: no reading moves
        # the unit outside them
        spread = 3.0 * threshold_sigma
        self.th_range = (tp.th_low - spread, tp.th_high + spread)
        self.th_mean = tp.th_mean
        self.th_load = tp.th_load
        self.th_var = tp.th_res_var + threshold_sigma**2
        self.rank = tp.n_parameters
        tab = [j for j in g if checked[j][2] is not None]
        # tabulated readings first: their block of the arrays is a view
        g = tab + [j for j in g if checked[j][2] is None]
        self.gauss = np.array(g, dtype=np.intp)
        self.tab = np.array(tab, dtype=np.intp)
        self.loo_rows = np.concatenate((self.gauss, self.fail))
        if tab:
            at = np.array([tp.position[id(checked[j][2])] for j in tab], np.intp)
            width = np.array(
                [np.subtract(*tp.bounds[id(checked[j][2])][::-1]) for j in tab]
            )
            self.tab_inlier = np.float32(
                math.log(1.0 - OUTLIER_SHARE) - 0.5 * math.log(2.0 * math.pi)
            )
            self.tab_outlier = (math.log(OUTLIER_SHARE) - np.log(width)).astype(
                np.float32
            )[:, None]
            sig = self.sigma[self.tab][:, None]
            self.mean = tp.mean[at]  # tab x grid
            self.load = tp.load[at]  # tab x grid x param
            self.var = sig * sig + tp.floor_sq[at] + tp.res_var[at]
            if typical is not None:
                self._project(typical[self.stop[self.tab]])
            self._share(at * stops.size + self.stop[self.tab], sig * sig)
            self._pack()

    def _project(self, x_typical: FloatArray) -> None:
        """Keep the parameter directions the readings resolve.

        The whitened loadings of the tabulated readings at their typical
        clearances are decomposed (SVD); directions whose information is below
        1e-3 of the prior's go to each reading's variance (and the threshold's),
        so the rank of the per-draw update drops to what the readings can see
        (at most their number).
        """
        grid = self.grid
        assert grid is not None
        rows = np.arange(self.tab.size)
        node = np.clip(
            np.rint((x_typical - grid[0]) / (grid[1] - grid[0])), 0, grid.size - 1
        )
        node = node.astype(np.intp)
        white = self.load[rows, node] / np.sqrt(self.var[rows, node])[:, None]
        _, sv, vt = np.linalg.svd(white, full_matrices=True)
        keep = int(np.sum(sv * sv >= 1e-3))
        if keep >= self.rank:
            return
        v, vd = vt[:keep].T, vt[keep:].T
        # (tiny stacked products: far below BLAS's threading sizes)
        self.var = self.var + np.sum((self.load @ vd) ** 2, axis=2)
        self.load = self.load @ v
        self.th_var += float(np.sum((self.th_load @ vd) ** 2))
        self.th_load = self.th_load @ v
        self.proj = v
        self.rank = keep

    def _share(self, at: npt.NDArray[np.intp], noise: FloatArray) -> None:
        """Repeated readings of one observable at one count share its model
        error (``at``: the group of each tabulated reading).

        The model error of a reading once the unit's resolved deviations are
        known (the table's residual floor, the regression residual and the
        unresolved directions :meth:`_project` moved to the variance) is the
        unit's and the model's, not the reading's: readings of one kind at one
        condition on one unit at one clearance repeat it (readings at other
        counts, other clearances, are taken as independent draws of it).
        Each group of two or more gets one more column of loadings, the square
        root of that variance at each grid node (a shared standard normal per
        group, marginalised like the parameter deviations), and keeps only its
        reading noise ``noise`` on the diagonal: n identical readings then
        carry at most one reading's
        information at the model error's floor.
        """
        groups = [np.flatnonzero(at == a) for a in np.unique(at)]
        groups = [g for g in groups if g.size > 1]
        if not groups:
            return
        shared = np.sqrt(np.maximum(self.var - noise, 0.0))  # tab x grid
        extra = np.zeros((*self.var.shape, len(groups)))
        for j, g in enumerate(groups):
            extra[g, :, j] = shared[g]
            self.var[g] = noise[g]
        self.load = np.concatenate((self.load, extra), axis=2)
        self.th_load = np.concatenate((self.th_load, np.zeros(len(groups))))
        self.rank += len(groups)

    def set_prior_units(self, th: FloatArray, white: FloatArray) -> None:
        """Give each draw its unit of the prior: its threshold (draws) and its
        whitened parameter deviations (parameters x draws), drawn jointly from
        the type's accepted units; :meth:`threshold` then moves each draw's
        threshold with its unit's posterior."""
        self.prior_th = th
        self.prior_w = white

    def _pack(self) -> None:
        """Per grid interval of each tabulated reading, its mean and loadings
        (value and slope), flat over readings x intervals, and its variance flat
        over readings x nodes: contiguous tables for one gather each, in single
        precision (the per-draw arrays are; see :meth:`evaluate`)."""
        rk = self.rank
        t, size = self.mean.shape
        coef = np.empty((2 + 2 * rk, t, size - 1))
        coef[0] = self.mean[:, :-1]
        coef[1] = np.diff(self.mean, axis=1)
        coef[2 : 2 + rk] = np.moveaxis(self.load[:, :-1, :], 2, 0)
        coef[2 + rk :] = np.moveaxis(np.diff(self.load, axis=1), 2, 0)
        flat = coef.reshape(coef.shape[0], -1).astype(np.float32)
        # values (mean, then the loadings) and their slopes, each one table
        self.coef_value = np.ascontiguousarray(flat[[0, *range(2, 2 + rk)]])
        self.coef_slope = np.ascontiguousarray(flat[[1, *range(2 + rk, 2 + 2 * rk)]])
        self.dinv_flat = (1.0 / self.var).reshape(-1).astype(np.float32)
        self.logv_flat = np.log(self.var).reshape(-1).astype(np.float32)
        self.tab_off = (np.arange(t, dtype=np.intp) * (size - 1))[:, None]
        self.node_off = (np.arange(t, dtype=np.intp) * size)[:, None]

    def set_exposure(self, at_stop: FloatArray) -> None:
        """Keep each measurement's exposure per draw (stops x draws given): the
        clearance of a reading is then ``x0 + k f exposure``, no gather per
        evaluation. The Gaussian readings' in single precision (what
        :meth:`evaluate` needs), the bench verdicts' in double."""
        self.at_gauss = at_stop[self.stop[self.gauss]].astype(np.float32)
        self.at_fail = at_stop[self.stop[self.fail]]
        # direct readings: 1/sigma and the constant part of their log-likelihood
        g = self.gauss
        nt = self.tab.size if self.has_table else 0
        sd = self.sigma[g[nt:]]
        self.direct_isd = (1.0 / sd).astype(np.float32)[:, None]
        # the mixture's two log densities but the Gaussian's exponent (per µm)
        self.direct_inlier = (
            math.log(1.0 - OUTLIER_SHARE) - np.log(sd) - 0.5 * math.log(2.0 * math.pi)
        ).astype(np.float32)[:, None]
        self.direct_outlier = np.float32(
            math.log(OUTLIER_SHARE) - math.log(self.outlier_range_um)
        )
        self.values32 = self.values[g].astype(np.float32)[:, None]

    def _robust_direct(self, ed: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Each direct reading's log-likelihood (readings x draws) from its
        scaled residuals ``ed``: the mixture of its Gaussian, weight
        :math:`1 - \\epsilon`, and the flat outlier density over the reading's
        physical range, weight :math:`\\epsilon` (:data:`OUTLIER_SHARE`)."""
        g = np.square(ed)
        g *= np.float32(-0.5)
        g += self.direct_inlier
        if not self.robust:
            return g
        out: npt.NDArray[np.float32] = np.logaddexp(g, self.direct_outlier, out=g)
        return out

    def settle(self, s: _State, w: FloatArray) -> None:
        """Stop evaluating the tabulated readings' mixtures when, under the
        weights ``w`` (of a first evaluation), every one's outlier share is
        below 1e-3: the mixture's log-likelihood is then its Gaussian part's
        plus a near-constant under 1e-3 (its share)."""
        if s.tab_mix is None or s.tab_in is None:
            return
        wn = (w / w.sum()).astype(np.float32)
        out_share = 1.0 - np.exp(s.tab_in - s.tab_mix) @ wn
        if float(out_share.max()) < 1e-3:
            self.tab_robust = False

    def outlier_dominated(self, s: _State, w: FloatArray) -> bool:
        """Whether, under the weights ``w``, some reading is more likely an
        outlier than not (the mixture's outlier part carries it)."""
        wn = (w / w.sum()).astype(np.float32)
        nt = self.tab.size if self.has_table else 0
        shares = []
        if s.direct is not None:
            g = np.square(s.e[nt:]) * np.float32(-0.5) + self.direct_inlier
            shares.append(np.exp(g - s.direct) @ wn)
        if s.tab_mix is not None and s.tab_in is not None:
            shares.append(np.exp(s.tab_in - s.tab_mix) @ wn)
        return bool(shares and np.concatenate(shares).min() < 0.5)

    def _tab_loo(
        self,
        et: npt.NDArray[np.float32],
        dinv: npt.NDArray[np.float32],
        w: list[npt.NDArray[np.float32]],
        low: list[list[FloatArray]],
        y: list[FloatArray],
    ) -> npt.NDArray[np.float32]:
        r"""Each tabulated reading's Gaussian log density given the others
        (readings x draws, but :math:`\ln 2\pi / 2`): :math:`\Sigma^{-1} e`
        and the diagonal of :math:`\Sigma^{-1}` by Woodbury, as
        :meth:`leave_one_out`."""
        f32 = np.float32
        alpha = np.multiply(et, dinv)
        pjj = dinv.copy()
        if w:
            low32 = [[v.astype(f32) for v in row] for row in low]
            for cp, yp in zip(_solve_unrolled(low32, w), y, strict=True):
                alpha -= cp * yp.astype(f32)
                cp *= cp
                pjj -= cp
        np.maximum(pjj, f32(1e-30), out=pjj)
        np.square(alpha, out=alpha)
        alpha /= pjj
        np.log(pjj, out=pjj)
        alpha -= pjj
        alpha *= f32(-0.5)
        return alpha

    def evaluate(
        self, x0: FloatArray, kf: FloatArray, z_th: FloatArray, th_offset: FloatArray
    ) -> tuple[FloatArray, _State]:
        """Log-likelihood (draws) and the state :meth:`leave_one_out` and
        :meth:`threshold` need, for the first ``x0.size`` draws (initial
        clearance ``x0``, ``kf`` = k times the factor).

        The unit's loadings enter by Woodbury with the draws on the last axis:
        for rank :math:`r`, :math:`B = I + A^T D^{-1} A` (r x r per draw) is
        factored by an unrolled Cholesky over whole arrays of draws, so the cost
        is a few dozen vector operations, not a loop over draws. The readings x
        draws arrays are single precision (their gathers and products are the
        cost; a reading's value and clearance to 1e-7 relative is far inside
        its model error); the per-draw sums and the r x r algebra are double.
        """
        n = x0.size
        g = self.gauss
        mg = g.size
        rk = self.rank
        nt = self.tab.size if self.has_table else 0
        f32 = np.float32
        kf_um = (kf / MICROMETRE).astype(f32)
        x0_um = (x0 / MICROMETRE).astype(f32)
        at = self.at_gauss[:, :n]
        # residuals e = value - predicted mean, readings x draws; the direct
        # readings (clearances, in µm) scaled by 1/sigma
        e = np.empty((mg, n), f32)
        ll = np.zeros(n)
        if mg > nt:
            ed = e[nt:]
            np.multiply(at[nt:], kf_um, out=ed)
            ed += x0_um
            np.subtract(self.values32[nt:], ed, out=ed)
            ed *= self.direct_isd  # (into ll below, as the robust mixture)
        w: list[npt.NDArray[np.float32]] = []
        low: list[list[FloatArray]] = []
        y: list[FloatArray] = []
        dinv = np.empty((nt, n), f32)
        if nt:
            grid = self.grid
            assert grid is not None
            size = grid.size
            step = grid[1] - grid[0]
            # position on the grid, in nodes
            pos = np.multiply(at[:nt], (kf_um * f32(MICROMETRE / step)), dtype=f32)
            pos += ((x0 - grid[0]) / step).astype(f32)
            # the top node's value is its interval's end (fraction 1 - 2^-10)
            np.clip(pos, f32(0.0), f32(size - 1 - 2.0**-10), out=pos)
            buf = np.add(pos, f32(0.5))
            near = buf.astype(np.intp)  # the nearer node
            near += self.node_off
            np.floor(pos, out=buf)
            i = buf.astype(np.intp)  # the interval
            pos -= buf
            i += self.tab_off
            # the mean and the loadings interpolated: value + slope x fraction,
            # each gathered for all of them at once (the indices are in range by
            # construction: mode "clip" spares numpy's bounds check)
            vals = self.coef_value.take(i, axis=1, mode="clip")
            slope = self.coef_slope.take(i, axis=1, mode="clip")
            slope *= pos
            vals += slope
            et = e[:nt]
            np.subtract(self.values32[:nt], vals[0], out=et)
            loads = vals[1:]  # rank x readings x draws
            # the nearer node's variance
            self.dinv_flat.take(near, out=dinv, mode="clip")
            self.logv_flat.take(near, out=buf, mode="clip")
            ll -= np.add.reduce(buf, axis=0)
            u = np.multiply(et, dinv, out=buf)  # D^-1 e
            ll -= np.einsum("tn,tn->n", u, et)
            if rk:
                # D^-1 A, rank x readings x draws (in the slopes' buffer, done with)
                wl = np.multiply(loads, dinv, out=slope[1:])
                b = np.einsum("ptn,tn->pn", wl, et).astype(np.float64)
                # A^T D^-1 A, its lower triangle (the same sums as one einsum)
                gram = [
                    [
                        np.einsum("tn,tn->n", wl[p], loads[q]).astype(np.float64)
                        for q in range(p + 1)
                    ]
                    for p in range(rk)
                ]
                low = _chol_unrolled(gram)
                y = _solve_unrolled(low, list(b))
                det = low[0][0].copy()
                for p in range(rk):
                    ll += y[p] * y[p]
                    if p:
                        det *= low[p][p]
                ll -= 2.0 * np.log(det)
                w = list(wl)
        ll *= 0.5
        direct = tab_mix = tab_in = None
        if nt and self.tab_robust:
            # each tabulated reading's factor given the others (its Gaussian
            # leave-one-out density) replaced by its robust mixture
            g_loo = self._tab_loo(e[:nt], dinv, w, low, y)
            tab_in = np.add(g_loo, self.tab_inlier)
            tab_mix = tab_in.copy()
            if self.robust:
                np.logaddexp(tab_mix, self.tab_outlier, out=tab_mix)
                ll += np.add.reduce(tab_mix, axis=0, dtype=np.float64)
                ll -= np.add.reduce(g_loo, axis=0, dtype=np.float64)
        if mg > nt:
            direct = self._robust_direct(e[nt:])
            ll += np.add.reduce(direct, axis=0, dtype=np.float64)
        state = _State(n, None, e, dinv, w, low, y, None, direct, tab_mix, tab_in)
        if self.fail.size:  # the bench verdicts need the threshold draws now
            th = self.threshold(state, z_th, th_offset)
            xf = self.at_fail[:, :n] * kf + x0  # their clearances
            state = _State(n, xf, e, dinv, w, low, y, th, direct, tab_mix, tab_in)
            for r, j in enumerate(self.fail):
                eps = self.sigma[j] * MICROMETRE
                sgn = 1.0 if self.values[j] == 1.0 else -1.0
                ll = ll + log_ndtr(sgn * (xf[r] - th) / eps)
        return ll, state

    def threshold(
        self, s: _State, z_th: FloatArray, th_offset: FloatArray
    ) -> FloatArray:
        """The threshold draws of an evaluation (its conditional given the
        readings: mean and variance by the same Woodbury factors).

        Parameters
        ----------
        s : _State
            The evaluation's state.
        z_th, th_offset : ndarray
            Standard normals and offsets of the evaluated draws. [1], [m]

        Returns
        -------
        ndarray
            Thresholds. [m]
        """
        if s.th is not None:
            return s.th
        n = s.n
        if self.prior_th is not None and self.prior_w is not None:
            # the draw's unit moved to the posterior of the deviations (the
            # Gaussian transport w' = L^-T (y + w) of the whitened deviations
            # w in the kept directions), its threshold by the loadings:
            # th' = th + b (w' - w); no reading leaves every draw's own
            th = self.prior_th[:n] + th_offset[:n]
            if s.y:
                w = self.prior_w[:, :n]
                wk = w if self.proj is None else _matmul(self.proj.T, w)
                b = [float(v) for v in self.th_load]
                tl = _solve_unrolled(s.low, b)
                k = wk.shape[0]
                for p in range(k):
                    th = th + tl[p] * (s.y[p] + wk[p]) - b[p] * wk[p]
                if len(tl) > k:
                    # the latents past the unit's directions are the shared
                    # model errors of repeated readings (:meth:`_share`, no
                    # loading on the threshold): their prior draws enter as
                    # one normal of their summed variance (z_th, which this
                    # path draws for nothing else)
                    th = th + _dot_rows(tl[k:], s.y[k:], len(tl) - k)
                    var = _dot_rows(tl[k:], tl[k:], len(tl) - k)
                    th = th + np.sqrt(var) * z_th[:n]
                # no reading moves a unit outside its tolerances' range; a
                # draw already outside it is moved no further out
                th0 = self.prior_th[:n] + th_offset[:n]
                lo, hi = self.th_range
                th = np.clip(th, np.minimum(th0, lo), np.maximum(th0, hi))
            return th
        th_mean: FloatArray | float = self.th_mean
        th_v: FloatArray | float = self.th_var + float(self.th_load @ self.th_load)
        if s.y:
            tl = _solve_unrolled(s.low, [float(v) for v in self.th_load])
            th_mean = self.th_mean + _dot_rows(tl, s.y, len(tl))
            th_v = self.th_var + _dot_rows(tl, tl, len(tl))
        out: FloatArray = th_mean + np.sqrt(np.maximum(th_v, 0.0)) * z_th[:n]
        if s.y:
            np.clip(out, *self.th_range, out=out)
        out += th_offset[:n]
        return out

    def leave_one_out(
        self, s: _State
    ) -> tuple[Float32Array, Float32Array, Float32Array]:
        """Per measurement used (rows x draws): its leave-one-out
        log-likelihood, tail statistic and prediction, from an evaluation's
        state (:math:`\\Sigma^{-1}e` and the diagonal of :math:`\\Sigma^{-1}` by
        Woodbury; single precision like the state's arrays). The rows are
        :attr:`loo_rows`: the Gaussian readings in :attr:`gauss` order, then
        the bench verdicts (the arrays are written in place, no scatter)."""
        n = s.n
        ng = self.gauss.size
        rows = ng + self.fail.size
        nt = self.tab.size if self.has_table else 0
        f32 = np.float32
        ll_loo = np.empty((rows, n), f32)
        stat = np.empty((rows, n), f32)
        pred = np.empty((rows, n), f32)
        if ng:
            # alpha = Sigma^-1 e (in pred's rows) and its diagonal pjj (in
            # ll_loo's); the direct readings' e is already e / sigma (pjj =
            # 1/sigma^2)
            alpha, pjj = pred[:ng], ll_loo[:ng]
            np.multiply(s.e[nt:], self.direct_isd, out=alpha[nt:])
            pjj[nt:] = self.direct_isd * self.direct_isd
            if nt:
                np.multiply(s.e[:nt], s.dinv, out=alpha[:nt])
            if s.w:
                low32 = [[v.astype(f32) for v in row] for row in s.low]
                cw = _solve_unrolled(low32, s.w)  # rank x (tab x draws)
                for p, (cp, yp) in enumerate(zip(cw, s.y, strict=True)):
                    alpha[:nt] -= cp * yp.astype(f32)
                    cp *= cp
                    np.subtract(s.dinv if p == 0 else pjj[:nt], cp, out=pjj[:nt])
            elif nt:
                pjj[:nt] = s.dinv
            np.maximum(pjj, f32(1e-30), out=pjj)
            z = stat[:ng]
            np.sqrt(pjj, out=z)
            np.divide(alpha, z, out=z)
            ll = np.square(z)
            ll -= np.log(pjj)
            alpha /= pjj
            np.subtract(self.values32, alpha, out=alpha)
            np.multiply(ll, f32(-0.5), out=ll_loo[:ng])
            if s.direct is not None:  # the direct readings' own (robust) factor
                ll_loo[nt:ng] = s.direct
            if s.tab_mix is not None:  # the tabulated readings' (given the others)
                ll_loo[:nt] = s.tab_mix
        for r, j in enumerate(self.fail):
            assert s.xf is not None
            assert s.th is not None
            eps = self.sigma[j] * MICROMETRE
            sgn = 1.0 if self.values[j] == 1.0 else -1.0
            ll_loo[ng + r] = log_ndtr(sgn * (s.xf[r] - s.th) / eps)
            pred[ng + r] = ndtr((s.xf[r] - s.th) / eps)
            stat[ng + r] = 0.0  # (unused: its tail is the prediction's)
        return ll_loo, stat, pred


@dataclass(frozen=True, slots=True, eq=False)
class _State:
    n: int
    xf: FloatArray | None  # the bench verdicts' clearances (None without any)
    e: npt.NDArray[np.float32]
    dinv: npt.NDArray[np.float32]
    w: list[npt.NDArray[np.float32]]
    low: list[list[FloatArray]]
    y: list[FloatArray]
    th: FloatArray | None  # the threshold draws, when the verdicts needed them
    direct: npt.NDArray[np.float32] | None = None  # direct readings' log-lik
    tab_mix: npt.NDArray[np.float32] | None = None  # tabulated readings' (robust)
    tab_in: npt.NDArray[np.float32] | None = None  # their inlier parts


def _chol_unrolled(b: list[list[FloatArray]]) -> list[list[FloatArray]]:
    """Cholesky factor of ``I + b`` (r x r, b positive semi-definite) per draw,
    the lower triangle given as nested lists of arrays over the draws
    (``b[p][q]``, q <= p)."""
    r = len(b)
    low: list[list[FloatArray]] = [[] for _ in range(r)]
    for j in range(r):
        s = b[j][j] + 1.0
        if j:
            s -= _dot_rows(low[j], low[j], j)
        np.maximum(s, 1e-300, out=s)
        d = np.sqrt(s, out=s)
        low[j].append(d)
        for i in range(j + 1, r):
            acc = b[i][j] - _dot_rows(low[i], low[j], j) if j else b[i][j]
            low[i].append(acc / d)
    return low


def _dot_rows(a: list[FloatArray], b: list[FloatArray], k: int) -> FloatArray:
    """:math:`\\sum_{q<k} a_q b_q` per draw (the first ``k`` entries, k >= 1)."""
    out = a[0] * b[0]
    for q in range(1, k):
        out += a[q] * b[q]
    return out


def _solve_unrolled(
    low: list[list[npt.NDArray[Any]]], rhs: Sequence[npt.NDArray[Any] | float]
) -> list[npt.NDArray[Any]]:
    """Forward substitution ``low @ y = rhs`` per draw (rhs: r arrays whose last
    axis is the draws, or numbers)."""
    y: list[npt.NDArray[Any]] = []
    for j, rj in enumerate(rhs):
        if j:
            acc = rj - low[j][0] * y[0]
            for k in range(1, j):
                acc -= low[j][k] * y[k]
            acc /= low[j][j]
        else:
            acc = rj / low[0][0]
        y.append(acc)
    return y


def _prior_units(
    threshold: float | npt.ArrayLike | ThresholdDistribution | None,
    table: MeasurementTable,
    u_unit: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Each draw's unit of the prior: its threshold and whitened deviations
    (parameters x draws).

    The units are the type's threshold distribution's draws, each with its own
    deviations (default the table's units and their thresholds), sorted by
    threshold and picked by the draw's unit uniform (inverse CDF: the Sobol
    coordinate integrates the threshold well). The deviations are whitened as
    the table's linear unit model is: minus its units' mean, over the
    tolerance's sd. A distribution without deviations (an older table, or
    plain threshold draws) gives its thresholds with deviations 0 (then a
    reading moves the threshold by its posterior mean only).
    """
    n_p = len(table.parameters)
    if threshold is None:
        th = np.asarray(table.unit_thresholds, dtype=np.float64)
        dev: FloatArray | None = np.asarray(table.unit_deviations, dtype=np.float64)
    elif isinstance(threshold, ThresholdDistribution):
        th = threshold.draws.ravel()
        dev = None
        if threshold.deviations is not None and threshold.parameters == tuple(
            table.parameters
        ):
            dev = threshold.deviations.reshape(-1, n_p)
    else:
        th = np.atleast_1d(np.asarray(threshold, dtype=np.float64)).ravel()
        dev = None
    if not np.all(np.isfinite(th) & (th > 0)):
        raise InputRangeError("threshold", threshold, "positive clearances [m]")
    order = np.argsort(th, kind="stable")
    pick = order[np.minimum((u_unit * th.size).astype(np.intp), th.size - 1)]
    if dev is None:
        return th[pick], np.zeros((n_p, u_unit.size))
    centre = np.asarray(table.unit_deviations).mean(axis=0)
    white = (dev[pick] - centre) / table.unit_sd
    return th[pick], np.ascontiguousarray(white.T)


def assimilate(
    valve: ValveType | None,
    cycles: npt.ArrayLike,
    levels: npt.ArrayLike,
    measurements: Sequence[Measurement] = (),
    *,
    install_cycles: float = 0.0,
    initial_clearance: float | None = None,
    as_of_cycles: float | None = None,
    forecast: Forecast = HOLD,
    threshold: float | npt.ArrayLike | ThresholdDistribution | None = None,
    depth_per_cycle: float | None = None,
    table: MeasurementTable | None = None,
    prior: Prior | None = None,
    sample_ids: Sequence[str] | None = None,
    with_evidence: bool = False,
    survived_to_cycles: float | None = None,
) -> Posterior:
    """Posterior of a valve's clearance and remaining life given its measurements.

    Parameters
    ----------
    valve : ValveType or None
        Valve type (may be ``None`` with ``depth_per_cycle``, ``threshold`` and
        ``initial_clearance`` given).
    cycles, levels : array_like
        Oil samples: flight-cycle counts and levels (-2 to 12). [flight cycles], [1]
    measurements : sequence of Measurement, optional
        The valve's measurements, each at a count from install to the as-of count.
    install_cycles : float, optional
        Count at install (default 0). [flight cycles]
    initial_clearance : float or None, optional
        Stated clearance at install (the prior's median); default the type's. [m]
    as_of_cycles : float or None, optional
        Count of the answer, at or after the last sample; default the last sample
        or measurement. [flight cycles]
    forecast : Forecast, optional
        Levels after the last sample: ``hold`` (default) or ``schedule`` (one
        level worse every ``period`` cycles from the last sample, at most 12, as
        :func:`engine.forecast.remaining_life`; measurements after the last
        sample see those levels too); ``future`` is refused.
    threshold : float or array_like or ThresholdDistribution or None, optional
        The type's threshold: a value, an array of draws of the type's
        threshold distribution (drawn uniformly), or the distribution itself,
        whose draws come with their units' deviations; default the unit
        thresholds of ``table`` when given (with their deviations), else eq 24
        of ``valve``. With a table, each draw's threshold is the prior's (one
        of these draws, as the oil-only answer draws it), moved with its unit's
        posterior given the readings (:func:`_prior_units`). [m]
    depth_per_cycle : float or None, optional
        :math:`k` at level 6; default the valve's at its initial clearance.
        [m per flight cycle]
    table : MeasurementTable or None, optional
        The type's measurement models (needed for every kind but
        ``clearance_um``).
    prior : Prior or None, optional
        Prior and Monte Carlo settings (default :class:`Prior()`).
    sample_ids : sequence of str, optional
        Sample identifiers for error messages.
    with_evidence : bool, optional
        Also tabulate the factor evidence for the fleet fit (default False; best
        with a wide factor prior, :data:`REFERENCE_PRIOR_SIGMA_LN`).
    survived_to_cycles : float or None, optional
        A count the valve is known to have survived to (in service without a
        failure report, where a failure would be seen), from install to the
        as-of count: the posterior is conditioned on its threshold exceeding its
        clearance there (a passed bench verdict there, not listed in the
        checks); default None. [flight cycles]

    Returns
    -------
    Posterior
        Quantiles, effective sample size, per-measurement checks and the factor
        evidence for the fleet fit.

    Raises
    ------
    InputRangeError
        For a bad history, measurement, kind or condition without a table.

    Notes
    -----
    Paper mode (no clearance feedback): the clearance at count :math:`t` is
    :math:`x(t) = x_0 + k f \\Lambda(t)`, :math:`\\Lambda` the level-6-equivalent
    exposure of the level path (each sample's level plus its error). The errors
    of the last 8 samples are drawn exactly; the exposure of the older pieces
    enters, up to every measurement count, as a joint normal with the exact
    means (Gauss-Legendre) and the first-order covariance of the errors. The
    likelihood of a reading is normal, its variance the reading's plus the
    table's residual model error of the draw's unit at its clearance; a bench
    verdict is :math:`\\Phi(\\pm(x - x_{fail})/0.25\\,\\mu m)`. The unit is
    integrated out exactly (Gaussian in its parameter deviations, Woodbury per
    draw). Importance weights on the prior draws; while the Kish ESS is below
    ``ess_target`` (at most 3 times) the continuous latents are redrawn from a
    Gaussian fitted to the weighted draws (covariance times 1.25², 5 % of draws
    kept from the prior, the defensive mixture), with weights prior/proposal
    times likelihood. The adaptation runs on a pilot, the first quarter of the
    Sobol points, and all draws are evaluated once its proposal will do (a
    proposal fitted to collapsed pilot weights is refitted once first; a pilot
    that cannot fit hands over to all the draws, adapted up to 3 more times).
    When that ends short of ``ess_target`` (a reading far in the prior's tail),
    the adaptation runs again with the proposal conditional on each draw's log
    exposure at the latest three measured counts, fitted to the likelihood
    tempered to a 20 % ESS share while the weights are collapsed, and the result
    with the larger ESS is kept.
    Remaining life under ``hold``: :math:`(x_{fail} - x)/(k f 2^{l - 6})`; under
    ``schedule`` the cycles :math:`\\tau` with :math:`2^{e} (S(a + \\tau) - S(a))
    = (x_{fail} - x)/(k f)`, :math:`S` the nominal schedule's level-6-equivalent
    exposure after the last sample, :math:`a` the as-of count's distance from it
    and :math:`e` the last sample's level error (every later level carries it).
    """
    pr = Prior() if prior is None else prior
    if forecast.scenario not in ("hold", "schedule"):
        raise InputRangeError(
            "forecast",
            forecast.scenario,
            "'hold' or 'schedule' (measurements use one of these forecasts)",
        )
    h = validate_history(cycles, levels, install_cycles, sample_ids)
    c, lv = h.cycles, h.levels
    install = h.install_cycles
    given = len(measurements)
    if survived_to_cycles is not None:
        measurements = [
            *measurements,
            Measurement(FAILURE_KIND, 0.0, float(survived_to_cycles), _SURVIVAL_SIGMA),
        ]
    meas_counts = [float(m.flight_cycles) for m in measurements]
    if as_of_cycles is None:
        as_of = max([float(c[-1]), *meas_counts])
    else:
        as_of = float(as_of_cycles)
        if not math.isfinite(as_of) or as_of < c[-1]:
            raise InputRangeError(
                "as_of_cycles", as_of_cycles, f">= the last sample ({c[-1]:g})"
            )
    if initial_clearance is None:
        if valve is None:
            raise InputRangeError("initial_clearance", None, "a clearance or a valve")
        x0n = float(valve.pilot.initial_clearance)
    else:
        x0n = float(initial_clearance)
        if not (math.isfinite(x0n) and x0n > 0):
            raise InputRangeError("initial_clearance", initial_clearance, "> 0 m")
    if depth_per_cycle is None:
        if valve is None:
            raise InputRangeError("depth_per_cycle", None, "a depth per cycle or valve")
        k = valve_depth_per_cycle(valve, x0n)
    else:
        k = float(depth_per_cycle)
        if not (math.isfinite(k) and k > 0):
            raise InputRangeError("depth_per_cycle", depth_per_cycle, "> 0 m")
    checked = _check_measurements(measurements, table, install, as_of, given)

    n = pr.draws
    m_s = c.size
    first = max(0, m_s - _TAIL)
    if first <= 1:
        first = 0  # every error drawn exactly
    exact_from = max(first - 1, 0)  # samples whose errors are drawn exactly
    stops = np.unique(np.array([*meas_counts, as_of]))
    pieces = _pieces(c, install, stops)
    early_mask = pieces.ib <= first - 1 if first >= 1 else np.zeros(pieces.n.size, bool)
    early_stops = stops[stops <= (c[first - 1] if first >= 1 else -math.inf)]
    rows = early_stops.size + (1 if first >= 1 else 0)
    z_x0, z_f, z_th, u_unit, u_mix, tail, z_early = _standard(
        pr.seed, n, m_s - exact_from, rows
    )
    hw = pr.level_halfwidth
    noise = tail * hw  # errors of samples exact_from.. (the others: early part)

    # exposure at each stop, per draw
    at_stop = np.zeros((stops.size, n))
    early_total = np.zeros(n)
    if first >= 1:
        pe = _Pieces(*(getattr(pieces, f)[early_mask] for f in _Pieces.__slots__))
        mean, grad = _early_moments(pe, lv, hw)
        row_end = np.append(early_stops, c[first - 1])
        # each row sums the pieces ending by its count: the pieces' increments
        # binned by the first row that includes them, then summed over rows
        row = np.searchsorted(row_end + 1e-9, pe.end, side="left")
        inc = row < rows
        mu = np.cumsum(np.bincount(row[inc], mean[inc], rows))
        flat = np.concatenate((row * first + pe.ia, row * first + pe.ib))
        both = np.concatenate((inc, inc))
        weighted = np.bincount(
            flat[both], np.concatenate((grad[0], grad[1]))[both], rows * first
        )  # (weighted: float64, whatever the stubs say)
        g = _cumsum_rows(cast(FloatArray, weighted).reshape(rows, first))
        gz = g[:, : first - 1]
        cov = _gemm(gz * (hw * hw / 3.0), gz.T)
        scale = max(float(np.max(np.diag(cov))), 1e-300)
        # the exposure at each row: chol z + g_last e_last + mu, one product
        # with the standard draws' rows (z, the last error's uniform, ones)
        basis = np.empty((rows, rows + 2))
        basis[:, :rows] = np.linalg.cholesky(cov + np.eye(rows) * 1e-12 * scale)
        basis[:, rows] = g[:, first - 1] * hw
        basis[:, rows + 1] = mu
        vals = _gemm(basis, z_early)
        np.maximum(vals, 0.0, out=vals)
        at_stop[: early_stops.size] = vals[: early_stops.size]  # the first stops
        early_total = vals[-1]
    px = _Pieces(*(getattr(pieces, f)[~early_mask] for f in _Pieces.__slots__))
    boundary = c[first - 1] if first >= 1 else install
    late = stops > boundary
    future = _Future.of(forecast, float(lv[-1]))
    scale_last = np.exp2(noise[-1])  # every later level carries the last error
    if px.n.size and late.any():
        # the exactly drawn samples' levels per draw, then the pieces' end levels
        # (a piece starts on its sample unless a stop cut it; a whole interval
        # ends on the next sample)
        lvl = lv[exact_from:, None] + noise
        la = lvl[px.ia - exact_from]
        span = lvl[px.ib - exact_from] - la
        whole = (px.fe == 1.0) | (px.ia == px.ib)  # (the latter: span 0)
        if px.fs.any() or not whole.all():
            start = la + span * px.fs[:, None]
            expo = _expo(px.n[:, None], start, la + span * px.fe[:, None])
        else:  # whole intervals (or after the last sample): the rise is the span
            expo = _expo_rise(px.n[:, None], la, span)
        if forecast.scenario != "hold":
            # the pieces after the last sample follow the scenario's levels
            after = (px.ia == m_s - 1) & (px.ib == m_s - 1) & (px.end > c[-1])
            if after.any():
                t_end = px.end[after] - c[-1]
                s_nom = future.exposure(t_end) - future.exposure(t_end - px.n[after])
                expo[after] = s_nom[:, None] * scale_last
        cum = _cumsum_rows(expo)
        idx = np.searchsorted(px.end, stops[late] - 1e-9 * (1.0 + abs(as_of)))
        at_stop[late] = early_total + cum[np.minimum(idx, cum.shape[0] - 1)]
    rate_last = np.exp2(lv[-1] + noise[-1] - 6.0)

    # the latent quantities as functions of the standard draws
    mu_f = math.log(pr.erosion_factor_median)
    sf, sx, st = pr.erosion_sigma_ln, pr.initial_clearance_sigma, pr.threshold_sigma
    typical = x0n + k * pr.erosion_factor_median * at_stop.mean(axis=1)
    model = _Model(checked, stops, table, st, typical, 2.0 * x0n / MICROMETRE)
    model.set_exposure(at_stop)
    if table is None:
        if threshold is None:
            if valve is None:
                raise InputRangeError("threshold", None, "a threshold or a valve")
            base_th = np.array([failure_threshold_clearance(valve)])
        else:
            if isinstance(threshold, ThresholdDistribution):
                threshold = threshold.draws.ravel()
            base_th = np.atleast_1d(np.asarray(threshold, dtype=np.float64))
            if base_th.ndim != 1 or not np.all(np.isfinite(base_th) & (base_th > 0)):
                raise InputRangeError("threshold", threshold, "positive clearances [m]")
        pick = np.minimum((u_unit * base_th.size).astype(np.intp), base_th.size - 1)
        th_offset = base_th[pick]
    else:
        model.set_prior_units(*_prior_units(threshold, table, u_unit))
        th_offset = np.zeros(n)
    i_now = stops.size - 1
    i_anchor = int(np.searchsorted(stops, max(meas_counts, default=as_of)))

    def evaluate(
        zx: FloatArray, zf: FloatArray, m: int = n
    ) -> tuple[FloatArray, _State]:
        # the first m draws (a pilot on a Sobol prefix, or all of them)
        x0 = x0n + sx * zx[:m]
        kf = np.exp(mu_f + sf * zf[:m])
        kf *= k
        return model.evaluate(x0, kf, z_th[:m], th_offset[:m])

    used = model.used

    def covariates() -> FloatArray:
        # covariates of the robust proposal: each draw's log exposure at the
        # (latest three) measured counts; its level errors stay prior draws, so
        # the proposal of the continuous latents is fitted conditional on them
        # (computed only when the robust fit runs)
        cov_stops = np.unique(model.stop[used])[-3:] if model.count else model.stop
        out = np.log(np.maximum(at_stop[cov_stops], 1e-300))
        spread = np.ptp(out, axis=1)
        kept: FloatArray = out[spread > 1e-12 * (1.0 + np.abs(out).max(axis=1))]
        return kept

    target = min(pr.ess_target, n)
    active = np.array([sx, sf]) > 0.0
    moving = bool(used.any() and active.any())

    prior_z = np.vstack((z_x0, z_f))[active]  # the prior draws of the moved latents
    keep = u_mix < _DEFENSIVE  # these draws stay prior draws

    def adapt(robust: bool) -> tuple[Any, ...]:
        # the proposal is adapted on a pilot, the first quarter of the Sobol
        # points (itself a balanced Sobol set), until its ESS share reaches the
        # target's; then all the draws are evaluated (once in the common case),
        # and adapted further only if their ESS still falls short. ``robust``:
        # fits conditional on the draws' exposures, tempered while the weights
        # are collapsed (a reading far in the prior's tail)
        covar = covariates() if robust else np.zeros((0, n))
        zx, zf = z_x0, z_f
        log_q = np.zeros(n)  # log prior - log proposal
        adaptations = 0
        m = n // 4 if moving and n >= 256 else n
        loglik, state = evaluate(zx, zf, m)
        model.settle(state, np.exp(loglik - loglik.max()))
        fitted_well = True  # the proposal (the prior) needs no fit
        steps = 0  # adaptations on the current set of draws
        limit = _MAX_ADAPT
        while True:
            lw = loglik + log_q[:m]
            w = np.exp(lw - lw.max())
            ess = _ess(w)
            enough = ess >= target * (m / n)
            if m == n and (enough or steps >= limit or not moving):
                break
            go_full = m < n and (
                enough
                or steps >= limit
                or (ess < _PILOT_MIN_ESS and limit == _MAX_ADAPT)
            )
            if go_full and (fitted_well or not enough):
                # the proposal will do, or the pilot cannot fit a better one
                # (its weights collapsed): all the draws, adapted on their own
                m = n
                steps = 0
                loglik, state = evaluate(zx, zf, m)
                continue
            # refit: a pilot good enough but weighed by a proposal fitted to
            # collapsed weights is refitted once more before all draws are used
            fitted_well = enough
            steps += 1
            adaptations += 1
            zs = np.vstack((zx[:m], zf[:m]))[active]
            wn = w / w.sum()
            if robust and ess < _TEMPER_BELOW * m:
                beta = _tempered(loglik, log_q[:m], _TEMPER_ESS * m)
                lt = log_q[:m] + beta * loglik
                wt = np.exp(lt - lt.max())
                wn = wt / wt.sum()
                limit = _MAX_TEMPERED
            mean, cov, gain, c_mean = _conditional_fit(zs, covar[:, :m], wn)
            centre = mean[:, None]
            if covar.shape[0]:
                centre = centre + _matmul(gain, covar - c_mean[:, None])
            chol = np.linalg.cholesky(cov) * _INFLATE  # the proposal's factor
            base = prior_z
            new = np.where(keep, base, centre + _matmul(chol, base))
            # the proposal's log density (but 2 pi): the whitened deviations by
            # forward substitution, the log determinant from the factor
            low = [list(row[: j + 1]) for j, row in enumerate(chol)]
            white = _solve_unrolled(low, list(new - centre))
            log_gauss = -0.5 * sum(v * v for v in white)
            log_gauss -= float(np.sum(np.log(np.diag(chol))))
            log_prior_z = -0.5 * (new * new).sum(axis=0)
            log_mix = _logaddexp(
                math.log(1.0 - _DEFENSIVE) + log_gauss,
                math.log(_DEFENSIVE) + log_prior_z,
            )
            log_q = log_prior_z - log_mix
            full = np.vstack((z_x0, z_f))
            full[active] = new
            zx, zf = full[0], full[1]
            if go_full:
                m = n
                steps = 0
            loglik, state = evaluate(zx, zf, m)
        return zx, zf, loglik, state, lw, w, ess, log_q, adaptations

    def fit() -> tuple[Any, ...]:
        got = adapt(False)
        if moving and got[6] < target:
            # the plain fit fell short: the robust one, kept if it does better
            alt = adapt(True)
            steps = got[8] + alt[8]
            got = (*(alt if alt[6] > got[6] else got)[:8], steps)
        return got

    zx, zf, loglik, state, lw, w, ess, log_q, adaptations = fit()
    if moving and model.outlier_dominated(state, w):
        # the answer calls a reading an outlier: a second candidate fitted to
        # the readings' Gaussian parts (their inlier mode, which the robust
        # fit may miss: its outlier floor keeps the prior's draws weighed),
        # weighed by the robust likelihood; the one with the larger evidence
        # estimate keeps (it found the mass the other missed)
        model.robust = False
        try:
            alt = fit()
        finally:
            model.robust = True
        loglik2, state2 = evaluate(alt[0], alt[1])
        lw2 = loglik2 + alt[7]
        adaptations += alt[8]
        if _log_mean_exp(lw2) > _log_mean_exp(lw):
            zx, zf, loglik, state, lw, log_q = (
                alt[0],
                alt[1],
                loglik2,
                state2,
                lw2,
                alt[7],
            )
            w = np.exp(lw - lw.max())
            ess = _ess(w)
    ll_loo, stat, pred_loo = model.leave_one_out(state)
    wn = w / w.sum()

    # leave-one-out posterior predictive of each measurement
    # (single precision: the weights to 1e-6, the normal CDF to 1e-7; a tail
    # below 1e-4 is recomputed exactly in double)
    # (rows: the measurements used, in model.loo_rows order)
    wj = np.subtract(lw.astype(np.float32)[None, :], ll_loo)
    wj -= wj.max(axis=1, keepdims=True)
    np.exp(wj, out=wj)
    tot = wj.sum(axis=1, dtype=np.float64)
    loo_rows = model.loo_rows
    cdf_y = np.einsum("jn,jn->j", wj, _fast_ndtr(stat)) / tot
    for j in np.flatnonzero(np.minimum(cdf_y, 1.0 - cdf_y) < 1e-4):
        cdf_y[j] = float(wj[j].astype(np.float64) @ ndtr(stat[j].astype(np.float64)))
        cdf_y[j] /= tot[j]
    tail_r = 2.0 * np.minimum(cdf_y, 1.0 - cdf_y)
    mean_r = np.einsum("jn,jn->j", wj, pred_loo) / tot
    verdict = model.failure[loo_rows]
    tail_r = np.where(
        verdict, np.where(model.values[loo_rows] == 1.0, mean_r, 1.0 - mean_r), tail_r
    )
    tail_p = np.full(model.count, math.nan)
    tail_p[loo_rows] = np.clip(tail_r, 0.0, 1.0)
    p_mean = np.full(model.count, math.nan)
    p_mean[loo_rows] = mean_r
    flagged = used & (tail_p < INCONSISTENT_BELOW)  # (NaN: not used, not flagged)
    flagged[given:] = False  # the survival verdict is a condition, not a reading
    wn_plain = wn
    if given < model.count:
        # the unconditioned weights: the survival verdict's factor divided out
        surv_row = int(np.flatnonzero(loo_rows == given)[0])
        lw_plain = lw - ll_loo[surv_row].astype(np.float64)
        w_plain = np.exp(lw_plain - lw_plain.max())
        wn_plain = w_plain / w_plain.sum()
    x0d = x0n + sx * zx
    fd = np.exp(mu_f + sf * zf)
    thd = model.threshold(state, z_th, th_offset)
    if model.has_table and flagged[model.tab].any():
        # a reading flagged inconsistent (the mixture's outlier part carries
        # it) does not steer the unit's threshold either: the threshold's
        # conditional given the other readings
        kept = [
            (m, sg, obs, none, ok and not bool(flagged[j]))
            for j, (m, sg, obs, none, ok) in enumerate(checked)
        ]
        alone = _Model(kept, stops, table, st, typical, 2.0 * x0n / MICROMETRE)
        alone.set_exposure(at_stop)
        thd = alone.threshold(
            alone.evaluate(x0d, fd * k, z_th, th_offset)[1], z_th, th_offset
        )
    xnow = at_stop[i_now] * fd
    xnow *= k
    xnow += x0d
    needed = np.maximum(thd - xnow, 0.0) / (k * fd)
    if forecast.scenario == "hold":
        remaining = needed / rate_last
    else:
        # cycles after the as-of count until the scenario's exposure reaches it
        since = as_of - float(c[-1])
        s_now = float(future.exposure(np.array(since)))
        remaining = future.cycles(s_now + needed / scale_last) - since
        np.maximum(remaining, 0.0, out=remaining)
    qs = (0.05, 0.5, 0.95)
    cq = _weighted_quantiles(xnow, wn, qs)
    # the remaining life's three and its grid (REMAINING_LEVELS) from one sort
    rq = _weighted_quantiles(remaining, wn, (*qs, *_REMAINING_LEVELS))
    fq = _weighted_quantiles(fd, wn, qs)
    tq = _weighted_quantiles(thd, wn, qs)
    x0q = _weighted_quantiles(x0d, wn, (0.5,))
    checks = tuple(
        MeasurementCheck(
            measurement_id=m.measurement_id,
            kind=m.kind,
            value=float(m.value),
            predicted_mean=pm,  # NaN when not used
            tail_probability=tp,
            inconsistent=fl,
            in_range=u,
            used=u,
        )
        for (m, *_rest), pm, tp, fl, u in zip(
            checked[:given],
            p_mean.tolist()[:given],
            tail_p.tolist()[:given],
            flagged.tolist()[:given],
            used.tolist()[:given],
            strict=True,
        )
    )
    # the factor evidence for the fleet fit: consistent measurements only
    evidence = None
    good = used & ~flagged
    good[given:] = False
    if with_evidence and good.any() and sf > 0.0:
        row_of = np.empty(model.count, np.intp)
        row_of[loo_rows] = np.arange(loo_rows.size)
        ll_good = loglik - ll_loo[row_of[flagged]].sum(axis=0)
        evidence = _evidence(np.log(fd), ll_good, log_q, int(good.sum()))
    return Posterior(
        as_of_flight_cycles=as_of,
        clearance_p05=float(cq[0]),
        clearance_p50=float(cq[1]),
        clearance_p95=float(cq[2]),
        remaining_p05=float(rq[0]),
        remaining_p50=float(rq[1]),
        remaining_p95=float(rq[2]),
        erosion_factor_p05=float(fq[0]),
        erosion_factor_p50=float(fq[1]),
        erosion_factor_p95=float(fq[2]),
        threshold_p05=float(tq[0]),
        threshold_p50=float(tq[1]),
        threshold_p95=float(tq[2]),
        initial_clearance_p50=float(x0q[0]),
        probability_failed=float(np.sum(wn * (xnow >= thd))),
        probability_failed_unconditioned=float(np.sum(wn_plain * (xnow >= thd))),
        survived_to_cycles=(
            None if survived_to_cycles is None else float(survived_to_cycles)
        ),
        ess=ess,
        draws=n,
        adaptations=adaptations,
        measurements_used=int(used[:given].sum()),
        checks=checks,
        inconsistent_with_history=bool(flagged.any()),
        out_of_model_range=_outside(cq[0], cq[2], table, x0n),
        anchor_flight_cycles=float(stops[i_anchor]),
        anchor_clearance_p50=float(
            _weighted_quantiles(x0d + k * fd * at_stop[i_anchor], wn, (0.5,))[0]
        ),
        evidence=evidence,
        prior=pr,
        remaining_quantiles=tuple(rq[3:].tolist()),
    )
