"""Valves: register, read, list, counter."""

from __future__ import annotations

import pytest

from tests.app.factories import assert_envelope, create_valve, sample, valve


def test_create_get_and_resend(client):
    created = create_valve(client, "BV-1", serial_number="SN-9")
    assert created["flight_cycles"] == 0
    assert created["initial_clearance_um"] == 50.0
    assert created["revision"] == 0
    again = client.post("/valves", json=valve("BV-1", serial_number="SN-9"))
    assert again.status_code == 200
    assert again.json()["valve_id"] == "BV-1"
    got = client.get("/valves/BV-1")
    assert got.status_code == 200
    assert got.json()["serial_number"] == "SN-9"


def test_create_defaults_to_type_clearance(client):
    body = valve("BV-2")
    del body["initial_clearance_um"]
    r = client.post("/valves", json=body)
    assert r.status_code == 201, r.text
    assert r.json()["initial_clearance_um"] == pytest.approx(50.0)


def test_same_id_other_content_is_409(client):
    create_valve(client, "BV-1")
    r = client.post("/valves", json=valve("BV-1", initial_clearance_um=51.0))
    body = assert_envelope(r, 409, "ValveConflict")
    assert body["fields"][0]["loc"] == ["initial_clearance_um"]


def test_unknown_type_is_404(client):
    r = client.post("/valves", json=valve("BV-1", valve_type="no-such-type"))
    assert_envelope(r, 404, "ValveTypeNotFound")


def test_unknown_valve_is_404(client):
    assert_envelope(client.get("/valves/nope"), 404, "ValveNotFound")
    assert_envelope(
        client.patch("/valves/nope", json={"flight_cycles": 3}), 404, "ValveNotFound"
    )


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("flight_cycles_at_install", True),
        ("flight_cycles_at_install", 12.5),
        ("flight_cycles_at_install", "12"),
        ("flight_cycles_at_install", -1),
        ("initial_clearance_um", "50"),
        ("initial_clearance_um", True),
        ("initial_clearance_um", 0),
        ("installed_at", 0),
        ("installed_at", "2026-01-01T00:00:00"),
        ("valve_id", ""),
        ("valve_id", "a/b"),
        ("valve_id", ".."),
        ("colour", "red"),
    ],
)
def test_invalid_valve_is_422(client, field, value):
    r = client.post("/valves", json={**valve("BV-1"), field: value})
    body = assert_envelope(r, 422, "UnprocessableInput")
    assert body["fields"], body
    assert body["fields"][0]["loc"][0] == field
    assert client.get("/valves/BV-1").status_code in (404, 422)


def test_list_paginated_and_filtered(client):
    for i in range(5):
        create_valve(client, f"BV-{i}", aircraft_registration="B-1" if i % 2 else "B-2")
    page = client.get("/valves", params={"limit": 2, "offset": 1}).json()
    assert page["count"] == 5
    assert [v["valve_id"] for v in page["data"]] == ["BV-1", "BV-2"]
    only = client.get("/valves", params={"aircraft_registration": "B-1"}).json()
    assert only["count"] == 2
    assert {v["valve_id"] for v in only["data"]} == {"BV-1", "BV-3"}
    assert_envelope(client.get("/valves", params={"limit": 0}), 422)
    assert_envelope(client.get("/valves", params={"limit": "true"}), 422)


def test_counter_never_decreases(client):
    create_valve(client, "BV-1")
    r = client.patch("/valves/BV-1", json={"flight_cycles": 8200})
    assert r.status_code == 200, r.text
    assert r.json()["flight_cycles"] == 8200
    assert r.json()["revision"] == 1
    body = assert_envelope(
        client.patch("/valves/BV-1", json={"flight_cycles": 8199}), 409, "ValveConflict"
    )
    assert "8200" in body["detail"]
    same = client.patch("/valves/BV-1", json={"flight_cycles": 8200})
    assert same.status_code == 200
    assert same.json()["revision"] == 1
    assert_envelope(client.patch("/valves/BV-1", json={"flight_cycles": None}), 422)
    assert_envelope(
        client.patch("/valves/BV-1", json={"flight_cycles": 9e3 + 0.5}), 422
    )
    assert_envelope(client.patch("/valves/BV-1", json={"valve_type": "x"}), 422)
    # An installed valve moves by a removal and an installation.
    body = assert_envelope(
        client.patch("/valves/BV-1", json={"aircraft_registration": "B-9"}),
        409,
        "ValveConflict",
    )
    assert "/removals" in body["detail"]
    assert "/installations" in body["detail"]
    assert client.get("/valves/BV-1").json()["flight_cycles"] == 8200


def test_injection_strings_are_literal(client):
    evil = "x'; DROP TABLE valves; --"
    created = create_valve(client, evil, position="<script>alert(1)</script>")
    assert created["valve_id"] == evil
    got = client.get(f"/valves/{evil}")
    assert got.status_code == 200
    assert got.json()["position"] == "<script>alert(1)</script>"
    listed = client.get("/valves", params={"aircraft_registration": "' OR 1=1 --"})
    assert listed.json()["count"] == 0


def test_memoised_valve_read_follows_every_change(client):
    """GET /valves/{id} is memoised per revision: each change shows at once."""
    create_valve(client, "BV-1")
    first = client.get("/valves/BV-1").json()  # now memoised
    assert (first["position"], first["revision"]) == ("left main gear", 0)
    r = client.patch("/valves/BV-1", json={"position": "right main gear"})
    assert r.status_code == 200, r.text
    got = client.get("/valves/BV-1").json()
    assert (got["position"], got["revision"]) == ("right main gear", 1)
    r = client.patch("/valves/BV-1", json={"flight_cycles": 700})
    assert r.status_code == 200, r.text
    got = client.get("/valves/BV-1").json()
    assert (got["flight_cycles"], got["revision"]) == (700, 2)
    r = client.post("/valves/BV-1/oil-samples", json=sample("S-1", 800))
    assert r.status_code == 201, r.text
    assert client.get("/valves/BV-1").json()["revision"] == 3
    assert client.get("/valves/BV-2").status_code == 404
