"""Identifiers have one spelling, timestamps are ISO 8601 text, ``supersedes``
obeys the void rules, and CSV cells never start a formula."""

from __future__ import annotations

import pytest

from app.core.csv_guard import guard_text, needs_guard
from app.core.identifiers import is_canonical, normalise_identifier
from tests.app.factories import assert_envelope, create_valve, sample

LOOK_ALIKES_REFUSED = [
    ("BV-0042 ", "white space"),
    (" BV-0042", "white space"),
    ("BV\u200b0042", "U+200B"),
    ("BV\u200e0042", "U+200E"),
    ("BV\u202e0042", "U+202E"),
    ("BV-0042\r\n", "white space"),
    ("BV\n0042", "U+000A"),
    ("\ufeffBV-0042", "U+FEFF"),
    ("a/b", "'/'"),
    (".", "'.'"),
    ("..", "'.'"),
    ("", "empty"),
]


@pytest.mark.parametrize(("text", "why"), LOOK_ALIKES_REFUSED)
def test_a_look_alike_identifier_is_refused_saying_why(text, why):
    with pytest.raises(ValueError, match=why.replace("+", r"\+").replace(".", r"\.")):
        normalise_identifier(text)


def test_compatibility_forms_are_the_plain_id():
    assert normalise_identifier("ＢＶ－００４２") == "BV-0042"
    assert normalise_identifier("BV-0042") == "BV-0042"
    assert normalise_identifier("...") == "..."  # an ordinary path segment
    assert is_canonical("BV-0042")
    assert not is_canonical("ＢＶ－００４２")
    assert not is_canonical("BV-0042 ")


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_full_width_valve_id_is_the_same_valve(client):
    create_valve(client, "BV-0042")
    r = client.post(
        "/valves",
        json={
            "valve_id": "ＢＶ－００４２",
            "valve_type": "nfpsv-paper",
            "aircraft_registration": "B-1234",
            "position": "left main gear",
            "flight_cycles_at_install": 0,
            "initial_clearance_um": 50.0,
        },
    )
    # one id: the second POST is a re-send of the first, never a second valve
    assert r.status_code in (200, 201, 409), r.text
    listed = client.get("/valves").json()["data"]
    assert [v["valve_id"] for v in listed] == ["BV-0042"]


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
@pytest.mark.parametrize("text", [t for t, _ in LOOK_ALIKES_REFUSED])
def test_valve_ids_and_registrations_that_look_alike_are_422(client, text):
    r = client.post("/valves", json={"valve_id": text})
    body = assert_envelope(r, 422)
    assert body["fields"][0]["loc"][-1] == "valve_id"
    r = client.post(
        "/aircraft",
        json={
            "registration": text,
            "aircraft_type": "A320",
            "systems": ["brake"],
            "flight_cycles": 0,
        },
    )
    body = assert_envelope(r, 422)
    assert body["fields"][0]["loc"][-1] == "registration"
    assert client.get("/valves").json()["data"] == []


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
@pytest.mark.parametrize("stamp", ["20260110", "12", 12, 1768035600.0, "2026-01-10"])
def test_a_timestamp_is_iso_8601_text_never_a_number(client, stamp):
    create_valve(client, "T-1")
    body = sample("T-1-a", 0) | {"sampled_at": stamp}
    r = client.post("/valves/T-1/oil-samples", json=body)
    err = assert_envelope(r, 422)
    assert err["fields"][0]["loc"][-1] == "sampled_at"
    r = client.post(
        "/valves/T-1/measurements",
        json={
            "measurement_id": "M-1",
            "kind": "clearance_um",
            "value": 51.0,
            "flight_cycles": 10,
            "measured_at": stamp,
            "source": "bench",
        },
    )
    err = assert_envelope(r, 422)
    assert err["fields"][0]["loc"][-1] == "measured_at"
    r = client.patch("/aircraft/B-1234", json={"flight_cycles": 10, "read_at": stamp})
    err = assert_envelope(r, 422)
    assert err["fields"][0]["loc"][-1] == "read_at"
    # nothing was stored as 1970
    assert client.get("/valves/T-1/oil-samples").json()["data"] == []


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_an_iso_timestamp_with_an_offset_is_read_in_utc(client):
    create_valve(client, "T-2")
    body = sample("T-2-a", 0) | {"sampled_at": "2026-01-10T09:00:00+01:00"}
    assert client.post("/valves/T-2/oil-samples", json=body).status_code == 201
    (stored,) = client.get("/valves/T-2/oil-samples").json()["data"]
    assert stored["sampled_at"].startswith("2026-01-10T08:00:00")


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_duty_current_is_a_strict_number(client):
    client.post(
        "/aircraft",
        json={
            "registration": "B-D1",
            "aircraft_type": "A320",
            "systems": ["brake"],
            "flight_cycles": 0,
        },
    )
    seg = {"name": "landing", "current_ma": True, "time_s": 10.0}
    r = client.put("/aircraft/B-D1/duty", json={"segments": [seg]})
    err = assert_envelope(r, 422)
    assert err["fields"][0]["loc"][-1] == "current_ma"
    seg["current_ma"] = "60"
    assert_envelope(client.put("/aircraft/B-D1/duty", json={"segments": [seg]}), 422)


KEYS = "lims:lab:S-LAB,lims2:lab:S-LAB2,shop1:shop+lab:S-SHOP,rec:records:S-REC"


def _h(secret: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {secret}"}


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"], indirect=True)
def test_supersedes_obeys_the_void_rules(make_client):
    client = make_client(api_keys=KEYS)
    for v in ("S-1", "S-2"):
        r = client.post(
            "/valves",
            json={"valve_id": v, "flight_cycles_at_install": 0},
            headers=_h("S-REC"),
        )
        assert r.status_code == 201, r.text
    r = client.post(
        "/valves/S-1/oil-samples", json=sample("A-1", 100, 6), headers=_h("S-LAB")
    )
    assert r.status_code == 201, r.text
    # another lab key, on another valve: may not void A-1 by naming it
    r = client.post(
        "/valves/S-2/oil-samples",
        json=sample("B-1", 200, 9) | {"supersedes": "A-1"},
        headers=_h("S-LAB2"),
    )
    assert "supersede" in assert_envelope(r, 403, "Forbidden")["detail"]
    # nor on the same valve
    r = client.post(
        "/valves/S-1/oil-samples",
        json=sample("B-2", 200, 9) | {"supersedes": "A-1"},
        headers=_h("S-LAB2"),
    )
    assert_envelope(r, 403, "Forbidden")
    # a key that may void any sample, but on another valve: 422
    r = client.post(
        "/valves/S-2/oil-samples",
        json=sample("B-3", 200, 9) | {"supersedes": "A-1"},
        headers=_h("S-SHOP"),
    )
    body = assert_envelope(r, 422)
    assert body["fields"][0]["loc"][-1] == "supersedes"
    # never itself
    r = client.post(
        "/valves/S-1/oil-samples",
        json=sample("A-2", 300, 7) | {"supersedes": "A-2"},
        headers=_h("S-LAB"),
    )
    assert_envelope(r, 422)
    samples = client.get("/valves/S-1/oil-samples").json()["data"]
    assert [(s["sample_id"], s["voided"]) for s in samples] == [("A-1", False)]
    assert client.get("/valves/S-2/oil-samples").json()["data"] == []
    # its own key on the same valve, and the shop key: allowed
    r = client.post(
        "/valves/S-1/oil-samples",
        json=sample("A-1b", 100, 7) | {"supersedes": "A-1"},
        headers=_h("S-LAB"),
    )
    assert r.status_code == 201, r.text
    r = client.post(
        "/valves/S-1/oil-samples",
        json=sample("A-1c", 100, 8) | {"supersedes": "A-1b"},
        headers=_h("S-SHOP"),
    )
    assert r.status_code == 201, r.text
    samples = {
        s["sample_id"]: s for s in client.get("/valves/S-1/oil-samples").json()["data"]
    }
    assert samples["A-1"]["void_reason"] == "superseded by A-1b"
    assert samples["A-1b"]["void_reason"] == "superseded by A-1c"
    assert samples["A-1c"]["voided"] is False


@pytest.mark.parametrize(
    ("text", "guarded"),
    [
        ("=1+1", "'=1+1"),
        (" =1+1", "' =1+1"),
        ("\t=1+1", "'\t'=1+1"),
        ("x;=1+1", "x;'=1+1"),
        ("x; +1", "x;' +1"),
        ("@SUM(A1)", "'@SUM(A1)"),
        ("-2+3", "'-2+3"),
        ("\uff1d1+1", "'\uff1d1+1"),
        ("left main gear", "left main gear"),
        ("B-1234", "B-1234"),
        ("a=b", "a=b"),
    ],
)
def test_the_formula_guard_covers_every_leading_form(text, guarded):
    assert guard_text(text) == guarded
    assert needs_guard(text) == (text != guarded)
    assert not needs_guard(guarded.replace("'", "x"))
