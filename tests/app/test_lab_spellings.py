"""Lab files with the class and standard spellings labs use, Greek-mu count
headers, and errors that quote the offending value and list the columns not
recognised. Through the real HTTP stack on SQLite and PostgreSQL."""

from __future__ import annotations

from typing import Any

import pytest

from tests.app.factories import assert_envelope, create_valve

HEADER = "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,class\n"


def _post_csv(client: Any, text: str) -> Any:
    return client.post(
        "/oil-samples/batch",
        content=text.encode(),
        headers={"content-type": "text/csv"},
    )


@pytest.mark.parametrize(
    ("standard", "cell", "stored_standard", "stored_class"),
    [
        ("NAS1638", "NAS 7", "NAS1638", "7"),
        ("NAS1638", "NAS1638 class 7", "NAS1638", "7"),
        ("NAS1638", "Class 7", "NAS1638", "7"),
        ("NAS1638", "07", "NAS1638", "7"),
        ("ISO 4406:1999", "18/16/13", "ISO4406", "18/16/13"),
        ("ISO 4406:2021", "18/16/13", "ISO4406", "18/16/13"),
        ("AS4059F", "7", "AS4059", "7"),
        ("SAE AS4059 Rev F", "7B", "AS4059", "7B"),
    ],
)
def test_class_and_standard_spellings_are_read(
    client: Any, standard: str, cell: str, stored_standard: str, stored_class: str
) -> None:
    create_valve(client, "BV-SP")
    r = _post_csv(
        client, HEADER + f"BV-SP,SP-1,2026-01-10T09:00:00Z,0,{standard},{cell}\n"
    )
    assert r.status_code == 201, r.text
    (got,) = client.get("/valves/BV-SP/oil-samples").json()["data"]
    assert (got["contamination_standard"], got["contamination_class"]) == (
        stored_standard,
        stored_class,
    )


def test_greek_mu_and_micro_sign_count_headers_are_counts(client: Any) -> None:
    create_valve(client, "BV-MU")
    sizes = ("5-15", "15-25", "25-50", "50-100", ">100")
    header = "valve_id,sample_id,sampled_at,flight_cycles,standard," + ",".join(
        f"{s} {'μm' if n % 2 else 'µm'}" for n, s in enumerate(sizes)
    )
    row = "BV-MU,MU-1,2026-01-10T09:00:00Z,0,NAS1638,16000,2850,506,90,16"
    r = _post_csv(client, header + "\n" + row + "\n")
    assert r.status_code == 201, r.text
    assert r.json()["metadata_columns"] == []
    (got,) = client.get("/valves/BV-MU/oil-samples").json()["data"]
    assert got["particle_counts_per_100ml"]["15-25"] == 2850.0
    assert got["contamination_class"] == "6"


def test_errors_quote_the_value_and_list_unrecognised_columns(client: Any) -> None:
    create_valve(client, "BV-ER")
    r = _post_csv(client, HEADER + "BV-ER,ER-1,2026-01-10T09:00:00Z,11 073,NAS1638,7\n")
    body = assert_envelope(r, 422)
    assert "'11 073'" in body["fields"][0]["msg"], body
    header = "valve_id,sample_id,sampled_at,flight_cycles,standard,5-15 mu,Klasse\n"
    r = _post_csv(
        client, header + "BV-ER,ER-2,2026-01-10T09:00:00Z,0,NAS1638,16000,7\n"
    )
    body = assert_envelope(r, 422)
    msg = " ".join(f["msg"] for f in body["fields"])
    assert "columns not recognised" in msg, body
    assert "'5-15 mu'" in msg
    assert "'Klasse'" in msg
    assert client.get("/valves/BV-ER/oil-samples").json()["data"] == []


def test_dates_a_day_decides_and_per_request_order_and_zone(client: Any) -> None:
    create_valve(client, "BV-DT")
    std = "valve_id,sample_id,sampled_at,flight_cycles,standard,class\n"
    # 29/01/2024: the day above 12 decides, whatever the order
    r = _post_csv(client, std + "BV-DT,DT-1,29/01/2024 08:00,0,NAS1638,7\n")
    assert r.status_code == 201, r.text
    # 02/05/2024 is ambiguous: a clear 422 quoting it, unless the request says
    body = assert_envelope(
        _post_csv(client, std + "BV-DT,DT-2,02/05/2024 08:00,100,NAS1638,7\n"), 422
    )
    assert "'02/05/2024 08:00'" in body["fields"][0]["msg"]
    assert "date_order" in body["fields"][0]["msg"]
    r = client.post(
        "/oil-samples/batch?date_order=month-first&timezone=America/Chicago",
        content=(std + "BV-DT,DT-2,02/05/2024 08:00,100,NAS1638,7\n").encode(),
        headers={"content-type": "text/csv"},
    )
    assert r.status_code == 201, r.text
    assert (r.json()["date_order"], r.json()["lab_timezone"]) == (
        "month-first",
        "America/Chicago",
    )
    first, second = client.get("/valves/BV-DT/oil-samples").json()["data"]
    assert first["sampled_at"].startswith("2024-01-29T08:00:00")
    # 5 February 08:00 in Chicago (CST, UTC-6) is 14:00 UTC
    assert second["sampled_at"].startswith("2024-02-05T14:00:00")
    body = assert_envelope(
        client.post(
            "/oil-samples/batch?timezone=Mars/Olympus",
            content=(std + "BV-DT,DT-3,2024-02-01,200,NAS1638,7\n").encode(),
            headers={"content-type": "text/csv"},
        ),
        422,
    )
    assert "'Mars/Olympus'" in body["detail"]


def test_a_resent_file_names_each_differing_field(client: Any) -> None:
    create_valve(client, "BV-RS")
    head = "valve_id,sample_id,sampled_at,flight_cycles,standard,class,Comment\n"
    first = "BV-RS,RS-1,2026-01-10T09:00:00Z,500,NAS1638,7,as received\n"
    assert _post_csv(client, head + first).status_code == 201
    assert _post_csv(client, head + first).json()["unchanged"] == 1
    # one class changed: the 409 names the class with both values
    body = assert_envelope(
        _post_csv(client, head + first.replace(",7,", ",8,")), 409, "SampleConflict"
    )
    assert "contamination_class: stored '7', sent '8'" in body["detail"], body
    assert [f["loc"] for f in body["fields"]] == [[0, "contamination_class"]]
    # a corrected comment only: refused, never silently dropped
    body = assert_envelope(
        _post_csv(client, head + first.replace("as received", "re-tested")), 409
    )
    assert "lab_metadata: stored {'Comment': 'as received'}" in body["detail"]
    assert "sent {'Comment': 're-tested'}" in body["detail"]
    (got,) = client.get("/valves/BV-RS/oil-samples").json()["data"]
    assert got["contamination_class"] == "7"
