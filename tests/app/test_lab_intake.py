"""Lab files as labs write them: delimiters, decimal commas, BOM, aliases, lab
metadata, zone-less and day-first dates, ISO 4406 two-number codes, AS4059 per-size
classes, and errors by CSV line, sample id and column. Through the real HTTP stack
on SQLite and PostgreSQL."""

from __future__ import annotations

from pathlib import Path

from tests.app.factories import assert_envelope, create_valve

LAB_FILES = Path(__file__).resolve().parents[2] / "docs" / "lab-files"
HAMBURG_ALIASES = {
    "Ventil": "valve_id",
    "Probe-Nr": "sample_id",
    "Entnahme": "sampled_at",
    "Zyklen": "flight_cycles",
    "Norm": "contamination_standard",
    "Klasse": "contamination_class",
}


def _post_csv(client, body):
    data = body if isinstance(body, bytes) else body.encode()
    return client.post(
        "/oil-samples/batch", content=data, headers={"content-type": "text/csv"}
    )


def _samples(client, valve_id="BV-0043"):
    return client.get(f"/valves/{valve_id}/oil-samples").json()["data"]


def test_hamburg_file_semicolon_bom_decimal_comma_day_first_berlin(make_client):
    client = make_client(
        lab_timezone="Europe/Berlin",
        lab_date_order="day-first",
        lab_column_aliases=HAMBURG_ALIASES,
    )
    create_valve(client, "BV-0043")
    body = (LAB_FILES / "hamburg-semicolon.csv").read_bytes()
    assert body.startswith(b"\xef\xbb\xbf")
    r = _post_csv(client, body)
    assert r.status_code == 201, r.text
    assert r.json() == {
        "created": 2,
        "unchanged": 0,
        "metadata_columns": ["Labor", "Wasser_ppm", "Bemerkung"],
        "lab_timezone": "Europe/Berlin",
        "date_order": "day-first",
        "delimiter": ";",
    }
    first, second = _samples(client)
    # 05.02.2026 10:00 in Berlin (CET, UTC+1) is 09:00 UTC; a date alone is midnight
    assert first["sampled_at"].startswith("2026-02-05T09:00:00")
    assert second["sampled_at"].startswith("2026-03-04T23:00:00")
    assert first["contamination_standard"] == "NAS1638"
    assert first["particle_counts_per_100ml"]["15-25"] == 2850.0  # "2850,0"
    assert first["contamination_class"] == "6"  # derived from NAS 1638 class 6 limits
    assert second["contamination_standard"] == "GJB420B"
    assert second["level"] == 7.0
    assert first["lab_metadata"] == {
        "Labor": "Labor Hamburg",
        "Wasser_ppm": "112,5",
        "Bemerkung": "Probe trüb",
    }
    assert second["lab_metadata"] == {"Labor": "Labor Hamburg", "Wasser_ppm": "98,0"}
    again = _post_csv(client, body)
    assert again.json()["unchanged"] == 2


def test_day_first_is_never_guessed_and_errors_name_line_sample_and_column(
    make_client,
):
    client = make_client(lab_column_aliases=HAMBURG_ALIASES)
    create_valve(client, "BV-0043")
    body = (LAB_FILES / "hamburg-semicolon.csv").read_bytes()
    r = _post_csv(client, body)
    out = assert_envelope(r, 422, "UnprocessableInput")
    dated = [f for f in out["fields"] if f["loc"][1:] == ["sampled_at"]]
    assert [(f["loc"][0], f["line"], f["sample_id"], f["column"]) for f in dated] == [
        (0, 2, "DE-2026-0101", "Entnahme"),
        (1, 3, "DE-2026-0102", "Entnahme"),
    ]
    assert "VALVE_LIFE_LAB_DATE_ORDER=day-first" in dated[0]["msg"]
    assert "line 2" in out["detail"]
    assert _samples(client) == []  # all or nothing


def test_acme_file_tab_builtin_aliases_iso_two_numbers_as4059_per_size(client):
    create_valve(client, "BV-0043")
    r = _post_csv(client, (LAB_FILES / "acme-tab.csv").read_bytes())
    assert r.status_code == 201, r.text
    assert r.json()["delimiter"] == "tab"
    assert r.json()["metadata_columns"] == ["Lab", "Comment"]
    assert r.json()["lab_timezone"] == "UTC"
    iso, as4059 = _samples(client)
    assert iso["sampled_at"].startswith("2026-02-05T10:00:00")
    assert iso["contamination_standard"] == "ISO4406"
    assert iso["contamination_class"] == "-/16/13"
    assert as4059["sampled_at"].startswith("2026-03-05T00:00:00")
    assert as4059["contamination_standard"] == "AS4059"
    assert as4059["contamination_class"] == "8B"  # the highest per-size class
    assert as4059["level"] == 8.0
    assert as4059["lab_metadata"] == {
        "Lab": "Acme Fluid Labs",
        "Comment": "resample requested",
        "contamination_class as reported": "7A/8B/7C/6D",
    }
    assert iso["lab_metadata"] == {"Lab": "Acme Fluid Labs"}


def test_mistyped_counts_column_is_listed_as_metadata(client):
    create_valve(client, "BV-1")
    text = (
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        "contamination_class,particle_count_per_100ml.5-15,lab\n"
        "BV-1,S-1,2026-01-05T10:00:00Z,100,GJB420B,6,16000,L1\n"
    )
    r = _post_csv(client, text)
    assert r.status_code == 201, r.text
    assert r.json()["metadata_columns"] == ["particle_count_per_100ml.5-15", "lab"]
    (s,) = _samples(client, "BV-1")
    assert s["particle_counts_per_100ml"] is None
    assert s["lab_metadata"] == {"particle_count_per_100ml.5-15": "16000", "lab": "L1"}


def test_store_errors_carry_line_sample_and_column_and_nothing_is_stored(client):
    create_valve(client, "BV-1")
    text = (
        "Valve ID;Sample ID;Sampled At;Flight Cycles;Contamination Standard;"
        "Contamination Class;water_ppm\n"
        "\n"
        "BV-1;S-1;2026-01-05 10:00;100;GJB420B;6;80,5\n"
        "BV-9;S-2;2026-01-06 10:00;200;GJB420B;6;81\n"
    )
    out = assert_envelope(_post_csv(client, text), 404, "ValveNotFound")
    (f,) = out["fields"]
    assert f["loc"] == [1, "valve_id"]
    assert (f["line"], f["sample_id"], f["column"]) == (4, "S-2", "Valve ID")
    assert _samples(client, "BV-1") == []
    bad = (
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        "contamination_class\n"
        "BV-1,S-1,2026-01-05T10:00:00Z,100,ISO 9999,6\n"
        "BV-1,S-2,2026-01-06T10:00:00Z,x,GJB420B,6\n"
    )
    out = assert_envelope(_post_csv(client, bad), 422)
    got = [
        (f["loc"][:2], f["line"], f["sample_id"], f["column"]) for f in out["fields"]
    ]
    assert got == [
        ([0, "contamination_standard"], 2, "S-1", "contamination_standard"),
        ([1, "flight_cycles"], 3, "S-2", "flight_cycles"),
    ]


def test_header_problems_and_json_keeps_zoned_times(client):
    create_valve(client, "BV-1")
    r = _post_csv(client, "valve_id,sample,sample_no,flight_cycles\nBV-1,a,b,1\n")
    out = assert_envelope(r, 422)
    assert "'sample' and 'sample_no' both give sample_id" in out["detail"]
    assert out["fields"][0]["line"] == 1
    naive = {
        "samples": [
            {
                "valve_id": "BV-1",
                "sample_id": "J-1",
                "sampled_at": "2026-02-05 10:00:00",
                "flight_cycles": 1,
                "contamination_standard": "GJB420B",
                "contamination_class": "6",
            }
        ]
    }
    assert_envelope(client.post("/oil-samples/batch", json=naive), 422)
    assert _samples(client, "BV-1") == []


def test_unknown_lab_timezone_is_named(make_client):
    client = make_client(lab_timezone="Mars/Olympus_Mons")
    create_valve(client, "BV-1")
    text = (
        "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
        "contamination_class\nBV-1,S-1,2026-01-05,100,GJB420B,6\n"
    )
    out = assert_envelope(_post_csv(client, text), 422)
    assert "VALVE_LIFE_LAB_TIMEZONE='Mars/Olympus_Mons'" in out["detail"]
