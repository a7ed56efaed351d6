"""A measurement batch's factor evidence is computed before its write
transaction: no posterior runs under the write lock,
the evidence commits with the readings (so no crash can leave one without the
other), a valve changed in between is recomputed under the lock, and the batch
stays all or nothing. Through real HTTP on SQLite and PostgreSQL.
"""

from __future__ import annotations

from typing import Any

import pytest

from app.models import FactorEvidenceRow, Measurement
from app.prognosis import fleet
from app.records import population
from tests.app.factories import sample, valve

T = "2026-08-05T10:00:00Z"
IDS = ["E-1", "E-2", "E-3"]


def _fleet(client: Any) -> None:
    for vid in IDS:
        r = client.post("/valves", json=valve(vid))
        assert r.status_code == 201, r.text
    batch = [
        sample(f"{vid}-S{i}", c, lv, valve_id=vid)
        for vid in IDS
        for i, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8)))
    ]
    r = client.post("/oil-samples/batch", json={"samples": batch})
    assert r.status_code == 201, r.text
    # one reading stored before the batch: the batch's evidence counts it too
    r = client.post(
        "/valves/E-1/measurements",
        json=_m(None, "TD-0", "clearance_um", 52.0, 3000),
    )
    assert r.status_code == 201, r.text


def _m(vid: str, mid: str, kind: str, value: float, cycles: int, **cond: Any):  # type: ignore[no-untyped-def]
    body: dict[str, Any] = {
        "measurement_id": mid,
        "valve_id": vid,
        "kind": kind,
        "value": value,
        "flight_cycles": cycles,
        "measured_at": T,
        "source": "inspection" if kind == "clearance_um" else "bench",
    }
    if cond:
        body["conditions"] = cond
    if vid is None:
        body.pop("valve_id")
    return body


def _batch() -> list[dict[str, Any]]:
    out = []
    for i, vid in enumerate(IDS):
        out += [
            _m(vid, f"{vid}-TD", "clearance_um", 54.0 + 0.5 * i, 4000),
            _m(vid, f"{vid}-DZ", "dead_zone_ma", 3.45, 4000),
            _m(vid, f"{vid}-BP", "brake_pressure_mpa", 9.6, 4000, current_ma=30.0),
        ]
    return out


def _stored_evidence(state: Any) -> dict[str, tuple[bytes, int]]:
    with state.db.read() as session:
        return {
            r.valve_id: (bytes(r.log_likelihood), r.measurements)
            for r in session.query(FactorEvidenceRow)
        }


def _recomputed(state: Any) -> dict[str, tuple[bytes, int]]:
    out = {}
    with state.db.read() as session:
        for vid in IDS:
            ev = fleet.valve_evidence(state, session, vid)[0]
            if ev is not None:
                out[vid] = (population.evidence_to_bytes(ev), ev.measurements)
    return out


def test_the_batch_evidence_is_computed_before_the_write_and_committed_with_it(
    client: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    _fleet(client)
    state = client.app.state.service

    # nothing may compute a posterior inside the batch's write transaction
    def in_lock(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("evidence computed under the write lock")

    monkeypatch.setattr(fleet, "valve_evidence", in_lock)
    r = client.post("/measurements/batch", json={"measurements": _batch()})
    assert r.status_code == 201, r.text
    assert r.json()["created"] == 9
    monkeypatch.undo()
    stored = _stored_evidence(state)
    # exactly what the committed readings give, bit for bit
    assert stored == _recomputed(state)
    assert stored["E-1"][1] == 4  # the stored teardown and the batch's three
    assert stored["E-2"][1] == 3
    ef = client.get("/valve-types/nfpsv-paper/erosion-factor").json()
    assert ef["valves"] == 3
    assert ef["measurements"] == 10


def test_a_valve_changed_after_the_precompute_is_recomputed_under_the_lock(
    client: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    _fleet(client)
    state = client.app.state.service
    real = fleet.precompute
    seen: dict[str, Any] = {}

    def then_a_late_sample(state: Any, new: Any) -> Any:
        out = real(state, new)
        seen.update(out)
        # a late lab result of E-2 (at 1000 cycles, level 9) lands between the
        # precompute and the write: E-2's exposure, so its evidence, changes
        r = client.post("/valves/E-2/oil-samples", json=sample("E-2-LATE", 1000, 9))
        assert r.status_code == 201, r.text
        return out

    monkeypatch.setattr(fleet, "precompute", then_a_late_sample)
    r = client.post("/measurements/batch", json={"measurements": _batch()})
    assert r.status_code == 201, r.text
    monkeypatch.undo()
    stored = _stored_evidence(state)
    assert stored == _recomputed(state)
    late = population.evidence_to_bytes(seen["E-2"].evidence)
    assert stored["E-2"][0] != late  # recomputed under the lock
    assert stored["E-1"][0] == population.evidence_to_bytes(seen["E-1"].evidence)


def test_a_refused_batch_stores_neither_readings_nor_evidence(client: Any) -> None:
    _fleet(client)
    state = client.app.state.service
    before = _stored_evidence(state)
    bad = _batch()
    bad[-1]["flight_cycles"] = 9000  # beyond E-3's counter: a 422 in the write
    r = client.post("/measurements/batch", json={"measurements": bad})
    assert r.status_code == 422, r.text
    assert _stored_evidence(state) == before
    with state.db.read() as session:
        assert session.query(Measurement).count() == 1  # TD-0 only


def test_a_void_and_its_refit_commit_together(
    make_client: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    client = make_client(raise_server_exceptions=False)
    _fleet(client)
    state = client.app.state.service
    r = client.post("/measurements/batch", json={"measurements": _batch()})
    assert r.status_code == 201, r.text

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("storage fault during the refit")

    monkeypatch.setattr(population, "refit", broken)
    r = client.post("/measurements/E-1-TD/void", json={"reason": "wrong valve"})
    assert r.status_code == 500
    monkeypatch.undo()
    with state.db.read() as session:
        assert session.get(Measurement, "E-1-TD").voided_at is None  # rolled back
    assert _stored_evidence(state)["E-1"][1] == 4
    r = client.post("/measurements/E-1-TD/void", json={"reason": "wrong valve"})
    assert r.status_code == 201, r.text
    stored = _stored_evidence(state)
    assert stored["E-1"][1] == 3
    assert stored == _recomputed(state)
