"""GET /fleet/due: the due list with dates, probabilities, work packages and CSV,
through the real HTTP stack on SQLite and PostgreSQL."""

from __future__ import annotations

import csv
import io
from datetime import date, timedelta

import pytest

from tests.app.factories import assert_envelope, create_valve, sample

# three aircraft; each sample's date is day (cycles / 100): 100 cycles a day
LAYOUT = [
    ("V-A1", "B-6030", "left main gear", "nfpsv-paper", (6, 9, 9)),
    ("V-A2", "B-6030", "right main gear", "nfpsv-paper", (6, 7, 7)),
    ("V-B1", "B-6021", "left main gear", "nfpsv-paper", (6, 8, 8)),
    ("V-C1", "@SUM(1+1)", "=cmd|' /C calc'!A0", "nfpsv-steel", (6, 6, 6)),
]
COUNTS = (0, 1000, 3000)
DAY0 = date(2024, 1, 1)  # the latest sample (60,000 cycles) is in the past


def _day(cycles: int) -> date:
    return DAY0 + timedelta(days=cycles // 100)


def _fleet(client):
    for vid, reg, pos, vtype, levels in LAYOUT:
        create_valve(
            client, vid, aircraft_registration=reg, position=pos, valve_type=vtype
        )
        samples = [
            {
                "valve_id": vid,
                "sample_id": f"{vid}-{c}",
                "sampled_at": f"{_day(c).isoformat()}T00:00:00Z",
                "flight_cycles": c,
                "contamination_standard": "GJB420B",
                "contamination_class": str(lv),
            }
            for c, lv in zip(COUNTS, levels, strict=True)
        ]
        r = client.post("/oil-samples/batch", json={"samples": samples})
        assert r.status_code == 201, r.text
    create_valve(client, "V-NONE", aircraft_registration="B-6030")


TODAY = DAY0 + timedelta(days=30)  # the latest sample's date: nothing overdue by date


def _due(client, **params):
    from app.schemas.due import DuePublic

    params.setdefault("today", TODAY.isoformat())
    r = client.get("/fleet/due", params=params)
    assert r.status_code == 200, r.text
    body = r.json()
    assert DuePublic.model_validate(body).model_dump(mode="json") == body
    return body


def test_rows_agree_with_the_valves_answers_and_dates_follow_utilisation(client):
    _fleet(client)
    body = _due(client)
    assert body["basis"] == "p05"
    assert body["valves_without_samples"] == 1
    assert {r["valve_id"] for r in body["data"]} == {v[0] for v in LAYOUT}
    lefts = [r["planning_remaining_flight_cycles"] for r in body["data"]]
    assert lefts == sorted(lefts)
    for row in body["data"]:  # the valve's own (survival-conditioned) answer
        one = client.get(f"/valves/{row['valve_id']}/remaining-life").json()
        assert row["remaining_flight_cycles"] == one["remaining_flight_cycles"]
        assert row["as_of_flight_cycles"] == one["as_of_flight_cycles"] == 3000
        for name in ("p05", "p50", "p95"):  # the valve's own answer, exactly
            field = f"remaining_flight_cycles_{name}"
            assert row[field] == one[field]
        assert row["clearance_um"] == one["clearance_um"]
        assert row["threshold_clearance_um"] == one["threshold_clearance_um"]
        assert (
            row["planning_remaining_flight_cycles"]
            == row["remaining_flight_cycles_p05"]
        )
        u = row["utilisation"]
        assert u["cycles_per_day"] == pytest.approx(100.0)
        assert u["source"] == "oil samples"
        assert u["window_end"].startswith(_day(3000).isoformat())
        assert u["window_start"].startswith(DAY0.isoformat())
        assert u["anchor_flight_cycles"] == 3000
        failure = row["predicted_failure_flight_cycles"]
        assert failure == 3000 + row["planning_remaining_flight_cycles"]
        expected = _day(3000) + timedelta(days=(failure - 3000) / 100.0)
        assert date.fromisoformat(row["due_date"]) == expected


def test_within_and_before_select_due_valves_either_way(client):
    _fleet(client)
    everything = {r["valve_id"]: r for r in _due(client, basis="deterministic")["data"]}
    det = sorted(everything.values(), key=lambda r: r["remaining_flight_cycles"])
    n = det[1]["remaining_flight_cycles"]
    within = _due(client, within_flight_cycles=n, basis="deterministic")
    assert [r["valve_id"] for r in within["data"]] == [r["valve_id"] for r in det[:2]]
    assert {r["band"] for r in within["data"]} <= {"due", "overdue"}
    # before: valves whose due date falls before it
    cut = date.fromisoformat(det[2]["due_date"])
    before = _due(client, before=cut.isoformat(), basis="deterministic")
    assert [r["valve_id"] for r in before["data"]] == [r["valve_id"] for r in det[:2]]
    for r in before["data"]:
        assert date.fromisoformat(r["due_date"]) < cut
        assert 0.0 <= r["probability_failure_before"] <= 1.0
    # both: either makes a valve due
    small = det[0]["remaining_flight_cycles"]
    both = _due(
        client,
        within_flight_cycles=small,
        before=cut.isoformat(),
        basis="deterministic",
    )
    assert [r["valve_id"] for r in both["data"]] == [r["valve_id"] for r in det[:2]]
    # expected failures: over every valve the filters match, listed or not
    assert both["expected_failures_before"] == before["expected_failures_before"]
    assert both["expected_failures_before"] >= sum(
        r["probability_failure_before"] for r in both["data"]
    )
    # probability grows with the date
    p_near = _due(
        client, before=_day(3100).isoformat(), basis="p50", include_later="true"
    )
    p_far = _due(
        client, before=_day(90_000).isoformat(), basis="p50", include_later="true"
    )
    assert {r["band"] for r in p_near["data"]} >= {"later"}
    assert len(p_near["data"]) == len(LAYOUT)
    near = {r["valve_id"]: r["probability_failure_before"] for r in p_near["data"]}
    far = {r["valve_id"]: r["probability_failure_before"] for r in p_far["data"]}
    for vid, p in near.items():
        assert far[vid] >= p
    assert far["V-A1"] == 1.0 > near["V-A1"]
    # the cautious basis makes more valves due than the median
    p05 = _due(client, within_flight_cycles=n)["count"]
    p50 = _due(client, within_flight_cycles=n, basis="p50")["count"]
    assert p05 >= p50


def test_filters_and_work_packages(client):
    _fleet(client)
    b6030 = _due(client, aircraft_registration="B-6030")
    assert {r["valve_id"] for r in b6030["data"]} == {"V-A1", "V-A2"}
    (package,) = b6030["work_packages"]
    assert package["aircraft_registration"] == "B-6030"
    assert package["count"] == 2
    assert [v["valve_id"] for v in package["valves"]] == [
        r["valve_id"] for r in b6030["data"]
    ]
    assert package["earliest_due_date"] == min(r["due_date"] for r in b6030["data"])
    left = _due(client, position="left main gear")
    assert {r["valve_id"] for r in left["data"]} == {"V-A1", "V-B1"}
    steel = _due(client, valve_type="nfpsv-steel")
    assert [r["valve_id"] for r in steel["data"]] == ["V-C1"]
    every = _due(client)
    regs = [p["aircraft_registration"] for p in every["work_packages"]]
    assert sorted(regs) == sorted({v[1] for v in LAYOUT})
    assert sum(p["count"] for p in every["work_packages"]) == every["count"]
    assert_envelope(client.get("/fleet/due", params={"basis": "p10"}), 422)
    assert_envelope(client.get("/fleet/due", params={"before": "05.02.2026"}), 422)
    assert_envelope(client.get("/fleet/due", params={"aircraft": "B-6030"}), 422)


def test_csv_by_accept_or_format_is_formula_safe_and_numbers_stay_numbers(client):
    _fleet(client)
    json_rows = {r["valve_id"]: r for r in _due(client)["data"]}
    today = {"today": TODAY.isoformat()}
    by_accept = client.get("/fleet/due", params=today, headers={"Accept": "text/csv"})
    by_format = client.get("/fleet/due", params={"format": "csv", **today})
    for r in (by_accept, by_format):
        assert r.status_code == 200, r.text
        assert r.headers["content-type"].startswith("text/csv")
    assert by_accept.text == by_format.text
    rows = list(csv.DictReader(io.StringIO(by_format.text)))
    assert {r["valve_id"] for r in rows} == set(json_rows)
    for r in rows:
        j = json_rows[r["valve_id"]]
        assert int(r["remaining_flight_cycles_p05"]) == j["remaining_flight_cycles_p05"]
        assert (
            int(r["predicted_failure_flight_cycles_p05"])
            == (j["predicted_failure_flight_cycles"])
        )
        assert r["due_date_p05"] == j["due_date"]
    steel = next(r for r in rows if r["valve_id"] == "V-C1")
    assert steel["aircraft_registration"] == "'@SUM(1+1)"
    assert steel["position"] == "'=cmd|' /C calc'!A0"
    raw = by_format.text.splitlines()
    line = next(x for x in raw if x.startswith("V-C1,"))
    assert f",{json_rows['V-C1']['as_of_flight_cycles']}," in line  # unquoted
    assert_envelope(client.get("/fleet/due", params={"format": "xlsx"}), 422)


def test_memoised_due_list_follows_every_change_and_failed_valves_count_back(client):
    _fleet(client)
    first = {r["valve_id"]: r for r in _due(client)["data"]}
    # a much dirtier sample on V-B1 at 60,000 cycles: it fails
    r = client.post(
        "/oil-samples/batch",
        json={
            "samples": [
                {
                    "valve_id": "V-B1",
                    "sample_id": "V-B1-late",
                    "sampled_at": f"{_day(60_000).isoformat()}T00:00:00Z",
                    "flight_cycles": 60_000,
                    "contamination_standard": "GJB420B",
                    "contamination_class": "10",
                }
            ]
        },
    )
    assert r.status_code == 201, r.text
    second = {r["valve_id"]: r for r in _due(client)["data"]}
    assert first["V-B1"]["failed"] is False
    row = second["V-B1"]
    # in service without a failure report: the row is the valve's own
    # survival-conditioned answer, not failed, and planned for at once
    one = client.get("/valves/V-B1/remaining-life").json()
    assert row["failed"] is one["failed"] is False
    assert row["remaining_flight_cycles_p05"] == one["remaining_flight_cycles_p05"]
    assert (
        row["remaining_flight_cycles_p05"]
        < first["V-B1"]["remaining_flight_cycles_p05"]
    )
    assert row["band"] in {"overdue", "due"}
    plain = client.get(
        "/valves/V-B1/remaining-life", params={"condition_on_survival": "false"}
    ).json()
    assert plain["failed"] is True
    # failed: the count where the threshold was crossed, not today's count
    assert plain["predicted_failure_flight_cycles"] < plain["as_of_flight_cycles"]
    assert second["V-A1"] == first["V-A1"]


def test_sort_and_order(client):
    from typing import get_args

    from app.planning.due import SORT_KEYS
    from app.schemas.due import DueSort

    assert set(get_args(DueSort)) == set(SORT_KEYS)
    _fleet(client)
    by_due = _due(client, sort="due_date")["data"]
    dates = [r["due_date"] for r in by_due]
    assert dates == sorted(dates)
    desc = _due(client, sort="valve_id", order="desc")["data"]
    assert [r["valve_id"] for r in desc] == sorted(
        (r["valve_id"] for r in desc), reverse=True
    )
    bands = [
        r["band"] for r in _due(client, sort="band", within_flight_cycles=10**6)["data"]
    ]
    assert bands == sorted(bands, key=["overdue", "due", "later"].index)
    assert_envelope(client.get("/fleet/due", params={"sort": "colour"}), 422)


def test_due_dates_follow_the_aircraft_counter_readings(client):
    """An aircraft with dated counter readings: the utilisation comes from them
    (2000 cycles in 60 days), in aircraft counts, and the due date of a valve on
    it follows through the valve's offset to the aircraft's counter."""
    r = client.post(
        "/aircraft",
        json={"registration": "U-1", "aircraft_type": "A320", "flight_cycles": 1000},
    )
    assert r.status_code == 201, r.text
    create_valve(client, "U-V1", aircraft_registration="U-1")
    for sid, c, lv in (("U-S0", 0, 6), ("U-S1", 500, 8)):
        r = client.post("/valves/U-V1/oil-samples", json=sample(sid, c, lv))
        assert r.status_code == 201, r.text
    readings = [
        {
            "registration": "U-1",
            "flight_cycles": 2000,
            "read_at": "2025-01-01T00:00:00Z",
        },
        {
            "registration": "U-1",
            "flight_cycles": 4000,
            "read_at": "2025-03-02T00:00:00Z",
        },
    ]
    r = client.post("/aircraft-counters", json={"readings": readings})
    assert r.status_code in (200, 201), r.text
    valve = client.get("/valves/U-V1").json()
    offset = valve["flight_cycles"] - 4000  # the valve's count minus the aircraft's
    row = next(
        x for x in _due(client, include_later="true")["data"] if x["valve_id"] == "U-V1"
    )
    u = row["utilisation"]
    assert u["source"] == "flight-cycle counter"
    assert u["cycles_per_day"] == pytest.approx(2000 / 60, abs=1e-4)  # 4 decimals
    assert u["anchor_flight_cycles"] == 4000
    assert row["as_of_flight_cycles"] == 4000 + offset
    days = (row["predicted_failure_flight_cycles"] - offset - 4000) / (2000 / 60)
    expected = date(2025, 3, 2) + timedelta(days=days)
    assert date.fromisoformat(row["due_date"]) == expected


def test_overdue_by_date_against_today_and_within_days(client):
    _fleet(client)
    rows = {r["valve_id"]: r for r in _due(client, include_later="true")["data"]}
    later = [r for r in rows.values() if r["band"] == "later"]
    assert later
    # a what-if today after a valve's due date makes it overdue, not due
    first = min(later, key=lambda r: r["due_date"])
    after = date.fromisoformat(first["due_date"]) + timedelta(days=1)
    then = _due(client, today=after.isoformat(), include_later="true")
    assert then["today"] == after.isoformat()
    moved = {r["valve_id"]: r for r in then["data"]}
    assert moved[first["valve_id"]]["band"] == "overdue"
    assert moved[first["valve_id"]]["days_to_due"] == -1
    for r in then["data"]:
        if r["due_date"] is not None and date.fromisoformat(r["due_date"]) < after:
            assert r["band"] == "overdue", r
    # within_days is before = today + that many days
    days = (date.fromisoformat(first["due_date"]) - TODAY).days + 1
    within = _due(client, within_days=days)
    assert within["before"] == (TODAY + timedelta(days=days)).isoformat()
    assert within["within_days"] == days
    same = _due(client, before=within["before"])
    assert [r["valve_id"] for r in within["data"]] == [
        r["valve_id"] for r in same["data"]
    ]
    assert first["valve_id"] in {r["valve_id"] for r in within["data"]}
    assert_envelope(
        client.get("/fleet/due", params={"within_days": 3, "before": "2025-01-01"}),
        422,
    )


def test_filters_repeat_ignore_case_and_name_the_unknown(client):
    _fleet(client)
    both = _due(client, aircraft_registration=["b-6030", "B-6021"])
    assert {r["valve_id"] for r in both["data"]} == {"V-A1", "V-A2", "V-B1"}
    lower = _due(client, aircraft_registration="b-6021")
    assert [r["valve_id"] for r in lower["data"]] == ["V-B1"]
    types = _due(client, valve_type=["nfpsv-steel", "nfpsv-paper"])
    assert types["count"] == len(LAYOUT)
    body = assert_envelope(
        client.get("/fleet/due", params={"aircraft_registration": "B-0000"}), 404
    )
    assert "B-0000" in body["detail"]
    body = assert_envelope(
        client.get("/fleet/due", params={"valve_type": "nfpsv-brass"}), 404
    )
    assert "nfpsv-brass" in body["detail"]


def test_bases_named_and_csv_rounded_with_part_and_serial(client):
    _fleet(client)
    r = client.patch(
        "/valves/V-A1", json={"part_number": "PN-1", "serial_number": "S-9"}
    )
    assert r.status_code == 200, r.text
    body = _due(client, basis="p50", before=(TODAY + timedelta(days=40)).isoformat())
    assert body["bases"]["planning_remaining_flight_cycles"] == "p50"
    assert body["bases"]["due_date"] == "p50"
    assert body["bases"]["remaining_flight_cycles"] == "deterministic"
    assert body["bases"]["remaining_flight_cycles_p05"] == "p05"
    row = next(r for r in body["data"] if r["valve_id"] == "V-A1")
    assert row["planning_basis"] == "p50"
    assert (
        row["remaining_flight_cycles_deterministic"] == row["remaining_flight_cycles"]
    )
    text = client.get(
        "/fleet/due",
        params={
            "format": "csv",
            "basis": "p50",
            "today": TODAY.isoformat(),
            "before": (TODAY + timedelta(days=40)).isoformat(),
        },
    ).text
    header = text.splitlines()[0].split(",")
    for name in (
        "part_number",
        "serial_number",
        "due_date_p50",
        "planning_remaining_flight_cycles_p50",
        "predicted_failure_flight_cycles_p50",
        "remaining_flight_cycles_deterministic",
    ):
        assert name in header
    out = {r["valve_id"]: r for r in csv.DictReader(io.StringIO(text))}
    a1 = out["V-A1"]
    assert (a1["part_number"], a1["serial_number"]) == ("PN-1", "S-9")
    for r in body["data"]:
        c = out[r["valve_id"]]
        assert float(c["clearance_um"]) == round(r["clearance_um"], 3)
        assert len(c["clearance_um"].split(".")[-1]) <= 3
        assert float(c["threshold_clearance_um"]) == round(
            r["threshold_clearance_um"], 3
        )
        p = c["probability_failure_before"]
        if p:
            assert float(p) == r["probability_failure_before"]
            assert len(p.replace("0.", "").lstrip("0")) <= 4


def test_off_wing_valves_band_of_their_own(client):
    _fleet(client)
    r = client.post(
        "/valves/V-A2/removals",
        json={
            "aircraft_flight_cycles": 3000,
            "removed_at": f"{_day(3000).isoformat()}T12:00:00Z",
            "reason": "shop",
        },
    )
    assert r.status_code in (200, 201), r.text
    default = _due(client)
    assert "V-A2" not in {r["valve_id"] for r in default["data"]}
    assert default["valves_off_wing"] == 1
    shown = _due(client, include_off_wing="true")
    row = next(r for r in shown["data"] if r["valve_id"] == "V-A2")
    assert row["band"] == "off-wing"
    assert row["off_wing"] is True
    assert shown["data"][-1]["valve_id"] == "V-A2"  # after every on-wing valve


def test_threshold_limits_carry_their_units(client):
    t = client.get("/valve-types/nfpsv-paper/threshold").json()
    c = t["criteria"]
    assert c["regulation_time"]["limit_s"] == c["regulation_time"]["limit"] > 0
    assert c["regulation_time"]["limit_fraction"] is None
    for name in ("overshoot", "steady_state_error"):
        assert c[name]["limit_fraction"] == c[name]["limit"]
        assert 0 < c[name]["limit_fraction"] < 1
        assert c[name]["limit_s"] is None
    assert t["threshold_clearance_um"] == pytest.approx(61.0, abs=0.05)
