"""`valve-life db backup` takes an online copy of the SQLite database, and
`valve-life db restore` brings it back: every valve of a 1,000-valve database
answers the same after the round trip."""

from __future__ import annotations

import sqlite3
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, insert
from typer.testing import CliRunner

from app.cli import cli
from app.core.config import Settings, get_settings
from app.main import create_app
from app.models import OilSample, Valve

N_VALVES = 1000


def _seed(url: str) -> None:
    now = datetime.now(UTC)
    base = datetime(2024, 1, 1, tzinfo=UTC)
    engine = create_engine(url)
    try:
        with engine.begin() as conn:
            conn.execute(
                insert(Valve.__table__),
                [
                    {
                        "valve_id": f"V-{i:04d}",
                        "valve_type": "nfpsv-paper",
                        "flight_cycles_at_install": 0,
                        "initial_clearance_um": 50.0 + (i % 5) * 0.5,
                        "flight_cycles": 3000 + i,
                        "revision": 1,
                        "created_at": now,
                        "updated_at": now,
                    }
                    for i in range(N_VALVES)
                ],
            )
            conn.execute(
                insert(OilSample.__table__),
                [
                    {
                        "sample_id": f"V-{i:04d}-S{j}",
                        "valve_id": f"V-{i:04d}",
                        "sampled_at": base + timedelta(days=30 * j, minutes=i),
                        "flight_cycles": 1000 * j,
                        "contamination_standard": "GJB420B",
                        "contamination_class": str(5 + (i + j) % 4),
                        "particle_counts_per_100ml": None,
                        "level": float(5 + (i + j) % 4),
                        "created_at": now,
                    }
                    for i in range(N_VALVES)
                    for j in range(3)
                ],
            )
    finally:
        engine.dispose()


def _answers(url: str) -> dict[str, object]:
    with TestClient(create_app(Settings(database_url=url))) as client:
        out: dict[str, object] = {}
        for i in range(N_VALVES):
            vid = f"V-{i:04d}"
            r = client.get(f"/valves/{vid}/clearance")
            assert r.status_code == 200, r.text
            out[vid] = r.json()
        fleet = client.get("/fleet/remaining-life", params={"limit": N_VALVES})
        assert fleet.status_code == 200, fleet.text
        out["fleet"] = fleet.json()
        return out


@pytest.fixture
def env(monkeypatch, tmp_path):
    def use(url: str) -> None:
        monkeypatch.setenv("VALVE_LIFE_DATABASE_URL", url)
        get_settings.cache_clear()

    yield use
    get_settings.cache_clear()


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_backup_then_restore_gives_the_same_answers_for_every_valve(
    db_url, env, tmp_path
):
    _seed(db_url)
    before = _answers(db_url)
    path = Path(db_url.removeprefix("sqlite:///"))
    env(db_url)
    copy = tmp_path / "backup.db"
    r = CliRunner().invoke(cli, ["db", "backup", str(copy)])
    assert r.exit_code == 0, r.output
    assert "integrity ok" in r.output
    assert not Path(str(copy) + "-wal").exists()  # one self-contained file
    # a second backup never overwrites the first by accident
    r = CliRunner().invoke(cli, ["db", "backup", str(copy)])
    assert r.exit_code == 1
    assert "exists" in r.stderr
    # the database is lost: restore the copy (at a new path here: this test
    # process still holds the old file's descriptors, as a stopped service would
    # not)
    for p in (path, Path(str(path) + "-wal"), Path(str(path) + "-shm")):
        if p.exists():
            p.unlink()
    restored = tmp_path / "restored.db"
    env(f"sqlite:///{restored}")
    r = CliRunner().invoke(cli, ["db", "restore", str(copy)])
    assert r.exit_code == 0, r.output
    after = _answers(f"sqlite:///{restored}")
    assert after == before
    assert len(before) == N_VALVES + 1
    # restoring over a database that is there asks for --yes
    other = tmp_path / "other.db"
    with sqlite3.connect(other) as db:
        db.execute("CREATE TABLE stale (x)")
    db.close()
    env(f"sqlite:///{other}")
    r = CliRunner().invoke(cli, ["db", "restore", str(copy)])
    assert r.exit_code == 1
    assert "--yes" in r.stderr
    r = CliRunner().invoke(cli, ["db", "restore", str(copy), "--yes"])
    assert r.exit_code == 0, r.stderr
    with sqlite3.connect(other) as db:
        tables = {t for (t,) in db.execute("SELECT name FROM sqlite_master")}
        (valves,) = db.execute("SELECT count(*) FROM valves").fetchone()
    db.close()
    assert "stale" not in tables
    assert valves == N_VALVES


def test_backup_of_postgresql_prints_pg_dump_guidance(env):
    env("postgresql+psycopg://u@127.0.0.1:1/db")
    r = CliRunner().invoke(cli, ["db", "backup", "x.dump"])
    assert r.exit_code == 2
    assert "pg_dump --format=custom" in r.output
    assert "pg_restore" in r.output
