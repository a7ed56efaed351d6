"""`valve-life db upgrade` and the start-up checks of `valve-life serve`."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from app.cli import cli
from app.cli.service_commands import is_loopback
from app.core.config import get_settings


@pytest.fixture
def env(monkeypatch, tmp_path):
    monkeypatch.setenv("VALVE_LIFE_DATABASE_URL", f"sqlite:///{tmp_path / 'cli.db'}")
    monkeypatch.delenv("VALVE_LIFE_API_KEYS", raising=False)
    # serve sets these for its server process; keep them out of this one's env.
    monkeypatch.setenv("VALVE_LIFE_WARM_UP", "false")
    monkeypatch.setenv("VALVE_LIFE_THREADS", "8")
    get_settings.cache_clear()
    yield monkeypatch
    get_settings.cache_clear()


def test_db_upgrade_and_current(env):
    runner = CliRunner()
    r = runner.invoke(cli, ["db", "upgrade"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["db", "current"])
    assert r.exit_code == 0, r.output
    current, head = r.output.split("current:")[1].split("head:")
    assert current.strip() == head.strip() != "None"


def test_serve_refuses_open_public_bind(env):
    r = CliRunner().invoke(cli, ["serve", "--host", "0.0.0.0"])
    assert r.exit_code == 2
    assert "refusing to bind 0.0.0.0" in r.output
    assert "VALVE_LIFE_API_KEYS" in r.output


def test_serve_says_it_runs_open(env, monkeypatch):
    import os

    import uvicorn

    from app.core import worker_supervisor

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: calls.append(k))
    # several workers: under the supervisor that marks gone workers' metrics dead
    monkeypatch.setattr(
        worker_supervisor, "run", lambda d, **k: calls.append({**k, "metrics": d})
    )
    r = CliRunner().invoke(
        cli, ["serve", "--port", "8999", "--workers", "2", "--create"]
    )
    assert r.exit_code == 0, r.output
    assert "runs OPEN" in r.output
    assert calls[0]["workers"] == 2
    assert calls[0]["metrics"] == os.environ["PROMETHEUS_MULTIPROC_DIR"]
    assert os.listdir(calls[0]["metrics"]) == []
    assert calls[0]["host"] == "127.0.0.1"
    assert calls[0]["factory"] is True
    # workers get a minute to start: uvicorn's 5 s restarts them forever on a busy host
    assert calls[0]["timeout_worker_healthcheck"] == 60
    env.setenv("VALVE_LIFE_API_KEYS", "k1")
    get_settings.cache_clear()
    r = CliRunner().invoke(cli, ["serve", "--host", "0.0.0.0", "--no-migrate"])
    assert r.exit_code == 0, r.output
    assert "bearer key" in r.output


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("localhost", True),
        ("::1", True),
        ("0.0.0.0", False),
        ("10.0.0.5", False),
        ("example.org", False),
    ],
)
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


def _errors(r) -> list[str]:
    return [line for line in r.stderr.splitlines() if line.strip()]


def test_serve_refuses_a_newer_schema_in_one_line(env, tmp_path, monkeypatch):
    import sqlite3

    import uvicorn

    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: None)
    env.setenv("VALVE_LIFE_API_KEYS", "k1")
    get_settings.cache_clear()
    runner = CliRunner()
    assert runner.invoke(cli, ["db", "upgrade"]).exit_code == 0
    with sqlite3.connect(tmp_path / "cli.db") as conn:
        conn.execute("UPDATE alembic_version SET version_num = '0099_from_the_future'")
    for args in ([], ["--no-migrate"]):
        r = runner.invoke(cli, ["serve", *args])
        assert r.exit_code == 1, r.output
        assert len(_errors(r)) == 1, r.stderr
        assert "0099_from_the_future" in r.stderr
        assert "newer version" in r.stderr
    r = runner.invoke(cli, ["db", "upgrade"])
    assert r.exit_code == 1
    assert len(_errors(r)) == 1, r.stderr


def test_plain_serve_never_creates_a_database(env, tmp_path, monkeypatch):
    import uvicorn

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: calls.append(k))
    env.setenv("VALVE_LIFE_API_KEYS", "k1")
    # serve writes its options into os.environ; these make the test restore them.
    env.setenv("VALVE_LIFE_MAX_HEADER_BYTES", "16384")
    get_settings.cache_clear()
    missing = tmp_path / "cli.db"
    r = CliRunner().invoke(cli, ["serve"])
    assert r.exit_code == 1
    assert _errors(r) == [
        f"valve-life: no database file at {missing} (deleted, moved, or never "
        "created). Restore it, or create an empty one with `valve-life db upgrade` "
        "or `valve-life serve --create`."
    ]
    assert not missing.exists()
    assert not calls
    missing.touch()  # an empty file: no schema
    for args in ([], ["--no-migrate"]):
        r = CliRunner().invoke(cli, ["serve", *args])
        assert r.exit_code == 1
        assert len(_errors(r)) == 1
        assert "has no valve-life schema" in r.stderr
    r = CliRunner().invoke(cli, ["serve", "--create"])
    assert r.exit_code == 0, r.output
    assert calls[0]["http"] == "app.core.protocol:BoundedH11Protocol"
    assert calls[0]["h11_max_incomplete_event_size"] == 16 * 1024
    r = CliRunner().invoke(cli, ["serve", "--no-migrate", "--max-header-bytes", "4096"])
    assert r.exit_code == 0, r.output
    assert calls[1]["h11_max_incomplete_event_size"] == 4096
