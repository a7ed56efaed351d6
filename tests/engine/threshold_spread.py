"""A threshold distribution built from a nominal value +- a spread, for the tests.

It has the interface of :class:`engine.threshold_distribution.ThresholdDistribution`
that the Monte Carlo uses (``nominal`` and ``sample``): a table of thresholds,
rows sharing one calibration draw, with a regulation-time-like jump (a share of
the calibration draws governs a few µm lower), so the shape is not normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

UM = 1e-6


@dataclass(frozen=True, slots=True, eq=False)
class SpreadThreshold:
    """Thresholds ``nominal + calibration + unit`` on an (n_calibration, n_unit)
    table; ``sample`` picks the row and column of the two uniforms."""

    nominal: float
    draws: npt.NDArray[np.float64]

    def sample(
        self, u_calibration: npt.NDArray[np.float64], u_unit: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        n_cal, n_unit = self.draws.shape
        i = np.minimum((np.asarray(u_calibration) * n_cal).astype(np.intp), n_cal - 1)
        j = np.minimum((np.asarray(u_unit) * n_unit).astype(np.intp), n_unit - 1)
        out: npt.NDArray[np.float64] = self.draws[i, j]
        return out


def spread_threshold(
    nominal: float = 61.0 * UM,
    calibration_sigma: float = 2.0 * UM,
    unit_sigma: float = 2.5 * UM,
    jump: float = 5.0 * UM,
    jump_share: float = 0.2,
    n_calibration: int = 200,
    n_unit: int = 200,
    seed: int = 3,
) -> SpreadThreshold:
    """A non-normal threshold distribution around ``nominal``. [m]"""
    rng = np.random.default_rng(seed)
    cal = rng.normal(0.0, calibration_sigma, n_calibration)
    cal -= jump * (rng.uniform(size=n_calibration) < jump_share)
    unit = rng.normal(0.0, unit_sigma, (n_calibration, n_unit))
    return SpreadThreshold(nominal, nominal + cal[:, None] + unit)
