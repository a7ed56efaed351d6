"""Ids in a URL path are read like ids in a body: normalised to NFKC, so a
look-alike spelling finds the stored record, and a control, zero-width or
direction character (or white space at an end) is a 422 naming the parameter."""

from __future__ import annotations

from typing import Any
from urllib.parse import quote

import pytest

from tests.app.factories import assert_envelope, create_valve, sample

FULL_WIDTH_VALVE = "ＢＶ－００４２"  # BV-0042 in full-width forms
FULL_WIDTH_REG = "Ｂ－１２３４"  # B-1234


def _url(*segments: str) -> str:
    return "/" + "/".join(quote(s, safe="") for s in segments)


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_full_width_path_id_finds_the_stored_valve_and_aircraft(client: Any) -> None:
    r = client.post(
        "/aircraft",
        json={"registration": "B-1234", "aircraft_type": "A320", "flight_cycles": 0},
    )
    assert r.status_code == 201, r.text
    create_valve(client, "BV-0042")
    r = client.get(_url("valves", FULL_WIDTH_VALVE))
    assert r.status_code == 200, r.text
    assert r.json()["valve_id"] == "BV-0042"
    # a write through the look-alike path lands on the stored valve
    r = client.post(
        _url("valves", FULL_WIDTH_VALVE, "oil-samples"), json=sample("S-1", 0, 6)
    )
    assert r.status_code == 201, r.text
    listed = client.get("/valves/BV-0042/oil-samples").json()
    assert [s["sample_id"] for s in listed["data"]] == ["S-1"]
    assert client.get(_url("valves", FULL_WIDTH_VALVE, "oil-samples")).json() == listed
    r = client.get(_url("aircraft", FULL_WIDTH_REG))
    assert r.status_code == 200, r.text
    assert r.json()["registration"] == "B-1234"
    r = client.get(_url("aircraft", FULL_WIDTH_REG, "counter-readings"))
    assert r.status_code == 200, r.text
    assert r.json() == client.get("/aircraft/B-1234/counter-readings").json()


@pytest.mark.parametrize(
    ("bad", "says"),
    [
        ("BV-\u200b0042", "U+200B"),  # zero-width space
        ("BV-0042\u200f", "U+200F"),  # right-to-left mark
        ("\u202eBV-0042", "U+202E"),  # right-to-left override
        ("BV-0042\x07", ""),  # a control character
        ("BV-0042 ", "white space"),
    ],
)
@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_path_id_with_a_refused_character_is_a_422_naming_it(
    client: Any, bad: str, says: str
) -> None:
    create_valve(client, "BV-0042")
    for method, segments, param in (
        ("GET", ("valves", bad), "valve_id"),
        ("GET", ("valves", bad, "remaining-life"), "valve_id"),
        ("POST", ("valves", bad, "oil-samples"), "valve_id"),
        ("GET", ("aircraft", bad), "registration"),
    ):
        kw = {"json": sample("S-9", 0, 6)} if method == "POST" else {}
        r = client.request(method, _url(*segments), **kw)
        body = assert_envelope(r, 422)
        assert body["fields"][0]["loc"][-1] == param, body
        assert says in body["fields"][0]["msg"], body
    assert client.get("/valves/BV-0042/oil-samples").json()["count"] == 0
