"""Fleet records: aircraft, counters, installations, aircraft oil samples, shop
visits, fluid events, voids and the append-only audit trail.

Existing data is carried over: each valve's aircraft becomes an aircraft whose
counter is the largest of its valves' counters (a reading is stored), each valve
gets an open installation on it that keeps the valve's offset (its counter minus
the aircraft's), and a valve with no aircraft gets an open placeholder
installation, so every valve keeps eroding and answering as before.

Revision ID: 0002_fleet_records
Revises: 0001_create_valve_tables
Create Date: 2026-12-15 04:30:00
"""

from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision: str = "0002_fleet_records"
down_revision: str | None = "0001_create_valve_tables"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

DT = sa.DateTime(timezone=True)
_VOID = ("voided_at", "void_reason", "voided_by")


def _void_columns() -> list[sa.Column]:  # type: ignore[type-arg]
    return [
        sa.Column("voided_at", DT, nullable=True),
        sa.Column("void_reason", sa.Text(), nullable=True),
        sa.Column("voided_by", sa.String(length=128), nullable=True),
    ]


def _create_tables() -> None:
    op.create_table(
        "aircraft",
        sa.Column("registration", sa.String(length=128), nullable=False),
        sa.Column("aircraft_type", sa.String(length=128), nullable=True),
        sa.Column("systems", sa.JSON(), nullable=False),
        sa.Column("flight_cycles", sa.Integer(), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("created_at", DT, nullable=False),
        sa.Column("updated_at", DT, nullable=False),
        sa.PrimaryKeyConstraint("registration", name=op.f("pk_aircraft")),
    )
    op.create_table(
        "aircraft_counter_readings",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("registration", sa.String(length=128), nullable=False),
        sa.Column("flight_cycles", sa.Integer(), nullable=False),
        sa.Column("read_at", DT, nullable=True),
        sa.Column("created_at", DT, nullable=False),
        sa.ForeignKeyConstraint(
            ["registration"],
            ["aircraft.registration"],
            name=op.f("fk_aircraft_counter_readings_registration_aircraft"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_aircraft_counter_readings")),
    )
    op.create_index(
        "ix_counter_readings_aircraft_cycles",
        "aircraft_counter_readings",
        ["registration", "flight_cycles"],
        unique=False,
    )
    op.create_table(
        "installations",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("valve_id", sa.String(length=128), nullable=False),
        sa.Column("aircraft_registration", sa.String(length=128), nullable=True),
        sa.Column("position", sa.String(length=128), nullable=True),
        sa.Column("system", sa.String(length=64), nullable=True),
        sa.Column("installed_at", DT, nullable=True),
        sa.Column("aircraft_flight_cycles_at_install", sa.Integer(), nullable=True),
        sa.Column("flight_cycles_at_install", sa.Integer(), nullable=False),
        sa.Column("removed_at", DT, nullable=True),
        sa.Column("aircraft_flight_cycles_at_removal", sa.Integer(), nullable=True),
        sa.Column("flight_cycles_at_removal", sa.Integer(), nullable=True),
        sa.Column("removal_reason", sa.Text(), nullable=True),
        sa.Column("created_at", DT, nullable=False),
        sa.ForeignKeyConstraint(
            ["aircraft_registration"],
            ["aircraft.registration"],
            name=op.f("fk_installations_aircraft_registration_aircraft"),
        ),
        sa.ForeignKeyConstraint(
            ["valve_id"],
            ["valves.valve_id"],
            name=op.f("fk_installations_valve_id_valves"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_installations")),
    )
    op.create_index(
        "ix_installations_aircraft",
        "installations",
        ["aircraft_registration", "system"],
        unique=False,
    )
    op.create_index(
        "ix_installations_valve_cycles",
        "installations",
        ["valve_id", "flight_cycles_at_install"],
        unique=False,
    )
    op.create_table(
        "aircraft_oil_samples",
        sa.Column("sample_id", sa.String(length=128), nullable=False),
        sa.Column("registration", sa.String(length=128), nullable=False),
        sa.Column("system", sa.String(length=64), nullable=False),
        sa.Column("sampled_at", DT, nullable=False),
        sa.Column("aircraft_flight_cycles", sa.Integer(), nullable=False),
        sa.Column("contamination_standard", sa.String(length=16), nullable=False),
        sa.Column("contamination_class", sa.String(length=32), nullable=False),
        sa.Column("particle_counts_per_100ml", sa.JSON(), nullable=True),
        sa.Column("level", sa.Float(), nullable=False),
        sa.Column("supersedes", sa.String(length=128), nullable=True),
        *_void_columns(),
        sa.Column("created_by", sa.String(length=128), nullable=True),
        sa.Column("created_at", DT, nullable=False),
        sa.ForeignKeyConstraint(
            ["registration"],
            ["aircraft.registration"],
            name=op.f("fk_aircraft_oil_samples_registration_aircraft"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("sample_id", name=op.f("pk_aircraft_oil_samples")),
    )
    op.create_index(
        "ix_aircraft_oil_samples_system_cycles",
        "aircraft_oil_samples",
        ["registration", "system", "aircraft_flight_cycles"],
        unique=False,
    )
    op.create_table(
        "shop_visits",
        sa.Column("visit_id", sa.String(length=128), nullable=False),
        sa.Column("valve_id", sa.String(length=128), nullable=False),
        sa.Column("performed_at", DT, nullable=False),
        sa.Column("work", sa.String(length=32), nullable=False),
        sa.Column("flight_cycles", sa.Integer(), nullable=False),
        sa.Column("clearance_found_um", sa.Float(), nullable=True),
        sa.Column("clearance_after_um", sa.Float(), nullable=True),
        sa.Column("findings", sa.Text(), nullable=True),
        *_void_columns(),
        sa.Column("created_at", DT, nullable=False),
        sa.ForeignKeyConstraint(
            ["valve_id"],
            ["valves.valve_id"],
            name=op.f("fk_shop_visits_valve_id_valves"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("visit_id", name=op.f("pk_shop_visits")),
    )
    op.create_index(
        "ix_shop_visits_valve",
        "shop_visits",
        ["valve_id", "flight_cycles"],
        unique=False,
    )
    op.create_table(
        "fluid_events",
        sa.Column("event_id", sa.String(length=128), nullable=False),
        sa.Column("registration", sa.String(length=128), nullable=False),
        sa.Column("system", sa.String(length=64), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("aircraft_flight_cycles", sa.Integer(), nullable=False),
        sa.Column("performed_at", DT, nullable=False),
        sa.Column("contamination_standard", sa.String(length=16), nullable=True),
        sa.Column("contamination_class_after", sa.String(length=32), nullable=True),
        sa.Column("level_after", sa.Float(), nullable=True),
        *_void_columns(),
        sa.Column("created_at", DT, nullable=False),
        sa.ForeignKeyConstraint(
            ["registration"],
            ["aircraft.registration"],
            name=op.f("fk_fluid_events_registration_aircraft"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("event_id", name=op.f("pk_fluid_events")),
    )
    op.create_index(
        "ix_fluid_events_system_cycles",
        "fluid_events",
        ["registration", "system", "aircraft_flight_cycles"],
        unique=False,
    )
    op.create_table(
        "audit_events",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("at", DT, nullable=False),
        sa.Column("key_name", sa.String(length=128), nullable=False),
        sa.Column("request_id", sa.String(length=128), nullable=True),
        sa.Column("action", sa.String(length=64), nullable=False),
        sa.Column("resource_type", sa.String(length=64), nullable=False),
        sa.Column("resource_id", sa.String(length=128), nullable=False),
        sa.Column("valve_id", sa.String(length=128), nullable=True),
        sa.Column("changes", sa.JSON(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_audit_events")),
    )
    op.create_index("ix_audit_events_at", "audit_events", ["at"], unique=False)
    op.create_index(
        "ix_audit_events_resource",
        "audit_events",
        ["resource_type", "resource_id"],
        unique=False,
    )
    op.create_index("ix_audit_events_valve", "audit_events", ["valve_id"], unique=False)


_SQLITE_TRIGGERS = [
    "CREATE TRIGGER audit_events_no_update BEFORE UPDATE ON audit_events "
    "BEGIN SELECT RAISE(ABORT, 'audit_events is append-only'); END",
    "CREATE TRIGGER audit_events_no_delete BEFORE DELETE ON audit_events "
    "BEGIN SELECT RAISE(ABORT, 'audit_events is append-only'); END",
]
_PG_TRIGGERS = [
    "CREATE FUNCTION audit_events_append_only() RETURNS trigger AS $$ BEGIN "
    "RAISE EXCEPTION 'audit_events is append-only'; END; $$ LANGUAGE plpgsql",
    "CREATE TRIGGER audit_events_no_change BEFORE UPDATE OR DELETE ON audit_events "
    "FOR EACH ROW EXECUTE FUNCTION audit_events_append_only()",
    "CREATE TRIGGER audit_events_no_truncate BEFORE TRUNCATE ON audit_events "
    "FOR EACH STATEMENT EXECUTE FUNCTION audit_events_append_only()",
]


def _carry_over() -> None:
    """Aircraft, readings and open installations from the existing valves."""
    conn = op.get_bind()
    now = datetime.now(UTC)
    valves = conn.execute(
        sa.text(
            "SELECT valve_id, aircraft_registration, position, installed_at, "
            "flight_cycles_at_install, flight_cycles FROM valves ORDER BY valve_id"
        )
    ).all()
    counters: dict[str, int] = {}
    for v in valves:
        if v.aircraft_registration is not None:
            reg = v.aircraft_registration
            counters[reg] = max(counters.get(reg, 0), int(v.flight_cycles))
    meta = sa.MetaData()
    aircraft = sa.Table("aircraft", meta, autoload_with=conn)
    readings = sa.Table("aircraft_counter_readings", meta, autoload_with=conn)
    installs = sa.Table("installations", meta, autoload_with=conn)
    if counters:
        conn.execute(
            aircraft.insert(),
            [
                {
                    "registration": reg,
                    "aircraft_type": None,
                    "systems": ["brake"],
                    "flight_cycles": fc,
                    "revision": 0,
                    "created_at": now,
                    "updated_at": now,
                }
                for reg, fc in sorted(counters.items())
            ],
        )
        conn.execute(
            readings.insert(),
            [
                {
                    "registration": reg,
                    "flight_cycles": fc,
                    "read_at": None,
                    "created_at": now,
                }
                for reg, fc in sorted(counters.items())
            ],
        )
    rows = []
    for v in valves:
        reg = v.aircraft_registration
        offset = 0 if reg is None else int(v.flight_cycles) - counters[reg]
        rows.append(
            {
                "valve_id": v.valve_id,
                "aircraft_registration": reg,
                "position": v.position,
                "system": None if reg is None else "brake",
                "installed_at": v.installed_at,
                "aircraft_flight_cycles_at_install": (
                    None if reg is None else int(v.flight_cycles_at_install) - offset
                ),
                "flight_cycles_at_install": int(v.flight_cycles_at_install),
                "removed_at": None,
                "aircraft_flight_cycles_at_removal": None,
                "flight_cycles_at_removal": None,
                "removal_reason": None,
                "created_at": now,
            }
        )
    if rows:
        conn.execute(installs.insert(), rows)


def upgrade() -> None:
    """Create the record tables, add voids to oil samples, carry data over."""
    _create_tables()
    with op.batch_alter_table("oil_samples") as batch:
        batch.add_column(sa.Column("supersedes", sa.String(length=128), nullable=True))
        for column in _void_columns():
            batch.add_column(column)
        batch.add_column(sa.Column("created_by", sa.String(length=128), nullable=True))
    _carry_over()
    dialect = op.get_bind().dialect.name
    for statement in _SQLITE_TRIGGERS if dialect == "sqlite" else _PG_TRIGGERS:
        op.execute(statement)


def downgrade() -> None:
    """Back to valves and samples only.

    A valve's aircraft and position become those of its open installation (none
    when removed); voided samples are dropped (revision 0001 has no voids, and a
    voided sample must not count again); the other record tables are dropped.
    """
    conn = op.get_bind()
    conn.execute(
        sa.text(
            "UPDATE valves SET aircraft_registration = (SELECT i.aircraft_registration "
            "FROM installations i WHERE i.valve_id = valves.valve_id AND "
            "i.flight_cycles_at_removal IS NULL ORDER BY i.id DESC LIMIT 1), "
            "position = COALESCE((SELECT i.position FROM installations i WHERE "
            "i.valve_id = valves.valve_id AND i.flight_cycles_at_removal IS NULL "
            "ORDER BY i.id DESC LIMIT 1), position)"
        )
    )
    conn.execute(sa.text("DELETE FROM oil_samples WHERE voided_at IS NOT NULL"))
    if conn.dialect.name == "sqlite":
        op.execute("DROP TRIGGER IF EXISTS audit_events_no_update")
        op.execute("DROP TRIGGER IF EXISTS audit_events_no_delete")
    with op.batch_alter_table("oil_samples") as batch:
        batch.drop_column("created_by")
        for name in reversed(_VOID):
            batch.drop_column(name)
        batch.drop_column("supersedes")
    for index, table in [
        ("ix_audit_events_valve", "audit_events"),
        ("ix_audit_events_resource", "audit_events"),
        ("ix_audit_events_at", "audit_events"),
        ("ix_fluid_events_system_cycles", "fluid_events"),
        ("ix_shop_visits_valve", "shop_visits"),
        ("ix_aircraft_oil_samples_system_cycles", "aircraft_oil_samples"),
        ("ix_installations_valve_cycles", "installations"),
        ("ix_installations_aircraft", "installations"),
        ("ix_counter_readings_aircraft_cycles", "aircraft_counter_readings"),
    ]:
        op.drop_index(index, table_name=table)
    for table in [
        "audit_events",
        "fluid_events",
        "shop_visits",
        "aircraft_oil_samples",
        "installations",
        "aircraft_counter_readings",
        "aircraft",
    ]:
        op.drop_table(table)
    if conn.dialect.name == "postgresql":
        op.execute("DROP FUNCTION IF EXISTS audit_events_append_only()")
