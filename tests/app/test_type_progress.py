"""A computing type's progress on its row and in ``GET /valve-types/{type_id}``:
the writer's throttle (one write a second per stage, a new stage at once), only
while the type computes, and a computation taken over after its replica died
starting again from ``starting``; through the app and its database."""

from __future__ import annotations

from datetime import timedelta

from app.models import ValveType as Row
from app.models.base import utcnow
from app.records.type_progress import ProgressWriter

OVERRIDES = {"spool.overlap": 3.0e-5}
STARTING = {
    "stage": "starting",
    "done": None,
    "total": None,
    "fraction": None,
    "updated_at": None,
}


def _insert(client, type_id: str, lease_s: float, progress=None) -> None:
    db = client.app.state.service.db
    now = utcnow()
    with db.write() as session, session.begin():
        session.add(
            Row(
                type_id=type_id,
                base_type="nfpsv-paper",
                description="smaller spool overlap",
                is_preset=False,
                parameter_overrides_si=OVERRIDES,
                status="computing",
                lease_until=now + timedelta(seconds=lease_s),
                progress=progress,
                created_at=now,
            )
        )


def _progress(client, type_id: str):
    r = client.get(f"/valve-types/{type_id}")
    assert r.status_code == 200, r.text
    return r.json()["progress"]


def test_writer_throttles_and_writes_only_while_computing(client):
    # a computing row whose replica (this test) holds the lease: nothing else
    # computes or reports on it
    _insert(client, "held", lease_s=600)
    assert _progress(client, "held") == STARTING
    now = [100.0]
    writer = ProgressWriter(client.app.state.service.db, "held", clock=lambda: now[0])
    writer("threshold_draws", 0, 32)
    first = _progress(client, "held")
    assert (first["stage"], first["done"], first["total"]) == ("threshold_draws", 0, 32)
    assert first["fraction"] == 0.0
    now[0] = 100.6  # within the second: not stored
    writer("threshold_draws", 16, 32)
    assert _progress(client, "held") == first
    now[0] = 101.1
    writer("threshold_draws", 24, 32)
    got = _progress(client, "held")
    assert (got["done"], got["fraction"]) == (24, 0.75)
    assert got["updated_at"] >= first["updated_at"]
    now[0] = 101.2  # a new stage is stored at once
    writer("measurement_tables", None, None)
    got = _progress(client, "held")
    assert (got["stage"], got["done"], got["fraction"]) == (
        "measurement_tables",
        None,
        None,
    )
    assert writer.writes == 3
    # once the type is no longer computing, a late report changes nothing
    db = client.app.state.service.db
    with db.write() as session, session.begin():
        row = session.get(Row, "held")
        row.status, row.progress = "failed", None
        row.status_reason = "stopped by the test"
    now[0] = 200.0
    writer("threshold_draws", 32, 32)
    assert _progress(client, "held") is None
    with db.read() as session:
        assert session.get(Row, "held").progress is None


def test_taken_over_computation_starts_its_progress_again(make_client):
    client = make_client(
        type_calibration_draws=4, type_unit_draws=2, type_measurement_units=2
    )
    # left by a replica that died at draw 30 of 32: its lease ran out
    stale = {
        "stage": "threshold_draws",
        "done": 30,
        "total": 32,
        "updated_at": (utcnow() - timedelta(minutes=5)).isoformat(),
    }
    _insert(client, "orphan", lease_s=-60, progress=stale)
    # the GET takes it over (the claim clears the stale report)
    assert _progress(client, "orphan") == STARTING
    with client.app.state.service.db.read() as session:
        now = session.get(Row, "orphan").progress
    assert now is None or now["updated_at"] > stale["updated_at"]
    client.app.state.service.types.wait("orphan", timeout=120)
    body = client.get("/valve-types/orphan").json()
    assert body["status"] == "ready", body
    assert body["progress"] is None
    with client.app.state.service.db.read() as session:
        assert session.get(Row, "orphan").progress is None
