"""Identifiability of nfpsv-steel's fit: prints figures, asserts nothing.

The Laplace posterior (``engine.calibration.parameter_covariance`` with the
experiment targets: Table 2 with the paper's own simulation-vs-bench spread,
Fig 12, eq 24) of the seven default parameters and of the five the preset fits,
each with its distance to both search bounds in posterior standard deviations,
without and with a measured mid-range step (the model's own 25 -> 35 -> 25 mA
rise time and overshoot taken as the measurement, +-1 ms and +-2 %): what a
bench's mid-range steps would add.

Run:  OMP_NUM_THREADS=1 .venv/bin/python bench/identifiability.py
"""

from __future__ import annotations

import dataclasses
import math
import os

from engine.calibration import (
    DEFAULT_BOUNDS,
    DEFAULT_PARAMETERS,
    EXPERIMENT_TARGETS,
    STEEL_PARAMETERS,
    CalibrationTargets,
    Target,
    mid_step_metrics,
    parameter_covariance,
)
from engine.parameters import STEEL_VALVE
from engine.units import MILLISECOND, PERCENT


def report(label: str, targets: CalibrationTargets) -> None:
    """Print each parameter's posterior sd and its distance to both bounds."""
    cov = parameter_covariance(STEEL_VALVE, targets)
    print(label)
    rows = zip(cov.parameters, cov.values, cov.relative_sd, cov.data_sd, strict=True)
    for name, value, sd, data in rows:
        lo, hi = DEFAULT_BOUNDS[name]
        print(
            f"  {name:34s} {value:.6g}  posterior sd {sd:.3f} (data alone "
            f"{data:.3f})  {math.log(value / lo) / sd:5.1f} sd above the lower "
            f"bound, {math.log(hi / value) / sd:5.1f} sd below the upper"
        )
    if "torque_motor.magnetic_stiffness" in cov.parameters:
        i = cov.parameters.index("torque_motor.torque_constant")
        j = cov.parameters.index("torque_motor.magnetic_stiffness")
        print(f"  correlation K_t-K_m {cov.correlation[i, j]:.3f}")


def main() -> None:
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    rise, over = mid_step_metrics(STEEL_VALVE)
    print(
        f"nfpsv-steel mid-range step: rise {rise * 1e3:.2f} ms, overshoot "
        f"{over * 100:.3f} %"
    )
    seven = dataclasses.replace(EXPERIMENT_TARGETS, parameters=DEFAULT_PARAMETERS)
    bench = dataclasses.replace(
        seven,
        mid_step_rise_time=Target(rise, 1.0 * MILLISECOND, 1.0),
        mid_step_overshoot=Target(over, 2.0 * PERCENT, 1.0),
    )
    five = dataclasses.replace(EXPERIMENT_TARGETS, parameters=STEEL_PARAMETERS)
    report("seven parameters; Table 2, Fig 12, eq 24", seven)
    report("seven parameters; + mid-range steps (rise 1 ms, overshoot 2 %)", bench)
    report("the five fitted; Table 2, Fig 12, eq 24", five)
    report(
        "the five fitted; + mid-range steps",
        dataclasses.replace(bench, parameters=STEEL_PARAMETERS),
    )


if __name__ == "__main__":
    main()
