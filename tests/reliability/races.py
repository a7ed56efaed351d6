"""Races: many writers sending the same thing at the same instant.

Run by the concurrent-writers test on its 2-worker server (both backends).

Identical valve creates: one 201, the rest 200. Different creates of one id:
one 201, the rest 409. The same sample id in concurrent batches: stored once,
``created`` adds up to 1. The same id with different content: one wins, the
rest 409. Samples that pairwise contradict each other (each later-dated with
fewer cycles): exactly one is stored, the history check is not raced past.
Never a 500, on SQLite and PostgreSQL.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from datetime import timedelta
from typing import Any

import httpx

from tests.reliability.clients import BASE_TIME, sample
from tests.reliability.conftest import AUTH

N = 16


def _at_once(base: str, make: Callable[[int], tuple[str, str, Any]]) -> list[Any]:
    """Send ``make(i)`` for i < N from N threads released together."""
    barrier = threading.Barrier(N)

    def go(i: int) -> Any:
        method, path, body = make(i)
        with httpx.Client(base_url=base, headers=AUTH, timeout=60) as http:
            http.get("/health/live")  # connect before the barrier
            barrier.wait()
            return http.request(method, path, json=body)

    with ThreadPoolExecutor(N) as pool:
        return list(pool.map(go, range(N)))


def _statuses(responses: list[Any]) -> Counter[int]:
    return Counter(r.status_code for r in responses)


def check_simultaneous_writers(base: str) -> None:
    """Every race of the module docstring against the server at ``base``."""
    same = _at_once(base, lambda i: ("POST", "/valves", {"valve_id": "RACE-V"}))
    assert _statuses(same) == {201: 1, 200: N - 1}, [r.text for r in same]

    differ = _at_once(
        base, lambda i: ("POST", "/valves", {"valve_id": "RACE-W", "position": f"{i}"})
    )
    assert _statuses(differ) == {201: 1, 409: N - 1}, [r.text for r in differ]

    item = sample("RACE-V", "RACE-S1", 10, 6)
    resent = _at_once(
        base, lambda i: ("POST", "/oil-samples/batch", {"samples": [item]})
    )
    assert _statuses(resent) == {201: N}, [r.text for r in resent]
    assert sum(r.json()["created"] for r in resent) == 1
    assert sum(r.json()["unchanged"] for r in resent) == N - 1

    def other_content(i: int) -> tuple[str, str, Any]:
        body = {"samples": [sample("RACE-V", "RACE-S2", 20 + i, 6)]}
        return "POST", "/oil-samples/batch", body

    clash = _at_once(base, other_content)
    assert _statuses(clash) == {201: 1, 409: N - 1}, [r.text for r in clash]

    def contradicting(i: int) -> tuple[str, str, Any]:
        # More cycles, earlier date: every pair contradicts.
        body = sample("RACE-V", f"RACE-C{i}", 1000 + i, 6)
        body["sampled_at"] = (BASE_TIME + timedelta(days=300 - i)).isoformat()
        return "POST", "/oil-samples/batch", {"samples": [body]}

    history = _at_once(base, contradicting)
    assert _statuses(history) == {201: 1, 409: N - 1}, [r.text for r in history]

    listed = httpx.get(f"{base}/valves/RACE-V/oil-samples").json()["data"]
    ids = [s["sample_id"] for s in listed]
    assert ids.count("RACE-S1") == 1
    assert ids.count("RACE-S2") == 1
    assert sum(1 for s in ids if s.startswith("RACE-C")) == 1
    assert len(ids) == 3
