"""Migration 0007 (fleet population) up and down with data, SQLite and PostgreSQL."""

from __future__ import annotations

from sqlalchemy import create_engine, inspect, pool, text

from app.core import migrations
from app.core.db import normalise_url

BEFORE = "0006_installation_voids"


def test_0007_fleet_population_up_and_down_with_data(empty_db_url):
    """0006 with a valve, a removal and a measurement -> 0007 (kept; removals
    not for cause; evidence and a population stored) -> 0006 (tables and columns
    gone, the rest kept) -> head."""
    migrations.upgrade(empty_db_url, BEFORE)
    engine = create_engine(normalise_url(empty_db_url), poolclass=pool.NullPool)
    try:
        with engine.begin() as conn:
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
                    "INSERT INTO installations (valve_id, flight_cycles_at_install,"
                    " flight_cycles_at_removal, removal_reason, created_at) VALUES"
                    " ('V1', 0, 900, 'leak', CURRENT_TIMESTAMP)"
                )
            )
            conn.execute(
                text(
                    "INSERT INTO measurements (measurement_id, valve_id, kind, value,"
                    " sigma, flight_cycles, measured_at, source, in_model_range,"
                    " created_at) VALUES ('M1', 'V1', 'clearance_um', 51.5, 0.5, 900,"
                    " CURRENT_TIMESTAMP, 'inspection', :t, CURRENT_TIMESTAMP)"
                ),
                {"t": True},
            )
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
        with engine.begin() as conn:
            got = conn.execute(
                text(
                    "SELECT valve_id, removal_reason, removed_for_cause,"
                    " confirmed_failure FROM installations"
                )
            ).all()
            assert [tuple(r) for r in got] == [("V1", "leak", False, False)]
            conn.execute(
                text(
                    "INSERT INTO factor_evidence (valve_id, valve_type, log_likelihood,"
                    " mean, sd, measurements, removed_for_cause, confirmed_failure,"
                    " computed_at) VALUES ('V1', 'nfpsv-paper', :b, 0.2, 0.3, 1, :f,"
                    " :f, CURRENT_TIMESTAMP)"
                ),
                {"b": b"\x00" * 968, "f": False},
            )
            conn.execute(
                text(
                    "INSERT INTO type_populations (type_id, revision, median,"
                    " log_sigma, median_p05, median_p95, log_sigma_p05, log_sigma_p95,"
                    " valves, measurements, excluded, enabled, updated_at) VALUES"
                    " ('nfpsv-paper', 4, 1.2, 0.3, 1.1, 1.3, 0.25, 0.35, 1, 1, 0, :e,"
                    " CURRENT_TIMESTAMP)"
                ),
                {"e": True},
            )
            ev = conn.execute(text("SELECT valve_id, mean FROM factor_evidence")).all()
            assert [tuple(r) for r in ev] == [("V1", 0.2)]
        migrations.downgrade(empty_db_url, BEFORE)
        with engine.connect() as conn:
            tables = set(inspect(conn).get_table_names())
            cols = {c["name"] for c in inspect(conn).get_columns("installations")}
            kept = conn.execute(
                text("SELECT measurement_id, value FROM measurements")
            ).all()
            removal = conn.execute(
                text(
                    "SELECT removal_reason, flight_cycles_at_removal FROM installations"
                )
            ).all()
        assert "factor_evidence" not in tables
        assert "type_populations" not in tables
        assert "removed_for_cause" not in cols
        assert [tuple(r) for r in kept] == [("M1", 51.5)]
        assert [tuple(r) for r in removal] == [("leak", 900)]
        migrations.upgrade(empty_db_url, "head")
        migrations.check(empty_db_url)
    finally:
        engine.dispose()
