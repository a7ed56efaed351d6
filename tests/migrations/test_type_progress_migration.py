"""Migration 0010 (type computation progress) up and down with data, SQLite and
PostgreSQL: a custom type left computing keeps its row, status and lease, and
gets a null progress (shown as ``starting``); the downgrade drops only the
column."""

from __future__ import annotations

import json
from datetime import UTC, datetime

from sqlalchemy import create_engine, inspect, pool, text

from app.core import migrations
from app.core.db import normalise_url

BEFORE = "0009_dated_counter_readings"
LEASE = datetime(2026, 12, 24, 1, 0, 0, tzinfo=UTC)
ROW = (
    "SELECT type_id, base_type, status, parameter_overrides_si FROM valve_types"
    " WHERE type_id = 'tight'"
)


def test_0010_type_progress_up_and_down_with_data(empty_db_url):
    migrations.upgrade(empty_db_url, BEFORE)
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    overrides = {"spool.overlap": 3.0e-5}
    try:
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO valve_types (type_id, base_type, description,"
                    " is_preset, parameter_overrides_si, status, lease_until,"
                    " created_at) VALUES ('tight', 'nfpsv-paper', 'd', :f, :o,"
                    " 'computing', :l, :l)"
                ),
                {"f": False, "o": json.dumps(overrides), "l": LEASE},
            )
            before = conn.execute(text(ROW)).one()
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
        with engine.connect() as conn:
            after = conn.execute(text(ROW)).one()
            progress = conn.execute(
                text("SELECT progress FROM valve_types WHERE type_id = 'tight'")
            ).scalar_one()
        assert tuple(after) == tuple(before)
        assert after[2] == "computing"
        assert progress is None
        migrations.downgrade(empty_db_url, BEFORE)
        with engine.connect() as conn:
            cols = {c["name"] for c in inspect(conn).get_columns("valve_types")}
            kept = conn.execute(text(ROW)).one()
        assert "progress" not in cols
        assert tuple(kept) == tuple(before)
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
    finally:
        engine.dispose()
