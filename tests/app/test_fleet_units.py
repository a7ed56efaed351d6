"""Fleet learning and its pictures, the pure parts: the type's fit from stored
evidence, combining a valve's stretches, a measurement mapped to clearance, the
posterior band (hand-computed cases)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.pages import fleet_plots
from app.prognosis import fleet
from app.records import population
from engine.assimilation import LOG_FACTOR_GRID, FactorEvidence
from engine.measurements import MeasurementTable, ObservableTable
from engine.population import MIN_VALVES

UM = 1e-6


def test_evidence_bytes_round_trip():
    ev = FactorEvidence.gaussian(0.3, 0.2, 3)
    back = population.evidence_from_bytes(
        population.evidence_to_bytes(ev), ev.mean, ev.sd, ev.measurements
    )
    assert back == ev
    assert len(population.evidence_to_bytes(ev)) == 8 * LOG_FACTOR_GRID.size


def test_fit_leaves_out_removals_for_cause_but_not_confirmed_failures():
    good = [FactorEvidence.gaussian(math.log(1.6), 0.1) for _ in range(MIN_VALVES)]
    biased = [FactorEvidence.gaussian(math.log(4.0), 0.1) for _ in range(3)]
    ev = good + biased
    cause = [False] * MIN_VALVES + [True] * 3
    pop = population.fit(ev, cause, [False] * len(ev))
    assert pop.valves == MIN_VALVES
    assert pop.excluded == 3
    assert pop.active
    # five valves at 1.6, shrunk towards the default 1 by a hyperprior worth 2
    assert 1.3 < pop.median < 1.6
    # the same three as confirmed failures are failure-time data: counted
    counted = population.fit(ev, cause, [False] * MIN_VALVES + [True] * 3)
    assert counted.valves == MIN_VALVES + 3
    assert counted.excluded == 0
    assert counted.median > pop.median
    # four valves: the default stays off
    assert not population.fit(good[:4], [False] * 4, [False] * 4).active


def test_combine_two_stretches_is_the_gaussian_product():
    a = FactorEvidence.gaussian(0.2, 0.3, 2)
    b = FactorEvidence.gaussian(0.6, 0.4, 1)
    c = fleet.combine([a, b])
    assert c is not None
    w = 1 / 0.3**2 + 1 / 0.4**2
    assert c.mean == pytest.approx((0.2 / 0.3**2 + 0.6 / 0.4**2) / w, abs=2e-3)
    assert c.sd == pytest.approx(1 / math.sqrt(w), rel=1e-2)
    assert c.measurements == 3
    assert max(c.log_likelihood) == 0.0
    assert fleet.combine([]) is None


def _table() -> MeasurementTable:
    x = np.arange(44.0, 77.0, 2.0) * UM
    dead = 3.2 + 0.1 * (x / UM - 50.0)  # mA, +0.1 mA per µm
    obs = ObservableTable(
        kind="dead_zone_ma",
        current_ma=None,
        supply_pressure_mpa=None,
        nominal=dead,
        units=np.vstack([dead, dead]),
        model_error=np.full(x.size, 0.3),
        residual=np.full(x.size, 0.03),
    )
    return MeasurementTable(
        valve_type="t",
        clearances=x,
        observables=(obs,),
        unit_thresholds=np.array([61e-6, 61e-6]),
        nominal_threshold=61e-6,
        rated_current_ma=60.0,
        tolerance=0.05,
        seed=1,
        unit_deviations=np.zeros((2, 10)),
    )


def test_measurement_mapped_to_clearance():
    z = 1.6448536269514722
    assert fleet_plots.measurement_clearance(None, "clearance_um", 52.0, 0.5) == (
        52.0,
        52.0 - z * 0.5,
        52.0 + z * 0.5,
    )
    # dead zone 3.7 mA = 55 µm on the nominal line; sd sqrt(0.4² + 0.3²) = 0.5
    # mA = 5 µm, so the 90 % interval is 55 ± 8.22 µm (on a 0.05 µm grid)
    got = fleet_plots.measurement_clearance(_table(), "dead_zone_ma", 3.7, 0.4)
    assert got is not None
    c, lo, hi = got
    assert c == pytest.approx(55.0, abs=0.03)
    assert lo == pytest.approx(55.0 - z * 5.0, abs=0.06)
    assert hi == pytest.approx(55.0 + z * 5.0, abs=0.06)
    # outside anything the model gives: not drawn; no table for the kind: neither
    assert (
        fleet_plots.measurement_clearance(_table(), "dead_zone_ma", 40.0, 0.1) is None
    )
    assert (
        fleet_plots.measurement_clearance(
            _table(), "brake_pressure_mpa", 10.0, 0.1, current_ma=60.0
        )
        is None
    )


def test_posterior_band_passes_through_the_reported_quantiles():
    xs = [0.0, 1000.0, 2000.0]
    ys = [50.0, 51.0, 52.0]
    band = fleet_plots.posterior_band(
        xs,
        ys,
        initial_clearance_um=50.0,
        posterior_initial_um=50.2,
        p05_um=52.4,
        p50_um=53.0,
        p95_um=53.8,
        prior="fleet",
    )
    assert band is not None
    assert band.p05_um == pytest.approx([50.2, 51.3, 52.4])
    assert band.p50_um == pytest.approx([50.2, 51.6, 53.0])
    assert band.p95_um == pytest.approx([50.2, 52.0, 53.8])
    assert band.prior == "fleet"
    flat = fleet_plots.posterior_band(
        xs,
        [50.0] * 3,
        initial_clearance_um=50.0,
        posterior_initial_um=50.0,
        p05_um=49.0,
        p50_um=50.0,
        p95_um=51.0,
        prior="default",
    )
    assert flat is None
