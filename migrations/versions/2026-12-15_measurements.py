"""Measurements of valves: bench, BITE and teardown readings.

One table, ``measurements``: each reading of a valve at a count of its own
counter (kind, value and sigma in the kind's unit, source, stated conditions),
flagged when outside the type's measurement model, voidable like the other
records. Existing data is untouched (the type's measurement tables live in its
``derived`` results, which need no column). The downgrade drops the table and
with it the stored measurements (revision 0004 has no place for them).

Revision ID: 0005_measurements
Revises: 0004_type_status_measured_levels
Create Date: 2026-12-15 08:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_measurements"
down_revision: str | None = "0004_type_status_measured_levels"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

DT = sa.DateTime(timezone=True)


def upgrade() -> None:
    """Create the measurements table and its history index."""
    op.create_table(
        "measurements",
        sa.Column("measurement_id", sa.String(length=128), nullable=False),
        sa.Column("valve_id", sa.String(length=128), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("value", sa.Float(), nullable=False),
        sa.Column("sigma", sa.Float(), nullable=False),
        sa.Column("flight_cycles", sa.Integer(), nullable=False),
        sa.Column("measured_at", DT, nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("current_ma", sa.Float(), nullable=True),
        sa.Column("supply_pressure_mpa", sa.Float(), nullable=True),
        sa.Column("in_model_range", sa.Boolean(), nullable=False),
        sa.Column("voided_at", DT, nullable=True),
        sa.Column("void_reason", sa.Text(), nullable=True),
        sa.Column("voided_by", sa.String(length=128), nullable=True),
        sa.Column("created_by", sa.String(length=128), nullable=True),
        sa.Column("created_at", DT, nullable=False),
        sa.ForeignKeyConstraint(
            ["valve_id"],
            ["valves.valve_id"],
            name=op.f("fk_measurements_valve_id_valves"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("measurement_id", name=op.f("pk_measurements")),
    )
    op.create_index(
        "ix_measurements_valve_cycles",
        "measurements",
        ["valve_id", "flight_cycles"],
        unique=False,
    )


def downgrade() -> None:
    """Drop the table (its measurements go with it)."""
    op.drop_index("ix_measurements_valve_cycles", table_name="measurements")
    op.drop_table("measurements")
