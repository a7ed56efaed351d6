"""Measurement batches and counter imports are read as streams: the header (or
the JSON object's key) first, and no further than the row or item after the
limit; a valid batch is stored all or nothing."""

from __future__ import annotations

import json
from typing import Any

import pytest

from app.core.errors import PayloadTooLarge, UnprocessableInput
from app.prognosis import measurements
from app.records import counter_import
from app.schemas.records import MAX_IMPORT_READINGS
from tests.app.factories import assert_envelope, create_valve
from tests.app.test_batch_stream import CountingBody

T = "2026-08-05T10:00:00Z"
M_HEADER = "measurement_id,valve_id,kind,value,flight_cycles,measured_at,source\n"


def _m_csv(n: int, valve_id: str = "BV-1") -> bytes:
    rows = "".join(
        f"M-{i},{valve_id},clearance_um,55,{4000 + i},{T},inspection\n"
        for i in range(n)
    )
    return (M_HEADER + rows).encode()


def _m_json(n: int, valve_id: str = "BV-1") -> bytes:
    item = {
        "valve_id": valve_id,
        "kind": "clearance_um",
        "value": 55.0,
        "measured_at": T,
        "source": "inspection",
    }
    return json.dumps(
        {
            "measurements": [
                item | {"measurement_id": f"M-{i}", "flight_cycles": 4000 + i}
                for i in range(n)
            ]
        }
    ).encode()


def _c_csv(n: int) -> bytes:
    rows = "".join(f"B-{i},{100 + i}\n" for i in range(n))
    return ("registration,flight_cycles\n" + rows).encode()


def _c_json(n: int) -> bytes:
    return json.dumps(
        {
            "readings": [
                {"registration": f"B-{i}", "flight_cycles": 100 + i} for i in range(n)
            ]
        }
    ).encode()


# ------------------------------------------------------------ the parsers alone
@pytest.mark.parametrize(
    "parse",
    [
        measurements.parse_csv_batch,
        lambda body, _n: counter_import.parse_counter_import(body, "text/csv"),
    ],
)
def test_a_16_mib_csv_with_a_wrong_header_is_refused_at_its_header(parse):
    data = b"a,b\n" + b"1,2\n" * (4 * 1024 * 1024)
    assert len(data) > 16 * 1024 * 1024
    body = CountingBody(data)
    with pytest.raises(UnprocessableInput, match="CSV header") as caught:
        parse(body, 50_000)
    assert caught.value.fields[0]["loc"][-1] == "header"
    assert body.bytes_read <= 256 * 1024  # a read block or so, not 16 MiB


@pytest.mark.parametrize(
    ("parse", "key"),
    [
        (measurements.parse_json_batch, "measurements"),
        (
            lambda body, _n: counter_import.parse_counter_import(
                body, "application/json"
            ),
            "readings",
        ),
    ],
)
def test_a_16_mib_json_body_with_another_key_is_refused_at_once(parse, key):
    data = b'{"rows": [' + b"[1,2]," * (3 * 1024 * 1024) + b"[1]]}"
    body = CountingBody(data)
    with pytest.raises(UnprocessableInput, match=f"must hold '{key}'"):
        parse(body, 50_000)
    assert body.bytes_read <= 128 * 1024


@pytest.mark.parametrize("make", [_m_csv, _m_json])
def test_a_measurement_batch_over_the_limit_stops_while_reading(make):
    data = make(5_000)
    body = CountingBody(data)
    parse = (
        measurements.parse_csv_batch
        if make is _m_csv
        else measurements.parse_json_batch
    )
    with pytest.raises(PayloadTooLarge, match="more than 100 measurements"):
        parse(body, 100)
    assert body.bytes_read < len(data) / 4
    assert len(parse(make(100), 100)) == 100  # at the limit: read whole


@pytest.mark.parametrize(
    ("make", "content_type"), [(_c_csv, "text/csv"), (_c_json, "application/json")]
)
def test_a_counter_import_over_the_limit_stops_at_the_next_reading(make, content_type):
    over = make(MAX_IMPORT_READINGS + 1)
    body = CountingBody(over + b" " * (4 * 1024 * 1024))  # more behind the limit
    with pytest.raises(PayloadTooLarge, match=f"more than {MAX_IMPORT_READINGS}"):
        counter_import.parse_counter_import(body, content_type)
    assert body.bytes_read < len(over) + 256 * 1024
    batch = counter_import.parse_counter_import(make(3), content_type)
    assert [r.flight_cycles for r in batch.readings] == [100, 101, 102]


def test_item_errors_name_the_item_and_field():
    bad = json.loads(_m_json(3))
    bad["measurements"][1]["value"] = "abc"
    with pytest.raises(UnprocessableInput) as caught:
        measurements.parse_json_batch(json.dumps(bad).encode(), 10)
    assert [f["loc"] for f in caught.value.fields] == [["measurements", 1, "value"]]
    with pytest.raises(UnprocessableInput, match="at least 1"):
        measurements.parse_json_batch(b'{"measurements": []}', 10)
    with pytest.raises(UnprocessableInput) as caught:
        counter_import.parse_counter_import(
            b"registration,flight_cycles\nB-1,12x\n", "text/csv"
        )
    assert [f["loc"] for f in caught.value.fields] == [["readings", 0, "flight_cycles"]]
    with pytest.raises(UnprocessableInput, match="at least 1"):
        counter_import.parse_counter_import(b'{"readings": []}', "application/json")


# ------------------------------------------------------- through the HTTP stack
@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_measurement_batches_stream_through_the_route(make_client: Any) -> None:
    c = make_client(max_batch_samples=3)
    create_valve(c, "BV-1", flight_cycles=5000)
    csv_headers = {"Content-Type": "text/csv"}
    r = c.post(
        "/measurements/batch",
        content=b"a,b\n" + b"1,2\n" * 100_000,
        headers=csv_headers,
    )
    body = assert_envelope(r, 422)
    assert body["fields"][0]["loc"] == ["body", "header"]
    assert "missing column(s)" in body["detail"]
    # one row over the limit: 413, nothing stored
    assert_envelope(
        c.post("/measurements/batch", content=_m_csv(4), headers=csv_headers), 413
    )
    assert_envelope(
        c.post(
            "/measurements/batch",
            content=_m_json(4),
            headers={"Content-Type": "application/json"},
        ),
        413,
    )
    assert c.get("/valves/BV-1/measurements").json()["count"] == 0
    # at the limit: all three stored, and the JSON re-send of them unchanged
    r = c.post("/measurements/batch", content=_m_csv(3), headers=csv_headers)
    assert r.status_code == 201, r.text
    assert r.json()["created"] == 3
    r = c.post(
        "/measurements/batch",
        content=_m_json(3),
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 201, r.text
    assert (r.json()["created"], r.json()["unchanged"]) == (0, 3)
    assert c.get("/valves/BV-1/measurements").json()["count"] == 3


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_counter_imports_stream_through_the_route(make_client: Any) -> None:
    c = make_client()
    for i in range(3):
        r = c.post(
            "/aircraft",
            json={
                "registration": f"B-{i}",
                "aircraft_type": "A320",
                "flight_cycles": 10,
            },
        )
        assert r.status_code == 201, r.text
    csv_headers = {"Content-Type": "text/csv"}
    body = assert_envelope(
        c.post(
            "/aircraft-counters",
            content=b"a,b\n" + b"1,2\n" * 100_000,
            headers=csv_headers,
        ),
        422,
    )
    assert body["fields"][0]["loc"] == ["header"]
    body = assert_envelope(
        c.post(
            "/aircraft-counters",
            content=b'{"rows": [1]}',
            headers={"Content-Type": "application/json"},
        ),
        422,
    )
    assert "must hold 'readings'" in body["detail"]
    # a bad last row: nothing of the file is stored
    assert_envelope(
        c.post(
            "/aircraft-counters", content=_c_csv(3) + b"B-0,x\n", headers=csv_headers
        ),
        422,
    )
    assert c.get("/aircraft/B-2/counter-readings").json()["count"] == 1
    r = c.post("/aircraft-counters", content=_c_csv(3), headers=csv_headers)
    assert r.status_code == 200, r.text
    assert r.json() == {"aircraft": 3, "readings": 3, "unchanged": 0}
    r = c.post(
        "/aircraft-counters",
        content=_c_json(3),
        headers={"Content-Type": "application/json"},
    )
    assert r.json() == {"aircraft": 0, "readings": 0, "unchanged": 3}
    assert c.get("/aircraft/B-2").json()["flight_cycles"] == 102


def test_a_batch_waits_for_a_slot_and_is_refused_503_when_none_frees(
    make_client: Any,
) -> None:
    """With every batch slot of the worker taken, a batch of each kind waits
    batch_wait_s and is refused 503 with Retry-After, nothing stored; once a slot
    is free the same bodies are stored."""
    c = make_client(max_concurrent_batches=1, batch_wait_s=0.2, retry_after_s=7)
    create_valve(c, "BV-1", flight_cycles=5000)
    state = c.app.state.service
    sample = {
        "valve_id": "BV-1",
        "sample_id": "S-1",
        "sampled_at": T,
        "flight_cycles": 4100,
        "contamination_standard": "GJB420B",
        "contamination_class": "7",
    }
    lab_csv = (
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        f"contamination_class\nBV-1,S-2,{T},4200,GJB420B,8\n"
    )
    posts = [
        ("/oil-samples/batch", {"json": {"samples": [sample]}}),
        (
            "/oil-samples/batch",
            {"content": lab_csv, "headers": {"content-type": "text/csv"}},
        ),
        (
            "/measurements/batch",
            {"content": _m_csv(2), "headers": {"content-type": "text/csv"}},
        ),
    ]
    with state.batch_slot():
        for path, kwargs in posts:
            r = c.post(path, **kwargs)
            body = assert_envelope(r, 503, "BatchesBusy")
            assert r.headers["retry-after"] == "7"
            assert "send it again" in body["detail"]
    assert c.get("/valves/BV-1/oil-samples").json()["count"] == 0
    assert c.get("/valves/BV-1/measurements").json()["count"] == 0
    for path, kwargs in posts:
        assert c.post(path, **kwargs).status_code == 201
    assert c.get("/valves/BV-1/oil-samples").json()["count"] == 2
    assert c.get("/valves/BV-1/measurements").json()["count"] == 2
