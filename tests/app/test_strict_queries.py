"""Strict query strings: an unknown query parameter is a 422 naming it, everywhere;
the fleet's filters filter."""

from __future__ import annotations

import re

from tests.app.factories import assert_envelope, create_valve, sample


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "X-1", path)


def test_every_path_refuses_an_unknown_query_parameter(client):
    create_valve(client, "X-1")
    schema = client.get("/openapi.json").json()
    checked = 0
    for path, operations in schema["paths"].items():
        for method in operations:
            if method not in {"get", "post", "patch", "put", "delete"}:
                continue
            # writes carry a JSON body (without a Content-Type they are a 415)
            body_kw = {"json": {}} if method in {"post", "patch", "put"} else {}
            r = client.request(
                method, _concrete(path), params={"bogus_filter": "1"}, **body_kw
            )
            body = assert_envelope(r, 422, "UnprocessableInput")
            assert ["query", "bogus_filter"] in [f["loc"] for f in body["fields"]], (
                path,
                body,
            )
            assert "bogus_filter" in body["detail"]
            checked += 1
    assert checked >= 15
    # the pages (outside the schema) are strict too
    for page in ("/ui/fleet", "/ui/valves/X-1"):
        r = client.get(page, params={"sort_by": "x"})
        assert r.status_code == 422, page


def test_known_parameters_still_pass_and_several_unknown_are_all_named(client):
    create_valve(client, "X-1")
    assert client.get("/valves", params={"limit": 5}).status_code == 200
    r = client.get("/valves", params={"limit": 5, "aircraft": "B-1", "sort": "id"})
    body = assert_envelope(r, 422, "UnprocessableInput")
    assert [f["loc"] for f in body["fields"]] == [
        ["query", "aircraft"],
        ["query", "sort"],
    ]
    assert "aircraft_registration" in body["fields"][0]["msg"]


def test_fleet_filters_by_aircraft_position_and_type(client):
    layout = [
        ("V1", "B-6030", "left main gear", "nfpsv-paper", 9),
        ("V2", "B-6030", "right main gear", "nfpsv-paper", 7),
        ("V3", "B-6021", "left main gear", "nfpsv-paper", 8),
        ("V4", "B-6021", "left main gear", "nfpsv-steel", 6),
    ]
    for vid, reg, pos, vtype, level in layout:
        create_valve(
            client, vid, aircraft_registration=reg, position=pos, valve_type=vtype
        )
        r = client.post(
            "/oil-samples/batch",
            json={"samples": [sample(f"{vid}-0", 0, level, valve_id=vid)]},
        )
        assert r.status_code == 201, r.text
    create_valve(client, "V5", aircraft_registration="B-6030")

    def ids(**params):
        r = client.get("/fleet/remaining-life", params=params)
        assert r.status_code == 200, r.text
        return r.json()

    everything = ids()
    assert {e["valve_id"] for e in everything["data"]} == {"V1", "V2", "V3", "V4"}
    b6030 = ids(aircraft_registration="B-6030")
    assert [e["valve_id"] for e in b6030["data"]] == ["V1", "V2"]
    assert b6030["valves_without_samples"] == 1
    assert all(e["aircraft_registration"] == "B-6030" for e in b6030["data"])
    left = ids(position="left main gear")
    assert [e["valve_id"] for e in left["data"]] == ["V1", "V3", "V4"]
    steel = ids(valve_type="nfpsv-steel", position="left main gear")
    assert [e["valve_id"] for e in steel["data"]] == ["V4"]
    assert ids(aircraft_registration="B-0000")["data"] == []
    # the same answer per valve as unfiltered
    by_id = {e["valve_id"]: e for e in everything["data"]}
    for e in b6030["data"]:
        assert e == by_id[e["valve_id"]]
