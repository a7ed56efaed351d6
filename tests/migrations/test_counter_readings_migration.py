"""Migration 0009 (dated counter readings) up and down with data, SQLite and
PostgreSQL: an undated reading is carried over dated with its write time and
``read_at_estimated``; a dated one is kept as it was; the answers stay."""

from __future__ import annotations

import json
from datetime import UTC, datetime

from sqlalchemy import create_engine, inspect, pool, text

from app.core import migrations
from app.core.db import normalise_url

BEFORE = "0008_aircraft_duty"
WRITTEN = datetime(2026, 3, 4, 5, 6, 7, tzinfo=UTC)
READ = datetime(2026, 6, 1, tzinfo=UTC)


def _utc(value: object) -> datetime:
    if isinstance(value, str):
        value = datetime.fromisoformat(value)
    assert isinstance(value, datetime)
    return value if value.tzinfo else value.replace(tzinfo=UTC)


def test_0009_dated_counter_readings_up_and_down_with_data(empty_db_url):
    migrations.upgrade(empty_db_url, BEFORE)
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    try:
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO aircraft (registration, aircraft_type, systems,"
                    " flight_cycles, revision, created_at, updated_at) VALUES"
                    " ('A-1', 'A320', :s, 1500, 2, :w, :w)"
                ),
                {"s": json.dumps(["brake"]), "w": WRITTEN},
            )
            conn.execute(
                text(
                    "INSERT INTO aircraft_counter_readings (registration,"
                    " flight_cycles, read_at, created_at) VALUES"
                    " ('A-1', 900, NULL, :w), ('A-1', 1500, :r, :w)"
                ),
                {"w": WRITTEN, "r": READ},
            )
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
        with engine.connect() as conn:
            rows = conn.execute(
                text(
                    "SELECT flight_cycles, read_at, read_at_estimated, voided_at"
                    " FROM aircraft_counter_readings ORDER BY flight_cycles"
                )
            ).all()
            counter = conn.execute(
                text("SELECT flight_cycles FROM aircraft")
            ).scalar_one()
        assert [(r[0], _utc(r[1]), bool(r[2]), r[3]) for r in rows] == [
            (900, WRITTEN, True, None),
            (1500, READ, False, None),
        ]
        assert counter == 1500
        migrations.downgrade(empty_db_url, BEFORE)
        with engine.connect() as conn:
            cols = {
                c["name"]
                for c in inspect(conn).get_columns("aircraft_counter_readings")
            }
            kept = conn.execute(
                text(
                    "SELECT flight_cycles, read_at FROM aircraft_counter_readings"
                    " ORDER BY flight_cycles"
                )
            ).all()
        assert not cols & {"read_at_estimated", "voided_at", "void_reason", "voided_by"}
        assert [(r[0], _utc(r[1])) for r in kept] == [(900, WRITTEN), (1500, READ)]
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
    finally:
        engine.dispose()
