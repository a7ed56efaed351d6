"""Migrations: upgrade, downgrade, upgrade again; the models match (alembic check)."""

from __future__ import annotations

import math

import pytest
from sqlalchemy import create_engine, event, inspect, pool, text

from app.core import migrations
from app.core.db import normalise_url

TABLES = {"valve_types", "valves", "oil_samples"}


def _tables(url: str) -> set[str]:
    engine = create_engine(normalise_url(url), poolclass=pool.NullPool)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


def test_upgrade_downgrade_upgrade_and_check(empty_db_url):
    migrations.upgrade(empty_db_url, "head")
    assert TABLES <= _tables(empty_db_url)
    migrations.check(empty_db_url)
    current, head = migrations.current_and_head(empty_db_url)
    assert current == head
    migrations.downgrade(empty_db_url, "base")
    assert not (TABLES & _tables(empty_db_url))
    migrations.upgrade(empty_db_url, "head")
    migrations.check(empty_db_url)
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    try:
        with engine.connect() as conn:
            ids = {r[0] for r in conn.execute(text("SELECT type_id FROM valve_types"))}
    finally:
        engine.dispose()
    assert {"nfpsv-paper", "nfpsv-steel"} <= ids


def test_sqlite_connection_settings(tmp_path):
    from app.core.db import Database, make_engine

    url = f"sqlite:///{tmp_path / 'p.db'}"
    migrations.upgrade(url)
    db = Database(make_engine(url, busy_timeout_ms=1234))
    try:
        with db.engine.connect() as conn:
            assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
            assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 1234
            assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
            assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        statements: list[str] = []

        @event.listens_for(db.engine, "before_cursor_execute")
        def _log(_c, _cur, statement, *_a):
            statements.append(statement)

        with db.write() as session, session.begin():
            session.execute(text("SELECT 1"))
        with db.read() as session, session.begin():
            session.execute(text("SELECT 1"))
        begins = [s for s in statements if s.startswith("BEGIN")]
        assert begins == ["BEGIN IMMEDIATE", "BEGIN"]
    finally:
        db.dispose()


def test_migrations_dir_lookup(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    found = migrations.migrations_dir()
    assert (found / "env.py").is_file()
    assert migrations.migrations_dir(str(found)) == found
    monkeypatch.setattr(
        migrations, "candidate_dirs", lambda configured=None: [tmp_path]
    )
    with pytest.raises(FileNotFoundError, match="VALVE_LIFE_MIGRATIONS_DIR"):
        migrations.migrations_dir()


def test_lab_metadata_revision_keeps_samples_both_ways(empty_db_url):
    """0002 adds oil_samples.lab_metadata over existing rows and drops it again."""
    migrations.upgrade(empty_db_url, "0001_create_valve_tables")
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    row = (
        "INSERT INTO oil_samples (sample_id, valve_id, sampled_at, flight_cycles, "
        "contamination_standard, contamination_class, level, created_at) VALUES "
        "('S-1', 'V-1', '2026-01-01 00:00:00', 10, 'GJB420B', '6', 6.0, "
        "'2026-01-01 00:00:00')"
    )
    try:
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO valves (valve_id, valve_type, aircraft_registration, "
                    "position, flight_cycles_at_install, flight_cycles, "
                    "initial_clearance_um, revision, created_at, updated_at) VALUES "
                    "('V-1', 'nfpsv-paper', 'B-1', 'left', 0, 10, 50.0, 1, "
                    "'2026-01-01 00:00:00', '2026-01-01 00:00:00')"
                )
            )
            conn.execute(text(row))
        migrations.upgrade(empty_db_url, "0003_oil_sample_lab_metadata")
        cols = {c["name"] for c in inspect(engine).get_columns("oil_samples")}
        assert "lab_metadata" in cols
        with engine.begin() as conn:
            got = conn.execute(
                text("SELECT sample_id, flight_cycles, lab_metadata FROM oil_samples")
            ).all()
        assert [tuple(r) for r in got] == [("S-1", 10, None)]
        migrations.downgrade(empty_db_url, "0001_create_valve_tables")
        engine.dispose()
        cols = {c["name"] for c in inspect(engine).get_columns("oil_samples")}
        assert "lab_metadata" not in cols
        with engine.begin() as conn:
            got = conn.execute(
                text("SELECT sample_id, flight_cycles, level FROM oil_samples")
            ).all()
        assert [tuple(r) for r in got] == [("S-1", 10, 6.0)]
    finally:
        engine.dispose()


def test_0004_relevels_count_samples_and_adds_type_status(empty_db_url):
    """0001 -> data -> 0004 (continuous levels, status) -> 0001 (class levels)."""
    import json

    migrations.upgrade(empty_db_url, "0001_create_valve_tables")
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    counts = {"5-15": 20000, "15-25": 3000}  # NAS 7 (16000 < 20000 <= 32000)
    try:
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO valves (valve_id, valve_type,"
                    " flight_cycles_at_install,"
                    " initial_clearance_um, flight_cycles, revision, created_at,"
                    " updated_at) VALUES ('V1', 'nfpsv-paper', 0, 50, 0, 1,"
                    " CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
                )
            )
            for sid, cls, c, level in (
                ("S1", "7", json.dumps(counts), 7.0),
                ("S2", "6", None, 6.0),
            ):
                conn.execute(
                    text(
                        "INSERT INTO oil_samples (sample_id, valve_id, sampled_at,"
                        " flight_cycles, contamination_standard, contamination_class,"
                        " particle_counts_per_100ml, level, created_at) VALUES (:s,"
                        " 'V1', CURRENT_TIMESTAMP, :n, 'NAS1638', :c, :j, :l,"
                        " CURRENT_TIMESTAMP)"
                    ),
                    {
                        "s": sid,
                        "n": 10 if sid == "S1" else 20,
                        "c": cls,
                        "j": c,
                        "l": level,
                    },
                )

        def levels() -> dict[str, float]:
            with engine.connect() as conn:
                rows = conn.execute(text("SELECT sample_id, level FROM oil_samples"))
                return {r[0]: float(r[1]) for r in rows}

        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
        got = levels()
        # 7 + log2(20000 / 32000), the governing 5-15 bin (15-25: 3000 / 5700)
        assert got["S1"] == pytest.approx(7 + math.log2(20000 / 32000), abs=1e-12)
        assert got["S2"] == 6.0
        with engine.connect() as conn:
            status = dict(
                conn.execute(text("SELECT type_id, status FROM valve_types")).all()
            )
        assert status == {"nfpsv-paper": "ready", "nfpsv-steel": "ready"}
        migrations.downgrade(empty_db_url, "0001_create_valve_tables")
        assert levels() == {"S1": 7.0, "S2": 6.0}
        with engine.connect() as conn:
            cols = {c["name"] for c in inspect(conn).get_columns("valve_types")}
        assert "status" not in cols
        assert "lease_until" not in cols
        migrations.upgrade(empty_db_url, "head")
        assert levels()["S1"] == pytest.approx(6.321928094887363)
    finally:
        engine.dispose()


def test_0005_measurements_up_and_down_with_data(empty_db_url):
    """0004 with a valve and a sample -> 0005 (the valve and its sample kept, a
    measurement stored) -> 0004 (the table gone, the rest kept) -> head."""
    migrations.upgrade(empty_db_url, "0004_type_status_measured_levels")
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    try:
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO valves (valve_id, valve_type,"
                    " flight_cycles_at_install, initial_clearance_um, flight_cycles,"
                    " revision, created_at, updated_at) VALUES ('V1', 'nfpsv-paper',"
                    " 0, 50, 900, 3, CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
                )
            )
            conn.execute(
                text(
                    "INSERT INTO oil_samples (sample_id, valve_id, sampled_at,"
                    " flight_cycles, contamination_standard, contamination_class,"
                    " level, created_at) VALUES ('S1', 'V1', CURRENT_TIMESTAMP, 800,"
                    " 'GJB420B', '6', 6.0, CURRENT_TIMESTAMP)"
                )
            )
        migrations.upgrade(empty_db_url, "head")  # 0005 and those after it
        migrations.check(empty_db_url)
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO measurements (measurement_id, valve_id, kind, value,"
                    " sigma, flight_cycles, measured_at, source, current_ma,"
                    " in_model_range, created_at) VALUES ('M1', 'V1',"
                    " 'brake_pressure_mpa', 20.5, 0.1, 900, CURRENT_TIMESTAMP,"
                    " 'bite', 60.0, :t, CURRENT_TIMESTAMP)"
                ),
                {"t": True},
            )
            got = conn.execute(
                text(
                    "SELECT measurement_id, kind, value, current_ma, in_model_range"
                    " FROM measurements"
                )
            ).all()
            kept = (
                conn.execute(text("SELECT valve_id, revision FROM valves")).all()
                + conn.execute(text("SELECT sample_id, level FROM oil_samples")).all()
            )
        assert [tuple(r) for r in got] == [
            ("M1", "brake_pressure_mpa", 20.5, 60.0, True)
        ]
        assert [tuple(r) for r in kept] == [("V1", 3), ("S1", 6.0)]
        migrations.downgrade(empty_db_url, "0004_type_status_measured_levels")
        assert "measurements" not in _tables(empty_db_url)
        with engine.connect() as conn:
            assert conn.execute(text("SELECT COUNT(*) FROM oil_samples")).scalar() == 1
            assert conn.execute(text("SELECT COUNT(*) FROM valves")).scalar() == 1
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
        with engine.connect() as conn:
            assert conn.execute(text("SELECT COUNT(*) FROM measurements")).scalar() == 0
    finally:
        engine.dispose()
