"""The presets' tables shipped with the package."""

from __future__ import annotations

import importlib.util
import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.prognosis import measurement_table as table_service
from app.records import type_registry
from engine import duty, parameters
from engine import threshold_distribution as td
from engine.measurements import TABLE_FORMAT, MeasurementTable, measurement_table
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MICROMETRE
from tests import accuracy

ROOT = Path(__file__).resolve().parents[2]


def _generator() -> Any:
    spec = importlib.util.spec_from_file_location(
        "generate_preset_tables", ROOT / "scripts" / "generate_preset_tables.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# Each regenerated field that passes through the integrator or a search is
# compared within that method's accuracy (tests/accuracy.py says where each figure
# comes from); every other field (parameters, nodes, names, counts) exactly. Keys:
# the field's path with list positions left out.
TOLERANCE: dict[str, tuple[float, float]] = {  # path: (relative, absolute)
    "threshold.threshold_clearance_um": (0.0, accuracy.SEARCH_UM),
    # each gap moves at most twice as far as the mean gap (k_j <= 2 x mean)
    "threshold.threshold_clearance_by_nozzle_um": (0.0, 2 * accuracy.SEARCH_UM),
    "threshold.criteria.overshoot.threshold_clearance_um": (0.0, accuracy.SEARCH_UM),
    "threshold.criteria.regulation_time.threshold_clearance_um": (
        0.0,
        accuracy.SEARCH_UM,
    ),
    "threshold.criteria.steady_state_error.threshold_clearance_um": (
        0.0,
        accuracy.SEARCH_UM,
    ),
    "threshold.criteria.regulation_time.limit": (accuracy.REGULATION_TIME_REL, 0.0),
    "threshold.brake_pressure_mpa": (accuracy.PULSE_PRESSURE_REL, 0.0),
    "rate6.rate_kg_m2_s": (accuracy.DYNAMIC_RATE_REL, 0.0),
    "rate_table.rates_kg_m2_s": (accuracy.RATE_TABLE_REL, 0.0),
    "duty_table.depth_1_m": (accuracy.DEPTH_REL, 0.0),
    "duty_table.depth_2_m": (accuracy.DEPTH_REL, 0.0),
}


def _same(a: Any, b: Any, where: str = "", field: str = "") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict), where
        assert sorted(a) == sorted(b), where
        for k in a:
            sub = f"{field}.{k}" if field else str(k)
            _same(a[k], b[k], f"{where}.{k}", sub)
    elif isinstance(a, list):
        assert isinstance(b, list), where
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]", field)
    elif isinstance(a, float) and isinstance(b, float) and field in TOLERANCE:
        rel, abs_ = TOLERANCE[field]
        assert math.isclose(a, b, rel_tol=rel, abs_tol=abs_), (
            f"{where}: regenerated {a!r}, shipped {b!r} (rel {rel:g}, abs {abs_:g})"
        )
    else:
        assert a == b, f"{where}: regenerated {a!r}, shipped {b!r} (exact)"


def test_regenerating_the_preset_tables_gives_the_shipped_file() -> None:
    # Every table but the threshold distributions and the measurement tables is
    # regenerated for every preset and compared field by field (TOLERANCE); of
    # each distribution (64 x 16 draws, ~15 s a preset) the nominal and two
    # calibration rows are recomputed and must be rows of the shipped table
    # within the fast search's accuracy, with their governing criteria; of each
    # measurement table (20 units, a minute a preset) the nominal valve and the
    # first two units are recomputed and must equal the shipped ones within the
    # integrator's accuracy. The whole file, regenerated:
    # ``scripts/generate_preset_tables.py --check``.
    gen = _generator()
    shipped = json.loads(gen.TARGET.read_text(encoding="utf-8"))
    assert shipped["model_version"] == type_registry.MODEL_VERSION, (
        "the model version changed: run scripts/generate_preset_tables.py"
    )
    assert shipped["format"] == "valve-life preset tables 1"
    assert sorted(shipped["presets"]) == sorted(parameters.PRESETS)
    for name, vt in sorted(parameters.PRESETS.items()):
        entry = shipped["presets"][name]
        assert entry["key"] == type_registry.parameter_key(vt), name
        stored = dict(entry["derived"])
        dist = ThresholdDistribution.from_dict(stored.pop(type_registry.DISTRIBUTION))
        table = MeasurementTable.from_dict(stored.pop(table_service.TABLE))
        derived = gen.build_preset(vt, distribution=False)
        _same(derived, stored, name)
        n_cal, n_unit = td.DEFAULT_N_CALIBRATION, td.DEFAULT_N_UNIT
        assert dist.draws.shape == (n_cal - dist.rows_dropped, n_unit)
        assert dist.deviations is not None
        assert dist.acceptance_yield is not None
        assert 0 < dist.acceptance_yield < 1
        assert dist.screened == 2 * n_cal * n_unit
        th = derived["threshold"]["threshold_clearance_um"]
        assert math.isclose(dist.nominal / MICROMETRE, th, abs_tol=accuracy.SEARCH_UM)
        units = td.screened_valves(
            vt, n_cal, n_unit, seed=td.DEFAULT_SEED, rows=(0, n_cal - 1)
        )
        assert units.kept, f"{name}: neither checked calibration row is kept"
        for i, row in enumerate(units.rows):
            got = sorted(td.fast_threshold(v) for v in row)
            values = np.array([g[0] for g in got])
            fast = accuracy.FAST_SEARCH_UM * MICROMETRE
            found = [
                r
                for r in range(dist.draws.shape[0])
                if np.allclose(dist.draws[r], values, rtol=0.0, atol=fast)
            ]
            assert found, f"{name}: calibration row {i} is not in the shipped table"
            names = dist.governing[found[0] * n_unit : (found[0] + 1) * n_unit]
            # two draws within the search's accuracy may swap places in the sort
            assert Counter(names) == Counter(g[1] for g in got), f"{name}: row {i}"
        assert table.n_unit == table_service.TABLE_UNITS
        assert table.format == TABLE_FORMAT
        two = measurement_table(vt, n_unit=2)
        np.testing.assert_allclose(two.clearances, table.clearances, rtol=1e-12)
        np.testing.assert_allclose(
            two.unit_deviations, table.unit_deviations[:2], rtol=1e-12
        )
        assert [(o.kind, o.current_ma) for o in two.observables] == [
            (o.kind, o.current_ma) for o in table.observables
        ], name
        for new, old in zip(two.observables, table.observables, strict=True):
            where = f"{name}: {new.kind} at {new.current_ma} mA"
            rtol = accuracy.MEASUREMENT_REL[new.kind]
            np.testing.assert_allclose(
                new.nominal, old.nominal, rtol=rtol, err_msg=where
            )
            np.testing.assert_allclose(
                new.units, old.units[:2], rtol=rtol, err_msg=where
            )


def test_every_preset_ships_its_tables_under_its_current_key() -> None:
    tables = type_registry.shipped_tables()
    for vt in parameters.PRESETS.values():
        derived = tables[type_registry.parameter_key(vt)]
        expected = {
            "threshold",
            "rate6",
            "rate_table",
            type_registry.DISTRIBUTION,
            table_service.TABLE,
        }
        if duty.uses_duty_model(vt):  # per-nozzle erosion or a duty of segments
            expected.add("duty_table")
        assert set(derived) == expected
    paper = tables[type_registry.parameter_key(parameters.PAPER_VALVE)]
    assert paper["threshold"]["threshold_clearance_um"] == pytest.approx(
        61.02, abs=0.01
    )


def test_a_new_install_reads_the_shipped_tables_without_computing(
    make_client: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.prognosis import thresholds

    def no_compute(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("computed although shipped")

    for name in ("_compute_threshold", "_compute_rate6", "_compute_rate_table"):
        monkeypatch.setattr(thresholds, name, no_compute)
    monkeypatch.setattr(table_service, "compute_table", no_compute)
    client = make_client()
    for preset in parameters.PRESETS:
        th = client.get(f"/valve-types/{preset}/threshold")
        assert th.status_code == 200, th.text
        assert client.get(f"/valve-types/{preset}").json()["status"] == "ready"
    r = client.post(
        "/valves",
        json={
            "valve_id": "N-1",
            "valve_type": "nfpsv-steel",
            "initial_clearance_um": 49.0,
        },
    )
    assert r.status_code == 201, r.text  # the rate table, shipped
    r = client.post(
        "/valves/N-1/oil-samples",
        json={
            "sample_id": "N-S1",
            "sampled_at": "2026-01-10T09:00:00Z",
            "flight_cycles": 0,
            "contamination_standard": "GJB420B",
            "contamination_class": "6",
        },
    )
    assert r.status_code == 201, r.text
    assert client.get("/valves/N-1/remaining-life").status_code == 200
    # a bench reading is checked against the shipped measurement table
    r = client.post(
        "/valves/N-1/measurements",
        json={
            "measurement_id": "N-M1",
            "kind": "dead_zone_ma",
            "value": 3.2,
            "flight_cycles": 0,
            "measured_at": "2026-01-10T10:00:00Z",
            "source": "bench",
        },
    )
    assert r.status_code == 201, r.text
    rl = client.get("/valves/N-1/remaining-life").json()
    assert rl["basis"]["measurements"] == 1
    # the Monte Carlo draws the shipped threshold distribution
    types = client.app.state.service.types
    dist = types.distribution("nfpsv-paper", parameters.PAPER_VALVE)
    assert dist is not None
    # (a calibration draw whose units mostly fail the acceptance test is left out)
    n_cal = td.DEFAULT_N_CALIBRATION - dist.rows_dropped
    assert dist.draws.shape == (n_cal, td.DEFAULT_N_UNIT)
    assert (td.DEFAULT_N_CALIBRATION, td.DEFAULT_N_UNIT) == (64, 16)
    assert dist.rows_dropped <= 2
    assert dist.nominal == pytest.approx(61.0156e-6, rel=1e-5)
