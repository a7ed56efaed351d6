"""A fluid event at the count of a sample, on SQLite and PostgreSQL.

Samples at 0 and 2000 cycles (level 9), a flush at 2000, a level-5 sample at
3000. The sample at 2000 belongs to the side its date and time put it on: drawn
before the flush (or at the same time: the sample comes first), level 9 holds to
the flush and 5 holds back from 3000 to it (the step one cycle after the
sample's count); drawn after the flush, it is the level after it, and the path
runs from 9 at 2000 to 5 at 3000 as without the flush. The same for an aircraft
system's samples and for the valve's own.
"""

from __future__ import annotations

from typing import Any

import pytest

from tests.app.factories import create_valve

DAY_2000 = "2026-03-01"


def _sample(sid: str, cycles: int, level: int, at: str, own: bool) -> dict[str, Any]:
    body = {
        "sample_id": sid,
        "sampled_at": at,
        "contamination_standard": "GJB420B",
        "contamination_class": str(level),
    }
    return body | (
        {"flight_cycles": cycles} if own else {"aircraft_flight_cycles": cycles}
    )


def _erosion(
    client: Any, name: str, own: bool, sampled: str, flush: str | None
) -> float:
    reg = f"B-{name}"
    create_valve(client, name, aircraft_registration=reg)
    url = f"/valves/{name}/oil-samples" if own else f"/aircraft/{reg}/oil-samples"
    for sid, cycles, level, at in (
        ("0", 0, 9, "2026-01-01T08:00:00Z"),
        ("1", 2000, 9, f"{DAY_2000}T{sampled}Z"),
        ("2", 3000, 5, "2026-05-01T08:00:00Z"),
    ):
        r = client.post(url, json=_sample(f"{name}-{sid}", cycles, level, at, own))
        assert r.status_code == 201, r.text
    if flush is not None:
        r = client.post(
            f"/aircraft/{reg}/fluid-events",
            json={
                "event_id": f"FL-{name}",
                "kind": "flush",
                "aircraft_flight_cycles": 2000,
                "performed_at": f"{DAY_2000}T{flush}Z",
            },
        )
        assert r.status_code == 201, r.text
    r = client.get(f"/valves/{name}/clearance", params={"at_flight_cycles": 3000})
    assert r.status_code == 200, r.text
    return float(r.json()["erosion_um"])


@pytest.mark.parametrize("own", [False, True], ids=["system", "own"])
def test_a_sample_at_the_flush_count_is_on_the_side_its_time_puts_it(
    client: Any, own: bool
) -> None:
    tag = "O" if own else "S"
    plain = _erosion(client, f"FE{tag}0", own, "08:00:00", None)
    # per cycle at level 6 (level 9 is 2^3 = 8 times it, level 5 half of it)
    r = client.get(f"/valves/FE{tag}0/clearance", params={"at_flight_cycles": 2000})
    k = float(r.json()["erosion_um"]) / (2000 * 8)
    held = 8 * k * 2001 + 0.5 * k * 999
    before = _erosion(client, f"FE{tag}1", own, "08:00:00", "14:00:00")
    assert before == pytest.approx(held, rel=1e-9)
    assert before < plain
    same_time = _erosion(client, f"FE{tag}2", own, "08:00:00", "08:00:00")
    assert same_time == pytest.approx(held, rel=1e-9)
    after = _erosion(client, f"FE{tag}3", own, "16:00:00", "14:00:00")
    assert after == pytest.approx(plain, rel=1e-12)
