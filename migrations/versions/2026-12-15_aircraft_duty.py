"""Per-aircraft duty: an aircraft may carry its own duty profile.

- ``aircraft.duty``: JSON, null for the type's duty (every existing aircraft);
  ``{"segments": [{"name", "current_ma", "time_s"}, ...]}`` when overridden.
- ``aircraft_duty_tables``: derived data, one row per (valve type parameter set,
  duty): the per-nozzle depth-per-cycle table over that duty and, for a
  per-nozzle type, the eq 24 threshold on that duty's wear path. Keyed by the
  parameter key of the type with the aircraft's duty (which includes the model
  version), so every replica reads what one computed.

The upgrade leaves every aircraft on its type's duty (answers unchanged); the
downgrade drops the column and the table (an override is lost, the aircraft and
everything else stay).

Revision ID: 0008_aircraft_duty
Revises: 0007_fleet_population
Create Date: 2026-12-15 10:30:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008_aircraft_duty"
down_revision: str | None = "0007_fleet_population"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Add ``aircraft.duty`` (null) and the duty tables."""
    # a plain ADD COLUMN on both backends (no table copy: other tables
    # reference the aircraft)
    op.add_column("aircraft", sa.Column("duty", sa.JSON(), nullable=True))
    op.create_table(
        "aircraft_duty_tables",
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("type_id", sa.String(length=128), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_aircraft_duty_tables")),
    )


def downgrade() -> None:
    """Drop the duty tables and ``aircraft.duty``."""
    op.drop_table("aircraft_duty_tables")
    if op.get_bind().dialect.name == "sqlite":
        # SQLite >= 3.35 drops a column in place; a batch copy of the table
        # would drop and recreate a table other tables reference
        op.execute("ALTER TABLE aircraft DROP COLUMN duty")
    else:
        op.drop_column("aircraft", "duty")
