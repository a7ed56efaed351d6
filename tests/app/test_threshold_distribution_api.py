"""The type's threshold distribution as published (quantiles, governing shares, the
acceptance test and its yield, its picture) and the units the answers draw from:
acceptance readings at the install count, one prior for measured and unmeasured
valves (through real HTTP)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.prognosis import threshold_distribution as published
from app.records import type_registry
from engine.parameters import PAPER_VALVE
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MICROMETRE
from tests.app.factories import assert_envelope, create_valve, sample

T = "2026-08-05T10:00:00Z"


def _shipped(name: str) -> ThresholdDistribution:
    entry = type_registry.shipped_tables()[type_registry.parameter_key(PAPER_VALVE)]
    assert name == PAPER_VALVE.name
    return ThresholdDistribution.from_dict(entry[type_registry.DISTRIBUTION])


@pytest.mark.parametrize("backend", ["sqlite"])
def test_threshold_answer_publishes_the_distribution(client: Any) -> None:
    r = client.get("/valve-types/nfpsv-paper/threshold")
    assert r.status_code == 200, r.text
    got = r.json()
    d = got["distribution"]
    dist = _shipped("nfpsv-paper")
    draws = dist.draws.ravel() / MICROMETRE
    assert d["draws"] == draws.size
    names = [f"p{round(100 * p):02d}" for p in published.QUANTILES]
    assert list(d["quantiles_um"]) == names
    want = np.quantile(draws, published.QUANTILES)
    assert [d["quantiles_um"][n] for n in names] == pytest.approx(want, rel=1e-12)
    assert np.all(np.diff(want) > 0)
    assert d["mean_um"] == pytest.approx(draws.mean(), rel=1e-12)
    assert d["sd_um"] == pytest.approx(draws.std(ddof=1), rel=1e-12)
    assert sum(d["governing_shares"].values()) == pytest.approx(1.0)
    acc = d["acceptance"]
    assert acc["tested"] is True
    assert acc["at_clearance_um"] == pytest.approx(50.0)
    assert acc["brake_pressure_min_mpa"] == pytest.approx(0.98 * 21.0)
    assert acc["at_current_ma"] == pytest.approx(60.0)
    assert (acc["rise_time_min_ms"], acc["rise_time_max_ms"]) == pytest.approx(
        (39.6, 48.4)
    )
    assert acc["regulation_time_max_ms"] is None
    assert acc["dead_zone_max_ma"] == pytest.approx(3.85)
    lo, hi = acc["quiescent_flow_min_lpm"], acc["quiescent_flow_max_lpm"]
    assert hi / lo == pytest.approx(1.1 / 0.9)
    assert acc["acceptance_yield"] == dist.acceptance_yield
    assert 0.0 < acc["acceptance_yield"] < 1.0
    assert acc["units_screened"] == 2048
    assert acc["calibration_draws_dropped"] == 64 - dist.draws.shape[0]
    # the fields the answer had stay as they were
    assert got["threshold_clearance_um"] == pytest.approx(61.02, abs=0.01)


@pytest.mark.parametrize("backend", ["sqlite"])
def test_threshold_picture(client: Any) -> None:
    r = client.get("/valve-types/nfpsv-paper/plots/threshold")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("image/svg+xml")
    assert b"Threshold distribution" in r.content
    png = client.get("/valve-types/nfpsv-paper/plots/threshold?format=png")
    assert png.status_code == 200
    assert png.content[:4] == b"\x89PNG"
    assert_envelope(client.get("/valve-types/no-such-type/plots/threshold"), 404)


def _valve(client: Any, valve_id: str) -> None:
    create_valve(client, valve_id)
    r = client.post(
        "/oil-samples/batch",
        json={
            "samples": [
                sample(f"{valve_id}-S{i}", c, lv, valve_id=valve_id)
                for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
            ]
        },
    )
    assert r.status_code == 201, r.text


def _reading(mid: str, **fields: Any) -> dict[str, Any]:
    body = {
        "measurement_id": mid,
        "kind": "rise_time_ms",
        "value": 46.0,
        "flight_cycles": 0,
        "measured_at": T,
        "source": "acceptance",
    }
    body.update(fields)
    return body


@pytest.mark.parametrize("backend", ["sqlite"])
def test_acceptance_readings_are_at_install_and_condition_the_unit(
    client: Any,
) -> None:
    _valve(client, "BV-0001")
    _valve(client, "BV-0002")
    bad = client.post(
        "/valves/BV-0001/measurements", json=_reading("ACC-1", flight_cycles=2000)
    )
    body = assert_envelope(bad, 422)
    assert "install count" in body["detail"]
    r = client.post("/valves/BV-0001/measurements", json=_reading("ACC-1"))
    assert r.status_code == 201, r.text
    assert r.json()["source"] == "acceptance"
    measured = client.get("/valves/BV-0001/remaining-life").json()
    twin = client.get("/valves/BV-0002/remaining-life").json()
    assert measured["basis"]["measurements"] == 1
    # the unit's own reading moves its posterior (46 ms against the nominal
    # unit's 44)
    assert (
        measured["remaining_flight_cycles_p50"] != (twin["remaining_flight_cycles_p50"])
    )
    # use_measurements=false is the unmeasured twin's answer
    oil = client.get("/valves/BV-0001/remaining-life?use_measurements=false").json()
    for key in (
        "clearance_um",
        "remaining_flight_cycles",
        "remaining_flight_cycles_p05",
        "remaining_flight_cycles_p50",
        "remaining_flight_cycles_p95",
        "predicted_failure_flight_cycles",
    ):
        assert oil[key] == twin[key], key
