"""The SQLite database, its -wal and its -shm are checked as one: a log deleted
or replaced under the service refuses writes at once (503) and fails /health;
``--create`` never starts an empty database over a deleted one or beside a stray
log; a schema that moved under a running service refuses its writes."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.cli import cli
from app.core import first_run
from app.core.config import get_settings
from app.core.storage import SqliteFile, open_companions
from tests.app.factories import create_valve, sample


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
@pytest.mark.parametrize("suffix", ["-wal", "-shm"])
def test_a_deleted_log_refuses_writes_and_fails_health(client, db_url, suffix):
    path = db_url.removeprefix("sqlite:///")
    create_valve(client, "W-1")
    assert client.get("/health").status_code == 200
    opened = dict(open_companions(os.path.abspath(path)))
    assert os.path.abspath(path) + suffix in opened
    os.unlink(path + suffix)
    assert "was deleted while open" in SqliteFile(path).companion_problem()
    r = client.post("/valves/W-1/oil-samples", json=sample("W-1-a", 0))
    assert r.status_code == 503, r.text
    assert suffix in r.json()["detail"]
    health = client.get("/health")
    assert health.status_code == 503
    assert suffix in health.json()["detail"]
    # nothing was acknowledged: the valve has no sample
    assert client.get("/valves/W-1/oil-samples").json()["data"] == []
    # what was acknowledged before is in the main file itself now (the log it
    # was in is gone): it survives a kill -9
    main = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
    try:
        stored = [v for (v,) in main.execute("SELECT valve_id FROM valves")]
    finally:
        main.close()
    assert stored == ["W-1"]


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_replaced_log_refuses_writes(client, db_url):
    path = db_url.removeprefix("sqlite:///")
    create_valve(client, "W-2")
    wal = path + "-wal"
    os.rename(wal, wal + ".old")
    Path(wal).write_bytes(b"")  # another inode at the name
    r = client.post("/valves/W-2/oil-samples", json=sample("W-2-a", 0))
    assert r.status_code == 503, r.text
    assert "replaced by another file" in r.json()["detail"]


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_schema_moved_under_the_service_refuses_writes(client, db_url):
    path = db_url.removeprefix("sqlite:///")
    create_valve(client, "S-1")
    (started,) = (
        sqlite3.connect(path)
        .execute("SELECT version_num FROM alembic_version")
        .fetchone()
    )
    with sqlite3.connect(path) as other:
        other.execute("UPDATE alembic_version SET version_num = 'zz_newer'")
    import time

    time.sleep(1.05)  # the revision is re-read at most once a second
    r = client.post("/valves/S-1/oil-samples", json=sample("S-1-a", 0))
    assert r.status_code == 503, r.text
    assert f"from revision {started} to zz_newer" in r.json()["detail"]
    assert client.get("/health").status_code == 503
    assert client.get("/valves/S-1").status_code == 200  # reads still answer


@pytest.fixture
def env(monkeypatch, tmp_path):
    monkeypatch.setenv("VALVE_LIFE_DATABASE_URL", f"sqlite:///{tmp_path / 'cli.db'}")
    monkeypatch.setenv("VALVE_LIFE_API_KEYS", "k1")
    monkeypatch.setenv("VALVE_LIFE_WARM_UP", "false")
    monkeypatch.setenv("VALVE_LIFE_THREADS", "8")
    monkeypatch.setenv("VALVE_LIFE_MAX_HEADER_BYTES", "16384")
    get_settings.cache_clear()
    yield monkeypatch
    get_settings.cache_clear()


def _errors(r):
    return [line for line in r.stderr.splitlines() if line.startswith("valve-life:")]


def test_create_makes_a_database_once_and_never_over_a_deleted_one(
    env, tmp_path, monkeypatch
):
    import uvicorn

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: calls.append(k))
    db = tmp_path / "cli.db"
    r = CliRunner().invoke(cli, ["serve", "--create"])
    assert r.exit_code == 0, r.output
    assert db.exists()
    marker = Path(first_run.marker_path(str(db)))
    assert marker.exists()
    db.unlink()
    r = CliRunner().invoke(cli, ["serve", "--create"])
    assert r.exit_code == 1
    (line,) = _errors(r)
    assert "was deleted or moved" in line
    assert str(marker) in line
    assert not db.exists()
    assert len(calls) == 1
    marker.unlink()  # on purpose: start empty
    r = CliRunner().invoke(cli, ["serve", "--create"])
    assert r.exit_code == 0, r.output
    assert len(calls) == 2


@pytest.mark.parametrize("suffix", ["-wal", "-shm"])
def test_create_never_starts_beside_a_stray_log(env, tmp_path, monkeypatch, suffix):
    import uvicorn

    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: None)
    db = tmp_path / "cli.db"
    stray = Path(str(db) + suffix)
    stray.write_bytes(b"x" * 4096)
    for args in (["serve", "--create"], ["db", "upgrade"]):
        r = CliRunner().invoke(cli, args)
        assert r.exit_code == 1, r.output
        (line,) = _errors(r)
        assert "write-ahead log of a deleted database" in line
        assert not db.exists()
        assert stray.read_bytes() == b"x" * 4096  # kept as it was


def test_db_upgrade_writes_the_marker_and_a_marked_old_database_is_kept(
    env, tmp_path, monkeypatch
):
    import uvicorn

    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: None)
    db = tmp_path / "cli.db"
    assert CliRunner().invoke(cli, ["db", "upgrade"]).exit_code == 0
    marker = Path(first_run.marker_path(str(db)))
    assert marker.exists()
    marker.unlink()  # a database made before markers existed
    assert CliRunner().invoke(cli, ["serve", "--create"]).exit_code == 0
    assert marker.exists()  # marked at its first start
