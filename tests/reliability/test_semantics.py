"""Semantics under stress: order of arrival, contradictions, the counter.

- The same lab results posted in cycle order one by one, and shuffled across
  single posts, JSON batches and a CSV batch, give identical clearance (with its
  ledger) and remaining life, at the latest count and at earlier ones.
- A sample that contradicts the valve's others (later date with fewer cycles, or
  an earlier date with more) is a 409 whose detail names both samples, alone or
  inside a batch, and nothing of that batch is stored; a late result for
  earlier cycles (earlier date too) is fine.
- The counter never goes backwards: not below the stored counter, not below the
  last sample's cycles.
"""

from __future__ import annotations

import random
from datetime import UTC, datetime, timedelta
from typing import Any

from tests.app.factories import assert_envelope
from tests.reliability.conftest import API_KEY, AUTH

HISTORY = [  # (cycles, level): worsening, improving, repeats
    (0, 6),
    (800, 6),
    (1500, 7),
    (2600, 8),
    (3100, 8),
    (4000, 7),
    (5200, 9),
    (6100, 9),
    (7400, 10),
    (8000, 8),
    (9300, 7),
    (10500, 9),
]


def _item(prefix: str, cycles: int, level: int) -> dict[str, Any]:
    at = datetime(2020, 1, 1, 8, tzinfo=UTC) + timedelta(days=cycles / 100)
    return {  # dates follow the cycles
        "sample_id": f"{prefix}-{cycles}",
        "sampled_at": at.isoformat(),
        "flight_cycles": cycles,
        "contamination_standard": "GJB420B",
        "contamination_class": str(level),
    }


def _answers(client: Any, valve_id: str) -> list[Any]:
    out = []
    for at in (None, 0, 2000, 6100, 9999, 20_000):
        q = {} if at is None else {"at_flight_cycles": at}
        c = client.get(f"/valves/{valve_id}/clearance", params=q)
        assert c.status_code == 200, c.text
        out.append({k: v for k, v in c.json().items() if k != "valve_id"})
        for scenario in ("hold", "schedule"):
            r = client.get(
                f"/valves/{valve_id}/remaining-life",
                params={**q, "scenario": scenario},
            )
            assert r.status_code == 200, r.text
            out.append({k: v for k, v in r.json().items() if k != "valve_id"})
    return out


def test_out_of_order_results_give_the_same_answers(make_client: Any) -> None:
    client = make_client(api_keys=(API_KEY,))
    for v in ("ORDERED", "SHUFFLED"):
        r = client.post("/valves", json={"valve_id": v}, headers=AUTH)
        assert r.status_code == 201, r.text
    for cycles, level in HISTORY:
        r = client.post(
            "/valves/ORDERED/oil-samples",
            json=_item("O", cycles, level),
            headers=AUTH,
        )
        assert r.status_code == 201, r.text

    rng = random.Random(7)
    items = [_item("S", c, lvl) for c, lvl in HISTORY]
    rng.shuffle(items)
    singles, json_batch, csv_batch = items[:4], items[4:8], items[8:]
    for item in singles:
        r = client.post("/valves/SHUFFLED/oil-samples", json=item, headers=AUTH)
        assert r.status_code == 201, r.text
    batch = [{**s, "valve_id": "SHUFFLED"} for s in json_batch]
    rng.shuffle(batch)
    r = client.post("/oil-samples/batch", json={"samples": batch[:2]}, headers=AUTH)
    assert r.status_code == 201, r.text
    r = client.post("/oil-samples/batch", json={"samples": batch}, headers=AUTH)
    assert r.json() == {"created": 2, "unchanged": 2}
    header = (
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        "contamination_class"
    )
    rows = [
        f"SHUFFLED,{s['sample_id']},{s['sampled_at']},{s['flight_cycles']},"
        f"GJB420B,{s['contamination_class']}"
        for s in csv_batch
    ]
    r = client.post(
        "/oil-samples/batch",
        content="\n".join([header, *rows]) + "\n",
        headers={**AUTH, "Content-Type": "text/csv"},
    )
    assert r.status_code == 201, r.text

    ordered = _answers(client, "ORDERED")
    assert ordered == _answers(client, "SHUFFLED")
    # The ledger really is the history, not an empty answer compared twice.
    ledger = ordered[0]["ledger"]
    assert len(ledger) == len(HISTORY) - 1
    assert ordered[0]["erosion_um"] > 0


def test_contradicting_sample_is_a_409_naming_both(make_client: Any) -> None:
    client = make_client(api_keys=(API_KEY,))
    client.post("/valves", json={"valve_id": "C-1"}, headers=AUTH)
    s1 = _item("C", 1000, 6)
    s2 = _item("C", 2000, 6)
    for s in (s1, s2):
        r = client.post("/valves/C-1/oil-samples", json=s, headers=AUTH)
        assert r.status_code == 201, r.text
    later_fewer = {**_item("C", 1500, 6), "sample_id": "LATE-FEWER"}
    later_fewer["sampled_at"] = "2024-01-01T00:00:00Z"  # after s2, fewer cycles
    earlier_more = {**_item("C", 3000, 6), "sample_id": "EARLY-MORE"}
    earlier_more["sampled_at"] = "2020-01-02T00:00:00Z"  # before s1, more cycles
    for bad in (later_fewer, earlier_more):
        r = client.post("/valves/C-1/oil-samples", json=bad, headers=AUTH)
        env = assert_envelope(r, 409, "SampleConflict")
        assert bad["sample_id"] in env["detail"], env
        other = [s["sample_id"] for s in (s1, s2) if s["sample_id"] in env["detail"]]
        assert other, f"the detail names only one sample: {env['detail']}"
        # Inside a batch with good samples: nothing of the batch is stored.
        good = {**_item("C", 2500, 6), "valve_id": "C-1"}
        r = client.post(
            "/oil-samples/batch",
            json={"samples": [good, {**bad, "valve_id": "C-1"}]},
            headers=AUTH,
        )
        env = assert_envelope(r, 409, "SampleConflict")
        assert bad["sample_id"] in env["detail"]
        assert any(f["loc"][0] == 1 for f in env["fields"]), env
    # Two new samples contradicting each other in one batch: both named.
    a = {**_item("C", 4000, 6), "valve_id": "C-1", "sample_id": "PAIR-A"}
    b = {**_item("C", 3500, 6), "valve_id": "C-1", "sample_id": "PAIR-B"}
    b["sampled_at"] = "2025-01-01T00:00:00Z"
    env = assert_envelope(
        client.post("/oil-samples/batch", json={"samples": [a, b]}, headers=AUTH),
        409,
        "SampleConflict",
    )
    assert "PAIR-A" in env["detail"]
    assert "PAIR-B" in env["detail"]
    listed = client.get("/valves/C-1/oil-samples").json()
    assert [s["sample_id"] for s in listed["data"]] == [
        s1["sample_id"],
        s2["sample_id"],
    ]
    # A late result for earlier cycles, dated earlier too, is fine.
    late = _item("C", 500, 7)
    r = client.post("/valves/C-1/oil-samples", json=late, headers=AUTH)
    assert r.status_code == 201, r.text


def test_counter_never_goes_backwards(make_client: Any) -> None:
    client = make_client(api_keys=(API_KEY,))
    client.post("/valves", json={"valve_id": "K-1"}, headers=AUTH)
    r = client.patch("/valves/K-1", json={"flight_cycles": 8200}, headers=AUTH)
    assert r.status_code == 200, r.text
    env = assert_envelope(
        client.patch("/valves/K-1", json={"flight_cycles": 8199}, headers=AUTH),
        409,
        "ValveConflict",
    )
    assert "8200" in env["detail"]
    assert client.get("/valves/K-1").json()["flight_cycles"] == 8200
    # A sample beyond the counter raises the latest known count ...
    r = client.post("/valves/K-1/oil-samples", json=_item("K", 9000, 6), headers=AUTH)
    assert r.status_code == 201, r.text
    as_of = client.get("/valves/K-1/clearance").json()["as_of_flight_cycles"]
    assert as_of == 9000
    # ... and a PATCH below it would move the counter back.
    env = assert_envelope(
        client.patch("/valves/K-1", json={"flight_cycles": 8500}, headers=AUTH),
        409,
        "ValveConflict",
    )
    assert "K-9000" in env["detail"]
    assert client.get("/valves/K-1").json()["flight_cycles"] == 8200
    assert client.get("/valves/K-1/clearance").json()["as_of_flight_cycles"] == 9000
    r = client.patch("/valves/K-1", json={"flight_cycles": 9100}, headers=AUTH)
    assert r.status_code == 200, r.text
    assert client.get("/valves/K-1/clearance").json()["as_of_flight_cycles"] == 9100
    # A late result for earlier cycles does not move it either.
    r = client.post("/valves/K-1/oil-samples", json=_item("K", 4000, 6), headers=AUTH)
    assert r.status_code == 201, r.text
    assert client.get("/valves/K-1").json()["flight_cycles"] == 9100
    assert client.get("/valves/K-1/clearance").json()["as_of_flight_cycles"] == 9100
