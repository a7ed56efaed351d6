"""Batch bodies are read as streams: the header first, and no further than the
row or item after the limit."""

from __future__ import annotations

import io
import json

import pytest

from app.core.errors import PayloadTooLarge, UnprocessableInput
from app.records import samples
from app.records.batch_stream import CsvRows, json_items
from app.records.lab_intake import LabSettings, parse_lab_csv

HEADER = (
    "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
    "contamination_class\n"
)


class CountingBody(io.BytesIO):
    """A body that counts the bytes read from it."""

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self.bytes_read = 0

    def read(self, n: int | None = -1) -> bytes:
        out = super().read(n)
        self.bytes_read += len(out)
        return out

    def readinto(self, buffer) -> int:  # type: ignore[no-untyped-def]
        n = super().readinto(buffer)
        self.bytes_read += n
        return n


def _lab_rows(n: int) -> bytes:
    rows = "".join(f"BV-1,S-{i},2026-01-10T09:00:00Z,{i},GJB420B,6\n" for i in range(n))
    return (HEADER + rows).encode()


def test_a_16_mib_file_of_a_b_rows_is_refused_at_its_header():
    data = b"a,b\n" + b"1,2\n" * (4 * 1024 * 1024)
    assert len(data) > 16 * 1024 * 1024
    body = CountingBody(data)
    with pytest.raises(UnprocessableInput) as caught:
        parse_lab_csv(body, LabSettings(), 50_000)
    assert "missing columns" in caught.value.detail
    assert caught.value.fields[0]["loc"] == ["header"]
    assert body.bytes_read <= 256 * 1024  # one read block or so, not 16 MiB


def test_a_file_over_the_row_limit_is_refused_while_reading():
    data = _lab_rows(2_000)
    body = CountingBody(data)
    with pytest.raises(PayloadTooLarge) as caught:
        parse_lab_csv(body, LabSettings(), 100)
    assert "more than 100 samples" in caught.value.detail
    assert body.bytes_read < len(data) / 2


def test_a_file_at_the_row_limit_is_read_whole():
    lab = parse_lab_csv(_lab_rows(100), LabSettings(), 100)
    assert len(lab.items) == 100
    assert [it.sample_id for it in lab.items[:2]] == ["S-0", "S-1"]
    assert lab.items[-1].flight_cycles == 99


def test_csv_rows_skip_blank_rows_keep_lines_and_drop_a_bom():
    text = '\ufeffa;b\r\n\r\n1;2\r\n;\r\n"x\ny";3\r\n'.encode()
    rows = CsvRows(io.BytesIO(text), 10)
    assert (rows.header, rows.header_line, rows.delimiter) == (["a", "b"], 1, ";")
    assert list(rows) == [(3, ["1", "2"]), (5, ["x\ny", "3"])]


def test_csv_that_is_not_utf8_or_is_empty_is_a_422():
    with pytest.raises(UnprocessableInput, match="not UTF-8"):
        CsvRows(io.BytesIO(b"valve_id,\xff\xfe\n"), 10)
    with pytest.raises(UnprocessableInput, match="no header row"):
        CsvRows(io.BytesIO(b"\n\n"), 10)


def _json_batch(n: int) -> bytes:
    item = {
        "valve_id": "BV-1",
        "sampled_at": "2026-01-10T09:00:00Z",
        "contamination_standard": "GJB420B",
        "contamination_class": "6",
    }
    return json.dumps(
        {
            "samples": [
                item | {"sample_id": f"S-{i}", "flight_cycles": i} for i in range(n)
            ]
        }
    ).encode()


def test_json_items_come_one_by_one_as_their_own_text():
    body = b' {"samples" : [ {"a": 1} , [2, 3], 12345678901234567890 ,"x"] } \n'
    got = list(json_items(io.BytesIO(body), "samples", 10))
    assert got == [
        (0, '{"a": 1}'),
        (1, "[2, 3]"),
        (2, "12345678901234567890"),
        (3, '"x"'),
    ]


def test_a_json_batch_over_the_item_limit_stops_while_reading():
    data = _json_batch(5_000)
    body = CountingBody(data)
    with pytest.raises(PayloadTooLarge, match="more than 100 samples"):
        samples.parse_json_batch(body, 100)
    assert body.bytes_read < len(data) / 4


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (b'{"rows": [1]}', "must hold 'samples'"),
        (b'[{"sample_id": 1}]', "expected a JSON object"),
        (b'{"samples": {"a": 1}}', "expected a list of samples"),
        (b'{"samples": [1 2]}', "expected ',' or ']'"),
        (b'{"samples": [1], "more": 2}', "a member besides 'samples'"),
        (b'{"samples": [1]} x', "text after the JSON object"),
        (b'{"samples": [1', "expected ',' or ']'"),
        (b'{"samples": [{"a": }]}', "invalid JSON"),
    ],
)
def test_a_json_body_that_is_not_a_batch_is_a_422(body, message):
    with pytest.raises(UnprocessableInput, match=message):
        list(json_items(io.BytesIO(body), "samples", 10))


def test_a_16_mib_json_body_with_another_key_is_refused_at_once():
    data = b'{"rows": [' + b"[1,2]," * (3 * 1024 * 1024) + b"[1]]}"
    body = CountingBody(data)
    with pytest.raises(UnprocessableInput):
        samples.parse_json_batch(body, 50_000)
    assert body.bytes_read <= 128 * 1024


def test_json_batch_errors_name_the_item_and_field():
    bad = json.loads(_json_batch(3))
    bad["samples"][1]["sampled_at"] = "20260110"
    bad["samples"][2]["flight_cycles"] = True
    with pytest.raises(UnprocessableInput) as caught:
        samples.parse_json_batch(json.dumps(bad).encode(), 10)
    locs = [f["loc"] for f in caught.value.fields]
    assert locs == [
        [1, "sampled_at"],
        [2, "flight_cycles"],
    ]
    with pytest.raises(UnprocessableInput, match="at least 1"):
        samples.parse_json_batch(b'{"samples": []}', 10)


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_the_batch_route_streams_csv_and_json(client):
    r = client.post("/valves", json={"valve_id": "BV-1", "flight_cycles_at_install": 0})
    assert r.status_code == 201, r.text
    r = client.post(
        "/oil-samples/batch",
        content=b"a,b\n" + b"1,2\n" * 100_000,
        headers={"Content-Type": "text/csv"},
    )
    assert r.status_code == 422, r.text
    assert r.json()["fields"][0]["loc"] == ["header"]
    r = client.post(
        "/oil-samples/batch",
        content=_lab_rows(3),
        headers={"Content-Type": "text/csv"},
    )
    assert r.status_code == 201, r.text
    assert r.json()["created"] == 3
    r = client.post(
        "/oil-samples/batch",
        content=_json_batch(5),
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 201, r.text
    assert r.json() == {"created": 2, "unchanged": 3}
