"""``valve-life db check``: rows written before the installation and counter
rules stay readable and are listed with what to do, on SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import insert, update
from typer.testing import CliRunner

from app.cli import cli
from app.core.config import get_settings
from app.core.db import Database, make_engine
from app.models import CounterReading, Installation, Valve
from app.records import record_checks
from tests.app.factories import create_valve


def _break_rules(client: Any, db_url: str) -> None:
    """Valid records through the API, then rows that break each rule as an
    older release could have written them."""
    create_valve(client, "BV-K1", aircraft_registration="B-K1")
    create_valve(client, "BV-K2", aircraft_registration="B-K1", position="nose")
    create_valve(client, "BV-K3", aircraft_registration=None)
    create_valve(client, "BV-K4", aircraft_registration="B-K1", position="tail")
    r = client.patch(
        "/aircraft/B-K1", json={"flight_cycles": 900, "read_at": "2026-06-01T00:00:00Z"}
    )
    assert r.status_code == 200, r.text
    inst = Installation.__table__
    db = Database(make_engine(db_url))
    try:
        with db.write() as session, session.begin():
            # a valve "on" an aircraft without an installation
            session.execute(
                update(Valve.__table__)
                .where(Valve.__table__.c.valve_id == "BV-K3")
                .values(aircraft_registration="B-K9")
            )
            # two valves at one position
            session.execute(
                update(inst)
                .where(inst.c.valve_id == "BV-K2")
                .values(position="left main gear")
            )
            # a removal before its installation
            session.execute(
                update(Valve.__table__)
                .where(Valve.__table__.c.valve_id == "BV-K4")
                .values(aircraft_registration=None)
            )
            session.execute(
                update(inst)
                .where(inst.c.valve_id == "BV-K4")
                .values(
                    installed_at=datetime(2026, 5, 1, tzinfo=UTC),
                    removed_at=datetime(2026, 4, 1, tzinfo=UTC),
                    flight_cycles_at_removal=0,
                )
            )
            # a reading that goes back in read_at order
            session.execute(
                insert(CounterReading.__table__).values(
                    registration="B-K1",
                    flight_cycles=500,
                    read_at=datetime(2026, 7, 1, tzinfo=UTC),
                    read_at_estimated=False,
                    created_at=datetime(2026, 7, 1, tzinfo=UTC),
                )
            )
    finally:
        db.dispose()


def _db_check(db_url: str, monkeypatch: Any) -> Any:
    """``valve-life db check`` on the test's database."""
    monkeypatch.setenv("VALVE_LIFE_DATABASE_URL", db_url)
    get_settings.cache_clear()
    try:
        return CliRunner().invoke(cli, ["db", "check"])
    finally:
        get_settings.cache_clear()


def test_db_check_lists_what_breaks_the_rules(client, db_url, monkeypatch):
    _break_rules(client, db_url)
    # the records stay readable
    assert client.get("/valves/BV-K3").status_code == 200
    assert client.get("/valves/BV-K3/history").status_code == 200
    assert client.get("/aircraft/B-K1/counter-readings").status_code == 200
    db = Database(make_engine(db_url))
    try:
        with db.read() as session:
            found = record_checks.findings(session)
    finally:
        db.dispose()
    rules = sorted(f.rule for f in found)
    assert rules == sorted(
        [
            "valve on an aircraft without an installation",
            "one valve per position",
            "removal before its installation",
            "counter never decreasing in read_at order",
        ]
    ), [f.line() for f in found]
    shared = next(f for f in found if f.rule == "one valve per position")
    assert "BV-K1" in shared.detail
    assert "BV-K2" in shared.detail
    assert "/removals" in shared.action
    back = next(f for f in found if f.rule.startswith("counter"))
    assert "500 flight cycles" in back.detail
    assert "900" in back.detail
    assert "/void" in back.action
    r = _db_check(db_url, monkeypatch)
    assert r.exit_code == 1, r.output
    assert "4 record(s) break the records' rules" in r.output
    assert "valve BV-K3" in r.output


def test_db_check_of_clean_records_is_quiet(client, db_url, monkeypatch):
    create_valve(client, "BV-C1", aircraft_registration="B-C1")
    r = _db_check(db_url, monkeypatch)
    assert r.exit_code == 0, r.output
    assert "0 record(s)" in r.output
