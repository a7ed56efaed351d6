"""Distribution of the eq 24 threshold over calibration and unit-to-unit uncertainty.

The point threshold (:func:`engine.threshold.failure_threshold`, 61.02 µm on
``nfpsv-paper``) is one valve with the calibrated parameters exactly. Two kinds of
uncertainty spread it, and are kept apart (model.md section 7):

(a) **calibration**, shared by every valve of a type: the calibrated parameters
    (:data:`engine.calibration.DEFAULT_PARAMETERS`) have a posterior given the
    Table 2 targets with the paper's simulation-vs-bench spread as tolerance
    (:data:`engine.calibration.EXPERIMENT_TARGETS`); its Laplace approximation
    (:func:`engine.calibration.parameter_covariance`) is drawn ``n_calibration``
    times (scrambled Sobol points through the normal inverse CDF);
(b) **unit to unit**, drawn per valve: the tolerances declared on the type
    (:class:`engine.parameters.UnitTolerances`, default ±5 % uniform on the nine
    influential parameters), ``n_unit`` scrambled Sobol draws per calibration draw.

Each draw's threshold is computed by simulation, with the three criteria of eq 24
written as continuous margins of the clearance (positive = failed): the
steady-state error and the overshoot minus their limits, and for the regulation
time the largest excursion of the brake pressure from its end-of-pulse value after
the regulation-time limit, as a fraction of the step, minus the ±5 % band (the
regulation time exceeds the limit exactly when the response is outside the band
at some instant after the limit, so this margin is continuous even where the
regulation time itself jumps). A scan finds the first interval where a margin
turns positive, in steps of 1 µm, longer (up to 3 µm) while every margin is so far
below zero that it cannot reach zero within the step at twice the steepest slope
seen (0.0175 per µm for the steady-state error, 0.005 per µm for the
regulation-time margin), or, for the steady-state error (smooth and rising: a
step past its crossing only brackets it), to 0.2 µm beyond where the chord
through its last two scan points crosses zero; and shorter (down to the point
search's 0.25 µm) while the regulation-time margin could reach zero within 1 µm:
at 0.01 per µm, or 0.05 per µm in the first 2 µm above the install clearance,
where a new valve whose own regulation time sits at a jump fails within tenths
of a µm (a slope of 0.034 per µm seen there); a parabola through the last three
scan points catches a margin that peaks above zero between them; Brent's method
then finds the crossing to 0.01 µm. The draws keep their true shape: nothing is
fitted to them.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle
   Flapper Pressure Servo Valve Used in Aircraft Brake System", eq 24, Table 2.
.. [2] S. Joe and F. Y. Kuo, "Constructing Sobol sequences with better
   two-dimensional projections," *SIAM J. Sci. Comput.*, vol. 30, no. 5,
   pp. 2635-2654, 2008, :doi:`10.1137/070709359`.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import warnings
from collections.abc import Callable, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq
from scipy.stats import norm, qmc

from engine.acceptance import acceptance_limits, screen
from engine.calibration import parameter_covariance
from engine.commands import CurrentCommand
from engine.duty import wear_path
from engine.dynamics import simulate
from engine.exceptions import InputRangeError
from engine.model import MAX_CLEARANCE_FACTOR
from engine.parameters import PARAMETER_RANGES, ValveType
from engine.threshold import CRITERIA, FailureCriteria, cached_failure_threshold
from engine.units import MICROMETRE

__all__ = [
    "DEFAULT_N_CALIBRATION",
    "DEFAULT_N_UNIT",
    "DEFAULT_PROCESSES",
    "DEFAULT_SEED",
    "Progress",
    "ScreenedUnits",
    "ThresholdDistribution",
    "draw_valves",
    "fast_threshold",
    "screened_valves",
    "threshold_distribution",
]

FloatArray = npt.NDArray[np.float64]

DEFAULT_N_CALIBRATION = 64
"""Calibration draws of a type's threshold distribution (rows)."""

DEFAULT_N_UNIT = 16
"""Unit-to-unit draws per calibration draw (columns)."""

DEFAULT_SEED = 10
"""Seed of the scrambled Sobol points (the distribution is reproducible)."""

DEFAULT_PROCESSES = 2
"""Worker processes of :func:`threshold_distribution` (the machine's two cores)."""

_FORMAT = "valve-life threshold distribution 2"
_FORMATS = ("valve-life threshold distribution 1", _FORMAT)  # 1: unscreened
_ROUNDS = 6  # candidate rounds of n_unit units per calibration row, at most
_YIELD_ROUNDS = 2  # rounds screened for every row (the yield's sample)
_SCAN = 1.0 * MICROMETRE
_SCAN_MAX = 3.0 * MICROMETRE
_SCAN_FINE = 0.25 * MICROMETRE  # the point search's regulation-time scan
_NEAR_INSTALL = 2.0 * MICROMETRE
_RATE_NEAR_INSTALL = 0.05 / MICROMETRE
_RATE = {
    "steady_state_error": 0.035 / MICROMETRE,
    "overshoot": 0.02 / MICROMETRE,
    "regulation_time": 0.01 / MICROMETRE,
}
_XTOL = 0.01 * MICROMETRE
_BEYOND = 0.2 * MICROMETRE  # step past the steady-state error's chord crossing
_PARALLEL_FROM = 256  # draws; fewer run in the calling process
_CHUNK = 16  # draws a worker takes at a time
_POINTS = 401  # 0.5 ms output spacing of the 0.2 s pulse
_RTOL = 1e-4
_SCREENING, _DRAWS = "acceptance_screening", "threshold_draws"  # progress stages


@dataclass(frozen=True, slots=True, eq=False)
class ThresholdDistribution:
    """Eq 24 threshold clearance over calibration and unit-to-unit uncertainty.

    Attributes
    ----------
    nominal : float
        Point eq 24 threshold (61.02e-6 on ``nfpsv-paper``). [m]
    draws : ndarray, shape (n_calibration, n_unit)
        Thresholds; a row shares one calibration draw, its columns are unit draws.
        Each row is sorted ascending and rows are ordered by their median, so that
        :meth:`sample` is monotone in each uniform. [m]
    governing : tuple of str
        Governing criterion of each draw (one of
        :data:`engine.threshold.CRITERIA`, or ``"fixed"``), row-major in the order
        of ``draws``; empty when not recorded.
    deviations : ndarray, shape (n_calibration, n_unit, n_parameter) or None
        Each draw's relative unit deviations of the toleranced ``parameters``
        (the unit's factor minus 1, on its calibration draw), in the order of
        ``draws``; None when not recorded (a fixed threshold, or an old table). [1]
    parameters : tuple of str
        The toleranced parameters of ``deviations``.
    acceptance_yield : float or None
        Share of the units built within tolerance that pass the type's
        acceptance test (:mod:`engine.acceptance`); None when nothing is tested. [1]
    screened : int
        Candidate units whose share passing is ``acceptance_yield``. [1]
    rows_dropped : int
        Calibration draws left out because too few of their units pass. [1]

    Raises
    ------
    InputRangeError
        If ``draws`` is not a non-empty 2-D array of finite positive clearances,
        ``nominal`` is not finite and positive, or ``governing`` does not match.
    """

    nominal: float
    draws: FloatArray
    governing: tuple[str, ...] = ()
    deviations: FloatArray | None = None
    parameters: tuple[str, ...] = ()
    acceptance_yield: float | None = None
    screened: int = 0
    rows_dropped: int = 0

    def __post_init__(self) -> None:
        arr = np.array(self.draws, dtype=float)
        if arr.ndim != 2 or arr.size == 0 or not np.all(np.isfinite(arr)):
            raise InputRangeError("draws", self.draws, "a non-empty 2-D array [m]")
        if np.any(arr <= 0.0):
            raise InputRangeError("draws", self.draws, "clearances > 0 m")
        nominal = self.nominal
        ok = isinstance(nominal, int | float | np.floating) and not isinstance(
            nominal, bool
        )
        if not ok or not (math.isfinite(nominal) and nominal > 0.0):
            raise InputRangeError("nominal", nominal, "a clearance > 0 m")
        gov = tuple(str(g) for g in self.governing)
        if gov and len(gov) != arr.size:
            raise InputRangeError(
                "governing", len(gov), f"one name per draw ({arr.size}) or none"
            )
        arr.setflags(write=False)
        object.__setattr__(self, "draws", arr)
        object.__setattr__(self, "nominal", float(nominal))
        object.__setattr__(self, "governing", gov)
        if self.deviations is not None:
            dev = np.array(self.deviations, dtype=float)
            names = tuple(str(p) for p in self.parameters)
            if dev.shape != (*arr.shape, len(names)) or not np.all(np.isfinite(dev)):
                raise InputRangeError(
                    "deviations",
                    dev.shape,
                    f"finite, one row of {len(names)} per draw {arr.shape}",
                )
            dev.setflags(write=False)
            object.__setattr__(self, "deviations", dev)
            object.__setattr__(self, "parameters", names)
        y = self.acceptance_yield
        if y is not None and not (math.isfinite(y) and 0.0 < y <= 1.0):
            raise InputRangeError("acceptance_yield", y, "a share 0 < yield <= 1")

    def quantile(self, q: npt.ArrayLike) -> FloatArray:
        """Compute quantiles of all draws pooled.

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1]. [1]

        Returns
        -------
        ndarray
            Threshold quantiles (linear interpolation between order statistics),
            the shape of ``q``. [m]

        Raises
        ------
        InputRangeError
            If a probability is outside [0, 1].
        """
        qq = np.asarray(q, dtype=float)
        if not np.all((qq >= 0.0) & (qq <= 1.0)):
            raise InputRangeError("q", q, "probabilities 0 <= q <= 1")
        return np.asarray(np.quantile(self.draws.ravel(), qq), dtype=float)

    def sample(self, u_calibration: npt.ArrayLike, u_unit: npt.ArrayLike) -> FloatArray:
        """Pick thresholds from uniforms, inverse-CDF style.

        Parameters
        ----------
        u_calibration : array_like
            Uniforms in [0, 1) choosing the calibration draw (row
            ``floor(u * n_calibration)``); one value per type in a Monte Carlo run
            that keeps the calibration shared. [1]
        u_unit : array_like
            Uniforms in [0, 1) read through the row's empirical inverse CDF
            (linear between its order statistics); broadcast against
            ``u_calibration``. [1]

        Returns
        -------
        ndarray
            Thresholds, the broadcast shape. [m]

        Raises
        ------
        InputRangeError
            If a uniform is outside [0, 1].
        """
        uc = np.asarray(u_calibration, dtype=float)
        uu = np.asarray(u_unit, dtype=float)
        for name, u in (("u_calibration", uc), ("u_unit", uu)):
            if not np.all((u >= 0.0) & (u <= 1.0)):
                raise InputRangeError(name, u, "uniforms 0 <= u < 1")
        uc, uu = np.broadcast_arrays(uc, uu)
        n_cal, n_unit = self.draws.shape
        row = np.minimum((uc * n_cal).astype(np.int64), n_cal - 1)
        pos = uu * (n_unit - 1)
        lo = np.minimum(np.floor(pos).astype(np.int64), n_unit - 1)
        hi = np.minimum(lo + 1, n_unit - 1)
        frac = pos - lo
        d = self.draws
        return np.asarray(
            d[row, lo] + frac * (d[row, hi] - d[row, lo]), dtype=np.float64
        )

    def governing_shares(self) -> dict[str, float]:
        """Share of the draws each criterion governs.

        Returns
        -------
        dict of str to float
            Criterion name to its share of the draws (sums to 1; empty when
            ``governing`` is). [1]
        """
        if not self.governing:
            return {}
        n = len(self.governing)
        names = sorted(set(self.governing))
        return {g: sum(1 for x in self.governing if x == g) / n for g in names}

    def to_dict(self) -> dict[str, object]:
        """Convert to JSON-able data, for storing on the type row.

        Returns
        -------
        dict
            ``format``, ``nominal_m``, ``draws_m`` (list of rows),
            ``governing``, the screening's ``acceptance_yield``, ``screened``
            and ``rows_dropped``, and ``deviations`` with their ``parameters``
            when recorded.
        """
        out: dict[str, object] = {
            "format": _FORMAT,
            "nominal_m": self.nominal,
            "draws_m": [[float(v) for v in row] for row in self.draws],
            "governing": list(self.governing),
            "acceptance_yield": self.acceptance_yield,
            "screened": self.screened,
            "rows_dropped": self.rows_dropped,
        }
        if self.deviations is not None:
            # 7 digits: far below the tolerances' 1e-2 (and the file's size)
            out["deviations"] = np.round(self.deviations, 7).tolist()
            out["parameters"] = list(self.parameters)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> ThresholdDistribution:
        """Rebuild a distribution from :meth:`to_dict`'s data.

        Parameters
        ----------
        data : mapping
            As returned by :meth:`to_dict`.

        Returns
        -------
        ThresholdDistribution
            The distribution.

        Raises
        ------
        InputRangeError
            If the data is not of this format or malformed.
        """
        if not isinstance(data, Mapping) or data.get("format") not in _FORMATS:
            raise InputRangeError("data", type(data).__name__, f"format {_FORMAT!r}")
        nominal = data.get("nominal_m")
        draws = data.get("draws_m")
        governing = data.get("governing", [])
        if not isinstance(nominal, int | float) or not isinstance(draws, list):
            raise InputRangeError("data", "nominal_m/draws_m", "a number and rows")
        if not isinstance(governing, list):
            raise InputRangeError("governing", governing, "a list of names")
        try:
            arr = np.array(draws, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputRangeError("draws_m", "rows", "rows of numbers") from exc
        dev = data.get("deviations")
        params = data.get("parameters", [])
        y = data.get("acceptance_yield")
        screened, dropped = data.get("screened", 0), data.get("rows_dropped", 0)
        if not (
            isinstance(params, list)
            and isinstance(screened, int)
            and isinstance(dropped, int)
        ):
            raise InputRangeError("data", "parameters/screened", "a list and counts")
        if y is not None and not isinstance(y, int | float):
            raise InputRangeError("acceptance_yield", y, "a share or null")
        try:
            deviations = None if dev is None else np.array(dev, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputRangeError("deviations", "rows", "rows of numbers") from exc
        return cls(
            float(nominal),
            arr,
            tuple(str(g) for g in governing),
            deviations,
            tuple(str(p) for p in params),
            None if y is None else float(y),
            screened,
            dropped,
        )


# --------------------------------------------------------------------------------------
# Draws of the parameters
# --------------------------------------------------------------------------------------


def _sobol(d: int, n: int, seed: np.random.SeedSequence) -> FloatArray:
    with warnings.catch_warnings():
        # a count that is not a power of 2 loses Sobol's balance, not its validity
        warnings.simplefilter("ignore", UserWarning)
        gen = qmc.Sobol(d, scramble=True, seed=np.random.default_rng(seed))
        return np.asarray(gen.random(n), dtype=float)


def _get(valve: ValveType, dotted: str) -> float:
    component, attr = dotted.split(".", 1)
    return float(getattr(getattr(valve, component), attr))


def _with(valve: ValveType, values: Mapping[str, float]) -> ValveType:
    groups: dict[str, dict[str, float]] = {}
    for key, v in values.items():
        component, attr = key.split(".", 1)
        rng = PARAMETER_RANGES.get(key)
        if rng is not None and not rng.contains(v):
            v = min(max(v, rng.low * (1 + 1e-9) if rng.low_open else rng.low), rng.high)
        groups.setdefault(component, {})[attr] = v
    out = valve
    for component, attrs in groups.items():
        out = dataclasses.replace(
            out, **{component: dataclasses.replace(getattr(out, component), **attrs)}
        )
    return out


def _check_processes(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 1 <= n <= 64:
        raise InputRangeError("processes", n, "an integer 1 to 64")
    return int(n)


def _check_count(name: str, n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 1 <= n:
        raise InputRangeError(name, n, "an integer >= 1")
    if n > 4096:
        raise InputRangeError(name, n, "an integer <= 4096")
    return int(n)


def draw_valves(
    valve: ValveType,
    n_calibration: int = DEFAULT_N_CALIBRATION,
    n_unit: int = DEFAULT_N_UNIT,
    seed: int = DEFAULT_SEED,
) -> list[list[ValveType]]:
    """Draw the parameter sets of the threshold distribution (parts a and b).

    Parameters
    ----------
    valve : ValveType
        The type (its values are the calibration's expansion point, its
        ``tolerances`` the unit-to-unit tolerances).
    n_calibration : int, optional
        Calibration draws (rows), 1-4096.
    n_unit : int, optional
        Unit draws per calibration draw (columns), 1-4096.
    seed : int, optional
        Seed of the scrambled Sobol points.

    Returns
    -------
    list of list of ValveType
        ``n_calibration`` rows of ``n_unit`` parameter sets, unsorted (the order of
        :func:`threshold_distribution` before it sorts).

    Raises
    ------
    InputRangeError
        On bad counts.

    Notes
    -----
    Calibration: :math:`\\ln\\theta = \\ln\\theta_0 + L z`, :math:`LL^T` the
    Laplace covariance of :func:`engine.calibration.parameter_covariance`,
    :math:`z` standard normal from scrambled Sobol points. Unit to unit: each
    toleranced parameter times :math:`1 + r(2u - 1)` (uniform) or
    :math:`1 + (r/2)\\Phi^{-1}(u)` clipped at ±3 sigma (normal), with the
    type's relative tolerance :math:`r`. Values are clipped to
    :data:`engine.parameters.PARAMETER_RANGES`.
    """
    n_cal = _check_count("n_calibration", n_calibration)
    n_u = _check_count("n_unit", n_unit)
    cals = _calibration_draws(valve, n_cal, seed)
    factors = _unit_factors(valve, n_cal * n_u, seed)
    names = valve.tolerances.parameters
    return [
        [_unit(cals[i], names, factors[i * n_u + j]) for j in range(n_u)]
        for i in range(n_cal)
    ]


def _calibration_draws(valve: ValveType, n_cal: int, seed: int) -> list[ValveType]:
    """The type at each calibration draw (part a)."""
    ss_cal, _ss_unit = np.random.SeedSequence(int(seed)).spawn(2)
    cov = parameter_covariance(valve)
    chol = np.linalg.cholesky(cov.covariance)
    names_cal = cov.parameters
    z = norm.ppf(np.clip(_sobol(len(names_cal), n_cal, ss_cal), 1e-12, 1 - 1e-12))
    log_cal = np.log(cov.values)[None, :] + z @ chol.T
    return [
        _with(
            valve,
            {n: float(math.exp(v)) for n, v in zip(names_cal, log_cal[i], strict=True)},
        )
        for i in range(n_cal)
    ]


def _unit_factors(valve: ValveType, n_points: int, seed: int) -> FloatArray:
    """The unit-to-unit stream (part b): the first ``n_points`` scrambled Sobol
    points as factors of the toleranced parameters, points x parameters."""
    _ss_cal, ss_unit = np.random.SeedSequence(int(seed)).spawn(2)
    tol = valve.tolerances
    if not tol.parameters:
        return np.ones((n_points, 0))
    u = _sobol(len(tol.parameters), n_points, ss_unit)
    if tol.shape == "uniform":
        out: FloatArray = 1.0 + tol.relative * (2.0 * u - 1.0)
        return out
    zz = np.clip(norm.ppf(np.clip(u, 1e-12, 1 - 1e-12)), -3.0, 3.0)
    out = 1.0 + 0.5 * tol.relative * zz
    return out


def _unit(cal: ValveType, names: tuple[str, ...], factors: FloatArray) -> ValveType:
    """The unit of a calibration draw with its factors on ``names``."""
    return _with(
        cal,
        {n: _get(cal, n) * float(f) for n, f in zip(names, factors, strict=True)},
    )


# --------------------------------------------------------------------------------------
# One draw's threshold
# --------------------------------------------------------------------------------------


def _last_exit(t: FloatArray, y: FloatArray, centre: float, half: float) -> float:
    out = np.abs(y - centre) > half
    if not out.any():
        return float(t[0])
    k = int(len(out) - 1 - np.argmax(out[::-1]))
    if k == len(out) - 1:
        return float(t[k])
    d0 = abs(y[k] - centre) - half
    d1 = abs(y[k + 1] - centre) - half
    frac = d0 / (d0 - d1) if d0 != d1 else 0.0
    return float(t[k] + frac * (t[k + 1] - t[k]))


def fast_threshold(
    valve: ValveType, criteria: FailureCriteria | None = None
) -> tuple[float, str]:
    """Compute one valve's eq 24 threshold from continuous criterion margins.

    Parameters
    ----------
    valve : ValveType
        Valve parameters (a fixed ``wear.failure_threshold`` is returned as is).
    criteria : FailureCriteria, optional
        Limits of eq 24 (default 2, 25 %, 20 %).

    Returns
    -------
    tuple of (float, str)
        Threshold clearance [m] and governing criterion (one of
        :data:`engine.threshold.CRITERIA`, or ``"fixed"``); the largest allowed
        clearance and ``"none"`` if no criterion fails up to it.

    Raises
    ------
    IntegrationError
        If a simulation fails.

    Notes
    -----
    The 0.2 s, 60 mA pulse at rtol = atol = 1e-4 with 0.5 ms output; margins (a
    failure where positive), with :math:`P_f` the pressure at the end of the
    pulse, :math:`\\Delta = P_f - P_b(0)` and :math:`T_\\alpha = \\alpha_s
    T_{reg}(x_{d0}')`:

    .. math::

       m_E = \\frac{P_{des} - P_f}{P_{des}} - \\gamma_E, \\quad
       m_\\sigma = \\frac{\\max P_b - P_f}{\\Delta} - \\beta_\\sigma, \\quad
       m_s = \\max_{t > T_\\alpha} \\frac{|P_b(t) - P_f|}{\\Delta} - 0.05.

    :math:`m_s > 0` exactly when the regulation time exceeds :math:`T_\\alpha`.
    The scan is 1-3 µm (for :math:`m_E`, up to 0.2 µm past its chord's
    crossing), 0.25-1 µm while :math:`m_s` is near zero, with a parabola test
    between scan points, then Brent's method to 0.01 µm (module
    docstring). The check against the direct search of
    :func:`engine.threshold.failure_threshold` is ``bench/threshold.py``.
    """
    crit = FailureCriteria() if criteria is None else criteria
    fixed = valve.wear.failure_threshold
    if fixed is not None:
        return float(fixed), "fixed"
    x_init = valve.pilot.initial_clearance
    x_max = MAX_CLEARANCE_FACTOR * x_init
    p_des = valve.supply.rated_pressure
    command = CurrentCommand.square_wave(valve.supply.rated_current, 0.2)

    # per-nozzle erosion: the criteria on the two-gap state of the wear path
    path = wear_path(valve)
    if path is not None:
        x_max = path[1]

    def run(x: float) -> tuple[FloatArray, FloatArray]:
        where = x if path is None else path[0](x)
        res = simulate(
            valve, command, 0.2, clearance=where, points=_POINTS, rtol=_RTOL, atol=_RTOL
        )
        return res.t, res.brake_pressure

    t, p = run(x_init)
    step0 = float(p[-1] - p[0])
    if step0 <= 0.0:
        return x_init, "steady_state_error"
    reg_limit = crit.regulation_time_factor * _last_exit(
        t, p, float(p[-1]), 0.05 * step0
    )
    late = t > reg_limit
    cache: dict[float, dict[str, float]] = {}

    def margins(x: float) -> dict[str, float]:
        if x in cache:
            return cache[x]
        _, pp = (t, p) if x == x_init else run(x)
        pf = float(pp[-1])
        step = pf - float(pp[0])
        sse = (p_des - pf) / p_des - crit.steady_state_error
        if step > 0.0:
            over = max(0.0, (_peak(pp) - pf) / step) - crit.overshoot
            excursion = abs(float(np.interp(reg_limit, t, pp)) - pf)
            if late.any():
                excursion = max(excursion, _peak(np.abs(pp[late] - pf)))
            reg = excursion / step - 0.05
        else:
            over = reg = 1.0
        out = {
            "regulation_time": reg,
            "overshoot": over,
            "steady_state_error": sse,
        }
        cache[x] = out
        return out

    def refine(a: float, b: float) -> tuple[float, str]:
        best = (b, "")
        mb = margins(b)
        for name in CRITERIA:
            if mb[name] > 0.0 >= margins(a)[name]:

                def f(x: float, name: str = name) -> float:
                    return margins(x)[name]

                root = float(brentq(f, a, b, xtol=_XTOL))
                x = root if f(root) > 0.0 else min(root + _XTOL, b)
                if not best[1] or x < best[0]:
                    best = (x, name)
        return best if best[1] else (b, max(CRITERIA, key=lambda c: mb[c]))

    m0 = margins(x_init)
    failing = [c for c in CRITERIA if m0[c] > 0.0]
    if failing:
        return x_init, max(failing, key=lambda c: m0[c])
    xs = [x_init]
    while xs[-1] < x_max:
        # the step may grow while every margin is far below zero: no margin
        # rises faster than _RATE per metre (2x the largest slope seen)
        m = margins(xs[-1])
        room = min(-m[c] / _RATE[c] for c in CRITERIA if c != "steady_state_error")
        # the steady-state error margin rises smoothly: past its crossing is no
        # harm (the step brackets it), so it may step to just beyond where the
        # chord through the last two points says it crosses
        sse = "steady_state_error"
        room_sse = -m[sse] / _RATE[sse]
        if len(xs) >= 2:
            slope = (m[sse] - margins(xs[-2])[sse]) / (xs[-1] - xs[-2])
            if slope > 0.0:
                room_sse = max(room_sse, -m[sse] / slope + _BEYOND)
        h = min(max(min(room, room_sse), _SCAN), _SCAN_MAX)
        # a regulation-time margin that may reach zero within the step: step no
        # further than it can rise, down to the point search's 0.25 um scan (its
        # windows can be narrower than 1 um, e.g. just above the install
        # clearance when the new valve's regulation time is at a jump)
        near = xs[-1] < x_init + _NEAR_INSTALL
        rate_reg = _RATE_NEAR_INSTALL if near else _RATE["regulation_time"]
        room_reg = -m["regulation_time"] / rate_reg
        if room_reg < h:
            h = max(room_reg, _SCAN_FINE)
        b = min(xs[-1] + h, x_max)
        a = xs[-1]
        xs.append(b)
        if any(margins(b)[c] > 0.0 for c in CRITERIA):
            return refine(a, b)
        if len(xs) >= 3:
            hidden = _hidden_peak(xs[-3], a, b, margins)
            if hidden is not None:
                return refine(xs[-3], hidden)
    return x_max, "none"


def _peak(y: FloatArray) -> float:
    """Largest value of a sampled smooth curve, refined by a parabola at its top."""
    k = int(np.argmax(y))
    top = float(y[k])
    if 0 < k < len(y) - 1:
        ya, yb, yc = float(y[k - 1]), top, float(y[k + 1])
        curv = ya - 2.0 * yb + yc
        if curv < 0.0:
            top = yb - (ya - yc) ** 2 / (8.0 * curv)
    return top


def _hidden_peak(
    a: float, b: float, c: float, margins: Callable[[float], dict[str, float]]
) -> float | None:
    """A clearance in (a, c) where a margin peaking between scan points is > 0."""
    ma, mb, mc = margins(a), margins(b), margins(c)
    h1, h2 = b - a, c - b
    for name in CRITERIA:
        ya, yb, yc = ma[name], mb[name], mc[name]
        if not (yb > ya and yb > yc):
            continue
        # the parabola through the three points: slopes of the two chords,
        # then its vertex and top
        s1, s2 = (yb - ya) / h1, (yc - yb) / h2
        curv = (s2 - s1) / (h1 + h2)  # half the second derivative
        if curv >= 0.0:
            continue
        slope_b = s1 + curv * h1  # derivative at b
        shift = -slope_b / (2.0 * curv)
        peak = yb - slope_b * slope_b / (4.0 * curv)
        if peak > 0.0 and -h1 < shift < h2:
            x = b + shift
            if margins(x)[name] > 0.0:
                return x
    return None


# --------------------------------------------------------------------------------------
# The distribution
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class ScreenedUnits:
    """The units of a threshold distribution that pass the acceptance test.

    Attributes
    ----------
    rows : list of list of ValveType
        Per kept calibration draw, its first ``n_unit`` candidate units that
        pass, in candidate order.
    deviations : list of ndarray
        Per kept row, the units' relative deviations (factor minus 1), units x
        toleranced parameters. [1]
    kept : tuple of int
        Index of each kept calibration draw.
    acceptance_yield : float or None
        Share passing of the candidates screened for every row (the first two
        rounds); None when the type tests nothing. [1]
    screened : int
        Those candidates. [1]
    """

    rows: list[list[ValveType]]
    deviations: list[FloatArray]
    kept: tuple[int, ...]
    acceptance_yield: float | None
    screened: int


Progress = Callable[[str, int, int], None]
"""A progress report ``(stage, done, total)``.

The stage is ``"acceptance_screening"`` (candidate units screened of those to
screen so far) or ``"threshold_draws"``.
"""


def _map(
    fn: Callable[[Any], Any],
    items: list[Any],
    pool: Any,
    progress: Callable[[int], None] | None = None,
) -> list[Any]:
    """``map`` in draw order, in a process pool when one is given; ``progress``
    gets the count done after every ``_CHUNK`` items and at the end."""
    if pool is None or len(items) < _PARALLEL_FROM // 2:
        results = map(fn, items)
    else:
        results = pool.map(fn, items, chunksize=_CHUNK)
    out = []
    for value in results:
        out.append(value)
        if progress is not None and (len(out) % _CHUNK == 0 or len(out) == len(items)):
            progress(len(out))
    return out


def screened_valves(
    valve: ValveType,
    n_calibration: int = DEFAULT_N_CALIBRATION,
    n_unit: int = DEFAULT_N_UNIT,
    seed: int = DEFAULT_SEED,
    *,
    rows: tuple[int, ...] | None = None,
    pool: Any = None,
    progress: Progress | None = None,
) -> ScreenedUnits:
    """Draw the units of the threshold distribution that pass the acceptance test.

    Parameters
    ----------
    valve : ValveType
        The type (its ``tolerances`` and ``acceptance``).
    n_calibration, n_unit : int, optional
        Calibration draws and accepted units per draw, 1-4096.
    seed : int, optional
        Seed of the scrambled Sobol points.
    rows : tuple of int or None, optional
        Only these calibration draws (default all; each row's units do not
        depend on which others are drawn).
    pool : Executor or None, optional
        A process pool for the screening (None: in this process).
    progress : callable or None, optional
        Called ``("acceptance_screening", done, total)`` as candidates are
        screened (``total`` grows when a round is added for rows still short).

    Returns
    -------
    ScreenedUnits
        The accepted units, their deviations, the kept rows and the yield.

    Notes
    -----
    Rejection sampling on the unit-to-unit Sobol stream, deterministic: the
    candidates of calibration row :math:`i` come in rounds of ``n_unit``, round
    :math:`r`'s slot :math:`j` the stream's point :math:`r N n_u + i n_u + j`
    (:math:`N` rows), so round 0 is :func:`draw_valves`' draw. Every row's first
    two rounds are screened (their share passing is the yield), then further
    rounds, up to 6, for the rows still short; a row keeps its first ``n_unit``
    passing candidates in stream order, and a row that has fewer after 6 rounds
    (a calibration draw under which less than a sixth of the units pass) is
    left out. A type that tests nothing keeps round 0 whole.
    """
    n_cal = _check_count("n_calibration", n_calibration)
    n_u = _check_count("n_unit", n_unit)
    which = tuple(range(n_cal)) if rows is None else tuple(int(r) for r in rows)
    test = valve.acceptance
    rounds = _ROUNDS if test.tested else 1
    cals = _calibration_draws(valve, n_cal, seed)
    factors = _unit_factors(valve, n_cal * n_u * rounds, seed)
    names = valve.tolerances.parameters

    def point(i: int, r: int, j: int) -> int:
        return r * n_cal * n_u + i * n_u + j

    if not test.tested:
        picked = {i: [point(i, 0, j) for j in range(n_u)] for i in which}
        return ScreenedUnits(
            [[_unit(cals[i], names, factors[k]) for k in picked[i]] for i in which],
            [factors[picked[i]] - 1.0 for i in which],
            which,
            None,
            0,
        )
    limits = acceptance_limits(valve)
    passed: dict[int, list[int]] = {i: [] for i in which}
    done = [0]  # candidates screened before this batch

    def run(batch: list[tuple[int, int]]) -> None:
        jobs = [(_unit(cals[i], names, factors[k]), limits) for i, k in batch]
        base, total = done[0], done[0] + len(batch)
        tick = (
            None
            if progress is None
            else lambda n: progress(_SCREENING, base + n, total)
        )
        for (i, k), ok in zip(batch, _map(screen, jobs, pool, tick), strict=True):
            if ok:
                passed[i].append(k)
        done[0] = total

    first = [(i, point(i, r, j)) for i in which for r in range(2) for j in range(n_u)]
    run(first)
    screened = len(first)
    total_passed = sum(len(v) for v in passed.values())
    for r in range(_YIELD_ROUNDS, rounds):
        short = [i for i in which if len(passed[i]) < n_u]
        if not short:
            break
        run([(i, point(i, r, j)) for i in short for j in range(n_u)])
    kept = tuple(i for i in which if len(passed[i]) >= n_u)
    if not kept:
        raise InputRangeError(
            "acceptance",
            f"{total_passed} of {screened} units pass",
            "an acceptance test that a sixth of the units within tolerance pass",
        )
    for i in kept:
        passed[i] = sorted(passed[i])[:n_u]  # stream order
    return ScreenedUnits(
        [[_unit(cals[i], names, factors[k]) for k in passed[i]] for i in kept],
        [factors[passed[i]] - 1.0 for i in kept],
        kept,
        total_passed / screened if screened else None,
        screened,
    )


def threshold_distribution(
    valve: ValveType,
    *,
    n_calibration: int = DEFAULT_N_CALIBRATION,
    n_unit: int = DEFAULT_N_UNIT,
    seed: int = DEFAULT_SEED,
    processes: int = DEFAULT_PROCESSES,
    progress: Progress | None = None,
) -> ThresholdDistribution:
    """Compute a type's eq 24 threshold distribution (model.md section 7).

    Parameters
    ----------
    valve : ValveType
        The type.
    n_calibration : int, optional
        Calibration draws (rows), 1-4096 (default 64).
    n_unit : int, optional
        Unit-to-unit draws per calibration draw (columns), 1-4096 (default 16).
    seed : int, optional
        Seed of the scrambled Sobol points.
    processes : int, optional
        Worker processes sharing the draws' searches, 1-64 (default 2; one
        process below 256 draws, where starting workers costs more than it
        saves). The result does not depend on it.
    progress : callable or None, optional
        Called ``(stage, done, total)`` as the work advances (:data:`Progress`):
        the acceptance screening's candidates, then the threshold draws.

    Returns
    -------
    ThresholdDistribution
        Nominal threshold and the ``n_calibration x n_unit`` draws.

    Raises
    ------
    InputRangeError
        On bad counts or a bad ``processes``, or if the nominal threshold cannot
        be computed.
    IntegrationError
        If a simulation fails.

    Notes
    -----
    The draws are :func:`draw_valves`; each threshold is :func:`fast_threshold`.
    A type with a fixed threshold (``wear.failure_threshold``) has every draw at
    that value. At the defaults (64 calibration rows of 16 units: the
    calibration part, the larger source of sampling error in pooled quantiles,
    gets more draws; the first 32 rows are a 32-row table's), about 12
    simulations of 2-3 ms per draw: 1024 draws in 25-45 s of CPU, shared by two
    processes (``bench/threshold.py``).
    """
    nominal = cached_failure_threshold(valve).clearance
    n_cal = _check_count("n_calibration", n_calibration)
    n_u = _check_count("n_unit", n_unit)
    if valve.wear.failure_threshold is not None:
        return ThresholdDistribution(
            nominal, np.full((n_cal, n_u), nominal), ("fixed",) * (n_cal * n_u)
        )
    jobs = _check_processes(processes)
    if jobs > 1 and n_cal * n_u >= _PARALLEL_FROM:
        # each draw's screening and search is a pure function of its
        # parameters: the same values in any process, in draw order (pool.map
        # keeps it)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(jobs, mp_context=ctx) as pool:
            units = screened_valves(
                valve, n_cal, n_u, seed, pool=pool, progress=progress
            )
            flat = [v for row in units.rows for v in row]
            found = _map(fast_threshold, flat, pool, _draws(progress, len(flat)))
    else:
        units = screened_valves(valve, n_cal, n_u, seed, progress=progress)
        flat = [v for row in units.rows for v in row]
        found = _map(fast_threshold, flat, None, _draws(progress, len(flat)))
    n_kept = len(units.kept)
    values = np.empty((n_kept, n_u))
    devs = np.empty((n_kept, n_u, len(valve.tolerances.parameters)))
    names: list[list[str]] = []
    for i in range(n_kept):
        got = found[i * n_u : (i + 1) * n_u]
        order = sorted(range(n_u), key=lambda j: got[j][0])
        values[i] = [got[j][0] for j in order]
        devs[i] = units.deviations[i][order]
        names.append([got[j][1] for j in order])
    order_rows = np.argsort(np.median(values, axis=1), kind="stable")
    values = values[order_rows]
    governing = tuple(g for i in order_rows for g in names[i])
    return ThresholdDistribution(
        nominal,
        values,
        governing,
        devs[order_rows],
        tuple(valve.tolerances.parameters),
        units.acceptance_yield,
        units.screened,
        n_cal - n_kept,
    )


def _draws(progress: Progress | None, total: int) -> Callable[[int], None] | None:
    """The threshold draws' report to ``progress`` (None without one)."""
    if progress is None:
        return None
    progress(_DRAWS, 0, total)
    return lambda done: progress(_DRAWS, done, total)
