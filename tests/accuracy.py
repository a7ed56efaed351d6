"""Tolerances of results that pass through the integrator or a search.

A result of an ODE solution, a root search or a threshold search agrees between
two machines only as far as the method is accurate: numpy and OpenBLAS pick
their kernels by CPU, the last bits move, and the step-size control can amplify
that up to the integrator's global error. A test that compares such a result
with one computed elsewhere (a shipped table, a number from the paper or the
docs) or by another path allows the method's error, never one machine's bits.

How each figure was taken: ``OMP_NUM_THREADS=1 .venv/bin/python bench/accuracy.py``
recomputes every shipped per-type table with every simulation at a hundredth of
its rtol and atol (rtol bounds only the local error of a step; the difference to
that run estimates the global error ``e`` of the shipped one), and once more on
the other kernels (``scripts/test-other-kernels``'s environment), whose
difference stayed within ``2 e`` everywhere. Two runs each within ``e`` of the
truth differ by up to ``2 e``; the tolerance is ``3 e`` rounded up to 1, 2 or 5
(the figure ``e`` of each, largest over the presets, is in its comment).
``tests/engine/test_accuracy.py`` measures the cheap ones again, so a change of
integrator that loses accuracy fails there rather than here and there.

A search is good to its bracket: the eq 24 point search
(``engine.threshold.failure_threshold``) bisects to 0.05 µm and answers the
bracket's upper end, so two runs whose brackets hold the same crossing differ by
less than that.
"""

from __future__ import annotations

DYNAMIC_RATE_REL = 1e-5
"""Level-6 dynamic erosion rate (eq 16 over the 0.2 s step), ``rate6``:
e = 3.1e-6 (nfpsv-steel as refitted with the spool-feedback stiffness; 8.2e-7
before)."""

RATE_TABLE_REL = 1e-4
"""Erosion-rate table over clearance (``engine.erosion.dynamic_rate_table``):
e = 1.9e-5."""

DEPTH_REL = 2e-5
"""Per-nozzle depth per flight cycle :math:`k_1, k_2`
(``engine.duty.nozzle_depth_per_cycle``, the duty table's nodes): e = 3.6e-6."""

PULSE_PRESSURE_REL = 5e-4
"""Brake pressure at the end of the eq 24 pulse at the threshold: e = 9.5e-5."""

REGULATION_TIME_REL = 5e-4
"""Regulation time of the pulse response (eq 24's regulation-time limit is twice
the new valve's): e = 1.3e-4."""

SEARCH_UM = 0.05
"""The eq 24 point search's bisection bracket [µm] (threshold clearance, each
criterion's clearance): measured difference at rtol/100 0.038 µm at most."""

FAST_SEARCH_UM = 0.2
"""One draw's threshold by ``engine.threshold_distribution.fast_threshold`` [µm]:
Brent's method to 0.01 µm on margins that carry the integrator's error, which
moves the crossing where the regulation-time margin jumps: e = 0.055 µm."""

MEASUREMENT_REL = {
    "rise_time_ms": 1e-2,  # e = 1.7e-3 (0.05 ms)
    "fall_time_ms": 5e-3,  # e = 6.9e-4 (0.03 ms)
    "brake_pressure_mpa": 2e-5,  # e = 5.7e-6
    "dead_zone_ma": 2e-5,  # e = 3.8e-6
    "quiescent_flow_lpm": 5e-9,  # e = 1.2e-9
}
"""Measurement models' observables (``engine.measurements``), by kind."""
