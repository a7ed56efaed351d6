"""Writes that lock an aircraft and its valves, raced on PostgreSQL from two
server processes: a removal against an aircraft counter reading, a valve counter
reading against an aircraft counter reading. Both answer 2xx (or the 409 of the
records' rules), never a 503 (a deadlock is retried), and the final counters are
the same whichever ran first."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import pytest

from tests.reliability.conftest import AUTH

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(300)]

TRIES = 12
VALVES_PER_AIRCRAFT = 6


def _both(first: tuple[str, str, str, Any], second: tuple[str, str, str, Any]):
    """Send two requests (to their servers) released together."""
    barrier = threading.Barrier(2)

    def go(call: tuple[str, str, str, Any]) -> httpx.Response:
        base, method, path, body = call
        with httpx.Client(base_url=base, headers=AUTH, timeout=60) as http:
            http.get("/health/live")
            barrier.wait()
            return http.request(method, path, json=body)

    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(go, [first, second]))


def _aircraft(http: httpx.Client, registration: str, counter: int) -> None:
    r = http.post(
        "/aircraft",
        json={
            "registration": registration,
            "aircraft_type": "A320",
            "systems": ["brake"],
            "flight_cycles": counter,
        },
    )
    assert r.status_code == 201, r.text
    for k in range(VALVES_PER_AIRCRAFT):
        valve_id = f"{registration}-V{k}"
        r = http.post("/valves", json={"valve_id": valve_id})
        assert r.status_code == 201, r.text
        r = http.post(
            f"/valves/{valve_id}/installations",
            json={
                "aircraft_registration": registration,
                "position": f"wheel {k}",
                "aircraft_flight_cycles": counter,
                "installed_at": "2026-01-01T00:00:00Z",
            },
        )
        assert r.status_code == 201, r.text


def test_lock_races_on_postgresql_with_two_processes(fresh_db, live_server):
    url = fresh_db("postgresql")
    a = live_server(url)
    b = live_server(url)
    finals_removal: set[tuple[Any, ...]] = set()
    finals_counter: set[tuple[Any, ...]] = set()
    statuses: list[tuple[int, int]] = []
    with httpx.Client(base_url=a.url, headers=AUTH, timeout=60) as http:
        for t in range(TRIES):
            reg = f"B-R{t}"
            _aircraft(http, reg, 1000)
            # a removal at 1000 against the aircraft moving to 1010
            first, second = (a.url, b.url) if t % 2 else (b.url, a.url)
            removal, reading = _both(
                (
                    first,
                    "POST",
                    f"/valves/{reg}-V0/removals",
                    {
                        "aircraft_flight_cycles": 1000,
                        "removed_at": "2026-02-01T00:00:00Z",
                    },
                ),
                (second, "PATCH", f"/aircraft/{reg}", {"flight_cycles": 1010}),
            )
            statuses.append((removal.status_code, reading.status_code))
            assert removal.status_code in (201, 409), removal.text
            assert reading.status_code == 200, reading.text
            v0 = http.get(f"/valves/{reg}-V0").json()
            v1 = http.get(f"/valves/{reg}-V1").json()
            ac = http.get(f"/aircraft/{reg}").json()
            finals_removal.add(
                (
                    removal.status_code,
                    v0["flight_cycles"],
                    v1["flight_cycles"],
                    ac["flight_cycles"],
                )
            )
            # a valve counter reading against an aircraft counter reading
            valve_patch, aircraft_patch = _both(
                (first, "PATCH", f"/valves/{reg}-V1", {"flight_cycles": 20}),
                (second, "PATCH", f"/aircraft/{reg}", {"flight_cycles": 1030}),
            )
            statuses.append((valve_patch.status_code, aircraft_patch.status_code))
            assert valve_patch.status_code in (200, 409), valve_patch.text
            assert aircraft_patch.status_code == 200, aircraft_patch.text
            ac = http.get(f"/aircraft/{reg}").json()
            v1 = http.get(f"/valves/{reg}-V1").json()
            v2 = http.get(f"/valves/{reg}-V2").json()
            finals_counter.add(
                (ac["flight_cycles"], v1["flight_cycles"], v2["flight_cycles"])
            )
    assert all(503 not in pair for pair in statuses), statuses
    # the same final counters whichever order the two writes ran in
    assert len({f[1:] for f in finals_removal}) == 1, finals_removal
    assert len(finals_counter) == 1, finals_counter
