"""Client processes and payload builders shared by the reliability tests.

Functions here run in child processes (``multiprocessing`` spawn), so they take and
return plain data.
"""

from __future__ import annotations

import random
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx

BASE_TIME = datetime(2024, 1, 1, tzinfo=UTC)


def sample(valve_id: str, sample_id: str, ordinal: int, level: int) -> dict[str, Any]:
    """A batch item whose cycles and date both grow with ``ordinal``: any set of
    them is a consistent history for any valve."""
    return {
        "valve_id": valve_id,
        "sample_id": sample_id,
        "sampled_at": (BASE_TIME + timedelta(minutes=ordinal)).isoformat(),
        "flight_cycles": 100 + 3 * ordinal,
        "contamination_standard": "GJB420B",
        "contamination_class": str(level),
    }


def plan_batches(
    seed: int, clients: int, batches: int, size: int, valves: list[str]
) -> list[list[list[dict[str, Any]]]]:
    """``plan[client][batch]`` = the batch's samples; valves overlap between
    clients and within batches, ordinals interleave so clients race on the same
    valves with histories that stay consistent."""
    rng = random.Random(seed)
    plan: list[list[list[dict[str, Any]]]] = [[] for _ in range(clients)]
    for b in range(batches):
        for c in range(clients):
            items = []
            for i in range(size):
                ordinal = (b * clients + c) * size + i
                valve = valves[rng.randrange(len(valves))]
                items.append(
                    sample(valve, f"C{c}-B{b}-S{i}", ordinal, rng.randint(3, 9))
                )
            plan[c].append(items)
    return plan


def run_client(
    base_url: str,
    headers: dict[str, str],
    client: int,
    plan: list[list[list[dict[str, Any]]]],
    resend_every: int,
) -> dict[str, Any]:
    """Post this client's batches; every ``resend_every``-th step also re-send a
    batch (its own earlier one, or another client's, which may be in flight).

    Returns what was acknowledged, and every failure verbatim.
    """
    mine = plan[client]
    other = plan[(client + 1) % len(plan)]
    acked: list[str] = []
    created = unchanged = posts = resends = 0
    failures: list[str] = []
    with httpx.Client(base_url=base_url, headers=headers, timeout=120.0) as http:

        def post(batch: list[dict[str, Any]]) -> None:
            nonlocal created, unchanged, posts
            posts += 1
            try:
                r = http.post("/oil-samples/batch", json={"samples": batch})
            except httpx.HTTPError as exc:
                failures.append(f"transport: {exc!r}")
                return
            if r.status_code not in (200, 201):
                failures.append(f"{r.status_code}: {r.text[:500]}")
                return
            body = r.json()
            if body["created"] + body["unchanged"] != len(batch):
                failures.append(f"bad counts {body} for {len(batch)} samples")
            created += body["created"]
            unchanged += body["unchanged"]
            acked.extend(s["sample_id"] for s in batch)

        for b, batch in enumerate(mine):
            post(batch)
            if b % resend_every == resend_every - 1:
                resends += 1
                post(mine[b - 1])
                post(other[b])
                resends += 1
    return {
        "client": client,
        "acked": acked,
        "created": created,
        "unchanged": unchanged,
        "posts": posts,
        "resends": resends,
        "failures": failures,
    }


def seed_history(database_url: str, valve_id: str, n: int) -> None:
    """Register ``valve_id`` with ``n`` consistent samples straight into the
    database (fast: one executemany, not n requests), two flight cycles apart at
    GJB420B levels 3-5 from a 50 µm initial clearance, so a long history stays
    within the wear model."""
    from sqlalchemy import create_engine, insert

    from app.core.db import normalise_url
    from app.models import OilSample, Valve

    now = datetime.now(UTC)
    engine = create_engine(normalise_url(database_url))
    try:
        with engine.begin() as conn:
            conn.execute(
                insert(Valve.__table__),
                [
                    {
                        "valve_id": valve_id,
                        "valve_type": "nfpsv-paper",
                        "flight_cycles_at_install": 0,
                        "initial_clearance_um": 50.0,
                        "flight_cycles": 2 * n,
                        "revision": 1,
                        "created_at": now,
                        "updated_at": now,
                    }
                ],
            )
            conn.execute(
                insert(OilSample.__table__),
                [
                    {
                        "sample_id": f"{valve_id}-S{i}",
                        "valve_id": valve_id,
                        # a minute apart: 50,000 samples end in 2024, so
                        # samples posted now come after them
                        "sampled_at": BASE_TIME + timedelta(minutes=i),
                        "flight_cycles": 2 * i,
                        "contamination_standard": "GJB420B",
                        "contamination_class": str(3 + i % 3),
                        "particle_counts_per_100ml": None,
                        "level": float(3 + i % 3),
                        "created_at": now,
                    }
                    for i in range(n)
                ],
            )
    finally:
        engine.dispose()
