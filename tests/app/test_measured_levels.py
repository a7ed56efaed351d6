"""Contamination as measured through the service."""

from __future__ import annotations

import math
from typing import Any

import pytest

from tests.app.factories import create_valve, sample


def _post(client: Any, valve_id: str, *samples: dict[str, Any]) -> None:
    r = client.post(
        "/oil-samples/batch",
        json={"samples": [{**s, "valve_id": valve_id} for s in samples]},
    )
    assert r.status_code == 201, r.text


def test_counts_give_a_continuous_level_class_only_keeps_k(client: Any) -> None:
    create_valve(client, "M-1")
    counts = {"5-15": 20000, "15-25": 3000}  # NAS 1638 class 7, 5-15 governs
    _post(
        client,
        "M-1",
        sample("C-1", 0, "6"),
        {
            **sample("C-2", 2000, "7"),
            "contamination_standard": "NAS1638",
            "particle_counts_per_100ml": counts,
        },
    )
    rows = client.get("/valves/M-1/oil-samples").json()["data"]
    by_id = {r["sample_id"]: r for r in rows}
    assert by_id["C-1"]["level"] == 6.0
    assert by_id["C-2"]["level"] == pytest.approx(7 + math.log2(20000 / 32000))
    assert by_id["C-2"]["contamination_class"] == "7"
    ledger = client.get("/valves/M-1/clearance").json()["ledger"]
    assert ledger[-1]["level_end"] == pytest.approx(7 + math.log2(20000 / 32000))
    # a class that disagrees with the counts stays a 422
    bad = {
        **sample("C-3", 3000, "9"),
        "contamination_standard": "NAS1638",
        "particle_counts_per_100ml": counts,
        "valve_id": "M-1",
    }
    r = client.post("/oil-samples/batch", json={"samples": [bad]})
    assert r.status_code == 422, r.text


def test_class_reading_by_preset_family(client: Any) -> None:
    # a class-only history held at level 8: nfpsv-steel reads the class as an
    # upper bound (level in (7, 8]) in the Monte Carlo, so its median life is
    # longer than its point answer (which uses 8); nfpsv-paper keeps k +- 0.5
    for valve_id, vtype in (("P-1", "nfpsv-paper"), ("S-1", "nfpsv-steel")):
        create_valve(client, valve_id, valve_type=vtype)
        _post(client, valve_id, sample(f"{valve_id}-a", 0, "8"))
    paper = client.get("/valves/P-1/remaining-life").json()
    steel = client.get("/valves/S-1/remaining-life").json()
    ratio_paper = (
        paper["remaining_flight_cycles_p50"] / paper["remaining_flight_cycles"]
    )
    ratio_steel = (
        steel["remaining_flight_cycles_p50"] / steel["remaining_flight_cycles"]
    )
    # both draw their type's acceptance-screened threshold distribution (the
    # paper's median 61.71 um against eq 24's 61.02 um from 50 um: about
    # 11.71 / 11.02 = 1.06 times longer); the steel reading adds the median
    # level 7.5 instead of 8: about 2**0.5 = 1.41 times longer again
    assert 1.0 < ratio_paper < 1.15, ratio_paper
    assert 1.25 < ratio_steel < 1.8, ratio_steel
    assert ratio_steel / ratio_paper > 1.3
