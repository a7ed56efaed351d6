"""Oil samples: single, JSON batch, CSV batch; all or nothing; conflicts."""

from __future__ import annotations

from tests.app.factories import assert_envelope, create_valve, sample


def _count(client, valve_id):
    return client.get(f"/valves/{valve_id}/oil-samples").json()["count"]


def test_single_sample_and_resend(client):
    create_valve(client, "BV-1")
    s = sample("LAB-1", 1200, 6)
    r = client.post("/valves/BV-1/oil-samples", json=s)
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["level"] == 6.0
    assert body["contamination_class"] == "6"
    assert body["valve_id"] == "BV-1"
    again = client.post("/valves/BV-1/oil-samples", json=s)
    assert again.status_code == 200
    other = client.post(
        "/valves/BV-1/oil-samples", json={**s, "contamination_class": "7"}
    )
    assert_envelope(other, 409, "SampleConflict")
    assert _count(client, "BV-1") == 1
    assert client.get("/valves/BV-1").json()["revision"] == 1


def test_batch_created_unchanged_and_listed_by_cycles(client):
    create_valve(client, "BV-1")
    create_valve(client, "BV-2")
    batch = [
        sample("L-3", 3000, 7, valve_id="BV-1"),
        sample("L-1", 1000, 6, valve_id="BV-1"),
        sample("L-2", 500, 6, valve_id="BV-2"),
    ]
    r = client.post("/oil-samples/batch", json={"samples": batch})
    assert r.status_code == 201, r.text
    assert r.json() == {"created": 3, "unchanged": 0}
    r = client.post(
        "/oil-samples/batch",
        json={"samples": [*batch, sample("L-4", 4000, 7, valve_id="BV-1")]},
    )
    assert r.json() == {"created": 1, "unchanged": 3}
    listed = client.get("/valves/BV-1/oil-samples").json()
    assert [s["sample_id"] for s in listed["data"]] == ["L-1", "L-3", "L-4"]


def test_batch_is_all_or_nothing(client):
    create_valve(client, "BV-1")
    good = [sample(f"L-{i}", 100 * i, 6, valve_id="BV-1") for i in range(1, 5)]
    bad_value = [
        *good,
        {**sample("L-9", 900, 6, valve_id="BV-1"), "flight_cycles": 12.5},
    ]
    body = assert_envelope(
        client.post("/oil-samples/batch", json={"samples": bad_value}), 422
    )
    assert body["fields"][0]["loc"][:2] == [4, "flight_cycles"]
    bad_class = [*good, sample("L-9", 900, 99, valve_id="BV-1")]
    body = assert_envelope(
        client.post("/oil-samples/batch", json={"samples": bad_class}), 422
    )
    assert body["fields"][0]["loc"] == [4, "contamination_class"]
    unknown_valve = [*good, sample("L-9", 900, 6, valve_id="BV-404")]
    body = assert_envelope(
        client.post("/oil-samples/batch", json={"samples": unknown_valve}),
        404,
        "ValveNotFound",
    )
    assert body["fields"][0]["loc"] == [4, "valve_id"]
    assert _count(client, "BV-1") == 0


def test_strict_types(client):
    create_valve(client, "BV-1")
    base = sample("L-1", 100, 6)
    for field, value in [
        ("flight_cycles", True),
        ("flight_cycles", "100"),
        ("flight_cycles", 100.5),
        ("sampled_at", 0),
        ("sampled_at", "2026-01-01"),
        ("contamination_standard", "ISO 9999"),
        ("contamination_class", 6),
        ("extra", 1),
    ]:
        r = client.post("/valves/BV-1/oil-samples", json={**base, field: value})
        assert r.status_code == 422, (field, value, r.text)
        assert_envelope(r, 422)
    no_class = {k: v for k, v in base.items() if k != "contamination_class"}
    assert_envelope(client.post("/valves/BV-1/oil-samples", json=no_class), 422)
    assert _count(client, "BV-1") == 0


def test_class_from_counts_and_disagreement(client):
    create_valve(client, "BV-1")
    counts = {"5-15": 16000, "15-25": 2850, "25-50": 506, "50-100": 90, ">100": 16}
    s = sample("L-1", 100, 6, contamination_standard="NAS1638")
    del s["contamination_class"]
    s["particle_counts_per_100ml"] = counts
    r = client.post("/valves/BV-1/oil-samples", json=s)
    assert r.status_code == 201, r.text
    assert r.json()["contamination_class"] == "6"
    assert r.json()["particle_counts_per_100ml"]["5-15"] == 16000
    wrong = {**s, "sample_id": "L-2", "flight_cycles": 200, "contamination_class": "9"}
    body = assert_envelope(client.post("/valves/BV-1/oil-samples", json=wrong), 422)
    assert body["fields"][0]["loc"] == ["contamination_class"]
    bad = {**s, "sample_id": "L-3", "particle_counts_per_100ml": {"5-15": -1}}
    assert_envelope(client.post("/valves/BV-1/oil-samples", json=bad), 422)
    iso = sample("L-4", 300, 6, contamination_standard="ISO4406")
    del iso["contamination_class"]
    iso["particle_counts_per_100ml"] = {">4": 640000, ">6": 320000, ">14": 40000}
    r = client.post("/valves/BV-1/oil-samples", json=iso)
    assert r.status_code == 201, r.text
    assert r.json()["contamination_class"].count("/") == 2


def test_contradicting_dates_and_cycles_is_409_naming_both(client):
    create_valve(client, "BV-1")
    r = client.post("/valves/BV-1/oil-samples", json=sample("EARLY", 1000, 6, day=10))
    assert r.status_code == 201
    # A later date with fewer cycles contradicts EARLY.
    late_fewer = sample("LATE", 500, 6, day=20)
    body = assert_envelope(
        client.post("/valves/BV-1/oil-samples", json=late_fewer), 409, "SampleConflict"
    )
    assert "EARLY" in body["detail"]
    assert "LATE" in body["detail"]
    # In a batch: both items are named with their index.
    batch = [
        sample("A", 2000, 6, day=30, valve_id="BV-1"),
        sample("B", 2500, 6, day=25, valve_id="BV-1"),
    ]
    body = assert_envelope(
        client.post("/oil-samples/batch", json={"samples": batch}), 409
    )
    assert {tuple(f["loc"]) for f in body["fields"]} == {
        (0, "flight_cycles"),
        (1, "flight_cycles"),
    }
    # A late result for earlier cycles with an earlier date is fine.
    r = client.post("/valves/BV-1/oil-samples", json=sample("BACKFILL", 400, 6, day=5))
    assert r.status_code == 201, r.text
    assert _count(client, "BV-1") == 2


def test_same_cycles_other_level_is_409(client):
    create_valve(client, "BV-1")
    client.post("/valves/BV-1/oil-samples", json=sample("A", 1000, 6))
    body = assert_envelope(
        client.post("/valves/BV-1/oil-samples", json=sample("B", 1000, 8)), 409
    )
    assert "'A'" in body["detail"]
    assert "'B'" in body["detail"]
    r = client.post("/valves/BV-1/oil-samples", json=sample("C", 1000, 6))
    assert r.status_code == 201


def test_sample_before_install_is_422(client):
    create_valve(client, "BV-1", flight_cycles_at_install=1000)
    body = assert_envelope(
        client.post("/valves/BV-1/oil-samples", json=sample("A", 999, 6)), 422
    )
    assert body["fields"][0]["loc"] == ["flight_cycles"]


def test_sample_id_reused_for_other_valve_is_409(client):
    create_valve(client, "BV-1")
    create_valve(client, "BV-2")
    client.post("/valves/BV-1/oil-samples", json=sample("A", 1000, 6))
    assert_envelope(
        client.post("/valves/BV-2/oil-samples", json=sample("A", 1000, 6)), 409
    )


def test_batch_repeats_identical_sample(client):
    create_valve(client, "BV-1")
    s = sample("A", 1000, 6, valve_id="BV-1")
    r = client.post("/oil-samples/batch", json={"samples": [s, s]})
    assert r.json() == {"created": 1, "unchanged": 1}
    other = {**s, "contamination_class": "7"}
    assert_envelope(
        client.post("/oil-samples/batch", json={"samples": [s, other]}), 409
    )


CSV_HEADER = (
    "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
    "contamination_class,particle_counts_per_100ml.5-15,particle_counts_per_100ml.>100\n"
)


def test_csv_batch(client):
    create_valve(client, "BV-1")
    text = (
        CSV_HEADER
        + "BV-1,C-1,2026-01-05T10:00:00Z,1200,GJB420B,6,,\n"
        + "BV-1,C-2,2026-02-05T10:00:00+01:00,2400,NAS1638,,16000,16\n"
        + 'BV-1,"=HYPERLINK(""x"")",2026-03-05T10:00:00Z,3600,GJB420B,7,,\n'
    )
    r = client.post(
        "/oil-samples/batch", content=text, headers={"content-type": "text/csv"}
    )
    assert r.status_code == 201, r.text
    lab = {
        "metadata_columns": [],
        "lab_timezone": "UTC",
        "date_order": "iso",
        "delimiter": ",",
    }
    assert r.json() == {"created": 3, "unchanged": 0, **lab}
    r = client.post(
        "/oil-samples/batch", content=text, headers={"content-type": "text/csv"}
    )
    assert r.json() == {"created": 0, "unchanged": 3, **lab}
    data = client.get("/valves/BV-1/oil-samples").json()["data"]
    assert data[1]["contamination_class"] == "6"
    assert data[2]["sample_id"] == '=HYPERLINK("x")'


def test_csv_errors_name_the_row(client):
    create_valve(client, "BV-1")
    text = (
        CSV_HEADER
        + "BV-1,C-1,2026-01-05T10:00:00Z,1200,GJB420B,6,,\n"
        + "BV-1,C-2,2026-02-05T10:00:00Z,12.5,GJB420B,6,,\n"
    )
    body = assert_envelope(
        client.post(
            "/oil-samples/batch", content=text, headers={"content-type": "text/csv"}
        ),
        422,
    )
    assert body["fields"][0]["loc"][:2] == [1, "flight_cycles"]
    bad_header = "valve_id,sample_id,colour\nBV-1,C-1,red\n"
    assert_envelope(
        client.post(
            "/oil-samples/batch",
            content=bad_header,
            headers={"content-type": "text/csv"},
        ),
        422,
    )
    assert_envelope(
        client.post(
            "/oil-samples/batch", content="x", headers={"content-type": "text/plain"}
        ),
        415,
    )
    assert _count(client, "BV-1") == 0
