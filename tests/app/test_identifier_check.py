"""`valve-life db check` lists stored ids that break the identifier rules (they
stay readable), with what to do."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
from sqlalchemy import create_engine, insert
from typer.testing import CliRunner

from app.cli import cli
from app.core.config import get_settings
from app.models import Aircraft, Valve


def _valves(url: str, ids: list[str]) -> None:
    now = datetime.now(UTC)
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(
            insert(Valve.__table__),
            [
                {
                    "valve_id": vid,
                    "valve_type": "nfpsv-paper",
                    "flight_cycles_at_install": 0,
                    "initial_clearance_um": 50.0,
                    "flight_cycles": 0,
                    "revision": 1,
                    "created_at": now,
                    "updated_at": now,
                }
                for vid in ids
            ],
        )
        conn.execute(
            insert(Aircraft.__table__),
            [
                {
                    "registration": reg,
                    "aircraft_type": "A320",
                    "systems": ["brake"],
                    "flight_cycles": 0,
                    "created_at": now,
                    "updated_at": now,
                }
                for reg in ("B-1", "a/b")
            ],
        )
    engine.dispose()


def _db_check(db_url, monkeypatch):
    monkeypatch.setenv("VALVE_LIFE_DATABASE_URL", db_url)
    get_settings.cache_clear()
    try:
        return CliRunner().invoke(cli, ["db", "check"])
    finally:
        get_settings.cache_clear()


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_db_check_lists_old_ids_that_break_the_rules(db_url, make_client, monkeypatch):
    _valves(db_url, ["BV-0042", "ＢＶ－００４２", "BV-7 ", "BV\u200b8", "OK-1"])
    r = _db_check(db_url, monkeypatch)
    assert r.exit_code == 1, r.output
    lines = r.output.splitlines()
    assert lines[-1].startswith("5 finding(s)")
    text = "\n".join(lines)
    assert "valve 'BV-7 ': the id must not begin or end with white space" in text
    assert "valve 'BV\\u200b8': the id must not contain U+200B" in text
    assert "not in its one spelling (NFKC: 'BV-0042')" in text
    assert "2 ids that are one id in NFKC ('BV-0042')" in text
    assert "aircraft 'a/b': the id must not contain '/'" in text
    assert "OK-1" not in text
    # they stay readable
    client = make_client()
    assert client.get("/valves/BV-7%20").status_code == 200
    assert len(client.get("/valves").json()["data"]) == 5


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_db_check_of_a_clean_database_exits_0(db_url, monkeypatch):
    r = _db_check(db_url, monkeypatch)
    assert r.exit_code == 0, r.output
    assert r.output.startswith("0 finding(s)")
