"""Concurrent writers on one database (several app instances, as several processes
or replicas would be): no lock errors, nothing lost, nothing duplicated."""

from __future__ import annotations

import threading

from tests.app.factories import create_valve, sample

WRITERS = 4
BATCHES = 8
PER_BATCH = 25


def test_concurrent_batches_overlap_and_resend(make_client):
    clients = [make_client() for _ in range(WRITERS)]
    for v in range(3):
        create_valve(clients[0], f"BV-{v}")
    errors: list[str] = []
    acknowledged: list[set[str]] = [set() for _ in range(WRITERS)]

    def writer(w: int) -> None:
        c = clients[w]
        for b in range(BATCHES):
            # Overlapping valves; sample ids unique per (writer, batch, item); and
            # every writer also sends a one-sample batch that the others send too.
            items = [
                sample(
                    f"W{w}-B{b}-{i}",
                    1000 * (1 + b * PER_BATCH + i) + w,
                    6,
                    valve_id=f"BV-{(b + i) % 3}",
                    day=1 + b * PER_BATCH + i,
                )
                for i in range(PER_BATCH)
            ]
            shared = [sample(f"SHARED-{b}", 0, 6, valve_id="BV-0", day=1)]
            for payload in (items, shared):
                r = c.post("/oil-samples/batch", json={"samples": payload})
                if r.status_code != 201:
                    errors.append(f"{r.status_code} {r.text[:200]}")
                else:
                    acknowledged[w].update(s["sample_id"] for s in payload)

    threads = [threading.Thread(target=writer, args=(w,)) for w in range(WRITERS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors[:3]
    stored: list[str] = []
    for v in range(3):
        data = clients[0].get(f"/valves/BV-{v}/oil-samples", params={"limit": 50000})
        stored.extend(s["sample_id"] for s in data.json()["data"])
    assert len(stored) == len(set(stored))
    expected = set().union(*acknowledged)
    assert set(stored) == expected
    assert len(stored) == WRITERS * BATCHES * PER_BATCH + BATCHES
