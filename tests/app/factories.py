"""Builders for API payloads."""

from __future__ import annotations

from typing import Any


def valve(valve_id: str = "BV-0001", **fields: Any) -> dict[str, Any]:
    """A valve-create body."""
    body: dict[str, Any] = {
        "valve_id": valve_id,
        "valve_type": "nfpsv-paper",
        "aircraft_registration": "B-1234",
        "position": "left main gear",
        "flight_cycles_at_install": 0,
        "initial_clearance_um": 50.0,
    }
    body.update(fields)
    return body


def sample(
    sample_id: str,
    flight_cycles: int,
    level: int | str = 6,
    *,
    day: int | None = None,
    valve_id: str | None = None,
    **fields: Any,
) -> dict[str, Any]:
    """An oil sample; its date follows its cycle count unless ``day`` is given."""
    d = day if day is not None else 1 + flight_cycles // 100
    year, rest = divmod(d - 1, 365)
    month, dom = divmod(rest, 28)
    body: dict[str, Any] = {
        "sample_id": sample_id,
        "sampled_at": f"{2020 + year:04d}-{month + 1:02d}-{dom + 1:02d}T08:00:00Z",
        "flight_cycles": flight_cycles,
        "contamination_standard": "GJB420B",
        "contamination_class": str(level),
    }
    if valve_id is not None:
        body["valve_id"] = valve_id
    body.update(fields)
    return body


def create_valve(
    client: Any, valve_id: str = "BV-0001", **fields: Any
) -> dict[str, Any]:
    """POST a valve and return it."""
    r = client.post("/valves", json=valve(valve_id, **fields))
    assert r.status_code == 201, r.text
    return dict(r.json())


def assert_envelope(r: Any, status: int, error: str | None = None) -> dict[str, Any]:
    """Check the error envelope and return the body."""
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error", "detail", "fields"}, body
    assert isinstance(body["detail"], str)
    assert body["detail"]
    if error is not None:
        assert body["error"] == error, body
    return dict(body)
