"""Migration 0008 (aircraft duty) up and down with data, SQLite and PostgreSQL."""

from __future__ import annotations

import json

from sqlalchemy import create_engine, inspect, pool, text

from app.core import migrations
from app.core.db import normalise_url

BEFORE = "0007_fleet_population"
DUTY = {"segments": [{"name": "parking brake", "current_ma": 60.0, "time_s": 240.0}]}


def test_0008_aircraft_duty_up_and_down_with_data(empty_db_url):
    """0007 with an aircraft, its reading and a valve installed on it -> 0008
    (kept, the aircraft on its type's duty; a duty and a duty table stored) ->
    0007 (column and table gone, aircraft, readings and installation kept) ->
    head."""
    migrations.upgrade(empty_db_url, BEFORE)
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    try:
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO aircraft (registration, aircraft_type, systems,"
                    " flight_cycles, revision, created_at, updated_at) VALUES"
                    " ('A-1', 'A320', :s, 900, 2, CURRENT_TIMESTAMP,"
                    " CURRENT_TIMESTAMP)"
                ),
                {"s": json.dumps(["brake"])},
            )
            conn.execute(
                text(
                    "INSERT INTO aircraft_counter_readings (registration,"
                    " flight_cycles, created_at) VALUES ('A-1', 900,"
                    " CURRENT_TIMESTAMP)"
                )
            )
            conn.execute(
                text(
                    "INSERT INTO valves (valve_id, valve_type,"
                    " flight_cycles_at_install, initial_clearance_um, flight_cycles,"
                    " revision, created_at, updated_at) VALUES ('V1',"
                    " 'nfpsv-paper', 0, 50, 900, 3, CURRENT_TIMESTAMP,"
                    " CURRENT_TIMESTAMP)"
                )
            )
            conn.execute(
                text(
                    "INSERT INTO installations (valve_id, aircraft_registration,"
                    " system, aircraft_flight_cycles_at_install,"
                    " flight_cycles_at_install, created_at) VALUES ('V1', 'A-1',"
                    " 'brake', 0, 0, CURRENT_TIMESTAMP)"
                )
            )
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
        with engine.begin() as conn:
            got = conn.execute(
                text("SELECT registration, flight_cycles, revision, duty FROM aircraft")
            ).all()
            assert [tuple(r) for r in got] == [("A-1", 900, 2, None)]
            conn.execute(
                text("UPDATE aircraft SET duty = :d WHERE registration = 'A-1'"),
                {"d": json.dumps(DUTY)},
            )
            conn.execute(
                text(
                    "INSERT INTO aircraft_duty_tables (key, type_id, data, created_at)"
                    " VALUES (:k, 'nfpsv-paper', :d, CURRENT_TIMESTAMP)"
                ),
                {"k": "a" * 64, "d": json.dumps({"threshold_m": None})},
            )
            duty = conn.execute(text("SELECT duty FROM aircraft")).scalar_one()
            duty = json.loads(duty) if isinstance(duty, str) else duty
            assert duty == DUTY
        migrations.downgrade(empty_db_url, BEFORE)
        with engine.connect() as conn:
            tables = set(inspect(conn).get_table_names())
            cols = {c["name"] for c in inspect(conn).get_columns("aircraft")}
            aircraft = conn.execute(
                text("SELECT registration, flight_cycles, revision FROM aircraft")
            ).all()
            readings = conn.execute(
                text(
                    "SELECT registration, flight_cycles FROM aircraft_counter_readings"
                )
            ).all()
            installs = conn.execute(
                text("SELECT valve_id, aircraft_registration FROM installations")
            ).all()
        assert "aircraft_duty_tables" not in tables
        assert "duty" not in cols
        assert [tuple(r) for r in aircraft] == [("A-1", 900, 2)]
        assert [tuple(r) for r in readings] == [("A-1", 900)]
        assert [tuple(r) for r in installs] == [("V1", "A-1")]
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
    finally:
        engine.dispose()
