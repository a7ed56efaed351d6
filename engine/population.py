"""Fleet learning: the population of the erosion-rate factor of a valve type.

Every valve of a type with measurements says something about its own log erosion
factor (:class:`engine.assimilation.FactorEvidence`: the likelihood of
:math:`\\ln f_v` on a grid, the prior divided out; a confirmed failure on the bench
enters
it as a bench verdict, :data:`engine.assimilation.FAILURE_KIND`). The population
:math:`\\ln f_v \\sim N(\\mu, \\tau^2)` is fitted by hierarchical Bayes at its
posterior mode (:func:`fit_population`): the valves' marginal likelihood, with a
hyperprior worth a few valves centred on the model's default, so that a type with
few informed valves stays near the default. The result (:class:`Population`) is
the prior of every valve of the type (:meth:`Population.prior`).

See ``docs/model.md``, "Measurements and assimilation".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize

from engine.assimilation import LOG_FACTOR_GRID, FactorEvidence, Prior
from engine.exceptions import InputRangeError

__all__ = ["MIN_VALVES", "Population", "fit_population"]

FloatArray = npt.NDArray[np.float64]

MIN_VALVES = 5
"""Informed valves from which the fleet prior is on by default."""
_Z90 = 1.6448536269514722


@dataclass(frozen=True, slots=True)
class Population:
    """The fitted population of a type's log erosion factor.

    Attributes
    ----------
    median : float
        Population median of the factor, :math:`e^{\\mu}`. [1]
    log_sigma : float
        Population log-standard deviation, :math:`\\tau`. [1]
    median_p05, median_p95 : float
        90 % interval of the median (Laplace approximation). [1]
    log_sigma_p05, log_sigma_p95 : float
        90 % interval of the log-sigma. [1]
    valves : int
        Valves that inform the fit. [1]
    measurements : int
        Their measurements. [1]
    excluded : int
        Valves left out (removed for cause, when excluded). [1]
    active : bool
        Whether the fleet prior is on by default (``valves >= MIN_VALVES``).
    default_median : float
        The model's default median it is shrunk to. [1]
    default_log_sigma : float
        The model's default log-sigma it is shrunk to. [1]
    """

    median: float
    log_sigma: float
    median_p05: float
    median_p95: float
    log_sigma_p05: float
    log_sigma_p95: float
    valves: int
    measurements: int
    excluded: int
    active: bool
    default_median: float
    default_log_sigma: float

    def prior(self, base: Prior | None = None) -> Prior:
        """Make the prior of a valve of this type.

        Parameters
        ----------
        base : Prior or None, optional
            Other settings to keep (default :class:`engine.assimilation.Prior()`).

        Returns
        -------
        Prior
            ``base`` with the factor's median and log-sigma of the population and
            ``source="fleet"`` (unchanged, ``"default"``, when not active).
        """
        b = Prior() if base is None else base
        if not self.active:
            return b
        return Prior(
            erosion_factor_median=self.median,
            erosion_sigma_ln=self.log_sigma,
            initial_clearance_sigma=b.initial_clearance_sigma,
            threshold_sigma=b.threshold_sigma,
            level_halfwidth=b.level_halfwidth,
            draws=b.draws,
            seed=b.seed,
            ess_target=b.ess_target,
            source="fleet",
        )


def _objective(
    p: FloatArray,
    lik: FloatArray,
    grid: FloatArray,
    mu0: float,
    lt0: float,
    n0: float,
) -> tuple[float, FloatArray]:
    """Negative log posterior of (mu, ln tau) and its gradient."""
    mu, lt = float(p[0]), float(p[1])
    tau = math.exp(lt)
    z = (grid - mu) / tau
    phi = np.exp(-0.5 * z * z)
    basis = np.stack((phi, phi * z, phi * z * z), axis=1)
    # per valve, up to a constant (numpy's own loop: threaded BLAS is slower here)
    m = np.einsum("vg,gk->vk", lik, basis)
    a = np.maximum(m[:, 0], 1e-300)
    nll = -float(np.sum(np.log(a))) + a.size * lt
    g_mu = -float(np.sum(m[:, 1] / a)) / tau
    g_lt = -float(np.sum(m[:, 2] / a)) + a.size
    tau0 = math.exp(lt0)
    # hyperprior worth n0 valves: mu ~ N(mu0, tau0^2/n0), ln tau ~ N(lt0, 1/(2 n0))
    nll += 0.5 * n0 * (mu - mu0) ** 2 / (tau0 * tau0) + n0 * (lt - lt0) ** 2
    g_mu += n0 * (mu - mu0) / (tau0 * tau0)
    g_lt += 2.0 * n0 * (lt - lt0)
    return nll, np.array([g_mu, g_lt])


def fit_population(
    evidence: Sequence[FactorEvidence],
    *,
    removed_for_cause: npt.ArrayLike | None = None,
    exclude_removed_for_cause: bool = True,
    default_median: float = 1.0,
    default_log_sigma: float = 0.35,
    prior_valves: float = 2.0,
) -> Population:
    """Fit the population of the log erosion factor from the valves' evidence.

    Parameters
    ----------
    evidence : sequence of FactorEvidence
        Per informed valve, the likelihood of its log factor
        (:func:`engine.assimilation.assimilate` with ``with_evidence=True``; a
        confirmed failure enters through its bench verdict).
    removed_for_cause : array_like of bool or None, optional
        Per valve, whether it was measured because it was removed for cause
        (its factor is then biased high).
    exclude_removed_for_cause : bool, optional
        Leave those valves out (default True).
    default_median : float, optional
        The model's default median, the centre of the hyperprior (default 1). [1]
    default_log_sigma : float, optional
        The model's default log-sigma (default 0.35). [1]
    prior_valves : float, optional
        Weight of the hyperprior in valves, >= 0 (default 2). [1]

    Returns
    -------
    Population
        Median, log-sigma, their 90 % intervals and the counts.

    Raises
    ------
    InputRangeError
        On a length mismatch or a bad default.

    Notes
    -----
    With :math:`L_v` each valve's likelihood on the grid, the marginal
    likelihood is :math:`\\prod_v \\int L_v(\\theta) N(\\theta; \\mu, \\tau^2)
    d\\theta` (the grid's sum); the hyperprior is
    :math:`\\mu \\sim N(\\mu_0, \\tau_0^2/n_0)` and
    :math:`\\ln\\tau \\sim N(\\ln\\tau_0, 1/(2 n_0))`, :math:`n_0` =
    ``prior_valves`` (the sampling spread of :math:`\\ln\\hat\\tau` from
    :math:`n_0` valves). The posterior mode is found by L-BFGS-B on
    :math:`(\\mu, \\ln\\tau)` with the analytic gradient; the intervals are
    Laplace's (inverse Hessian by central differences of the gradient). With no
    valve the answer is the default.
    """
    ev = list(evidence)
    cause = (
        np.zeros(len(ev), dtype=bool)
        if removed_for_cause is None
        else np.asarray(removed_for_cause, dtype=bool).reshape(-1)
    )
    if cause.size != len(ev):
        raise InputRangeError(
            "removed_for_cause", cause.size, f"one entry per valve ({len(ev)})"
        )
    if not (math.isfinite(default_median) and default_median > 0):
        raise InputRangeError("default_median", default_median, "> 0")
    if not (math.isfinite(default_log_sigma) and default_log_sigma > 0):
        raise InputRangeError("default_log_sigma", default_log_sigma, "> 0")
    if not (math.isfinite(prior_valves) and prior_valves >= 0):
        raise InputRangeError("prior_valves", prior_valves, ">= 0")
    keep = ~cause if exclude_removed_for_cause else np.ones(len(ev), dtype=bool)
    kept = [e for e, k in zip(ev, keep, strict=True) if k]
    cnt = sum(e.measurements for e in kept)
    mu0, lt0 = math.log(default_median), math.log(default_log_sigma)
    n0 = float(prior_valves)
    if not kept or (n0 == 0 and len(kept) < 2):
        return Population(
            median=default_median,
            log_sigma=default_log_sigma,
            median_p05=default_median,
            median_p95=default_median,
            log_sigma_p05=default_log_sigma,
            log_sigma_p95=default_log_sigma,
            valves=len(kept),
            measurements=cnt,
            excluded=int((~keep).sum()),
            active=False,
            default_median=default_median,
            default_log_sigma=default_log_sigma,
        )
    grid = LOG_FACTOR_GRID
    lik = np.exp(np.array([e.log_likelihood for e in kept], dtype=np.float64))
    means = np.array([e.mean for e in kept])
    start = np.array([float(np.median(means)), lt0])
    args = (lik, grid, mu0, lt0, n0)
    res = minimize(
        _objective,
        start,
        args=args,
        jac=True,
        method="L-BFGS-B",
        bounds=[(-2.5, 2.5), (math.log(0.02), math.log(2.0))],
    )
    p = res.x
    step = 1e-4
    h = np.empty((2, 2))
    for i in range(2):
        e = np.eye(2)[i] * step
        h[:, i] = (_objective(p + e, *args)[1] - _objective(p - e, *args)[1]) / (
            2 * step
        )
    h = 0.5 * (h + h.T)
    try:
        se = np.sqrt(np.maximum(np.diag(np.linalg.inv(h)), 0.0))
    except np.linalg.LinAlgError:
        se = np.array([math.inf, math.inf])
    mu, lt = float(p[0]), float(p[1])
    return Population(
        median=math.exp(mu),
        log_sigma=math.exp(lt),
        median_p05=math.exp(mu - _Z90 * se[0]),
        median_p95=math.exp(mu + _Z90 * se[0]),
        log_sigma_p05=math.exp(lt - _Z90 * se[1]),
        log_sigma_p95=math.exp(lt + _Z90 * se[1]),
        valves=len(kept),
        measurements=cnt,
        excluded=int((~keep).sum()),
        active=bool(len(kept) >= MIN_VALVES),
        default_median=default_median,
        default_log_sigma=default_log_sigma,
    )
