"""Counter readings as dated, voidable records.

- ``aircraft_counter_readings.read_at``: every reading is dated. A reading stored
  without a date (a registration's count, a valve PATCH) gets its write time
  (``created_at``) and ``read_at_estimated = true``: such a reading stays the
  counter it was, but enters no contradiction check (its date is a guess).
- ``read_at_estimated`` (boolean, false for a reading whose date was given).
- ``voided_at``, ``void_reason``, ``voided_by``: a voided reading is kept and
  counts for nothing.

The upgrade changes no answer: the counters stay as they are. The downgrade drops
the new columns (a void is lost: the reading counts again) and leaves the dates
in place (0008 accepts dated readings).

Revision ID: 0009_dated_counter_readings
Revises: 0008_aircraft_duty
Create Date: 2026-12-23 23:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009_dated_counter_readings"
down_revision: str | None = "0008_aircraft_duty"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_COLUMNS = ("read_at_estimated", "voided_at", "void_reason", "voided_by")


def upgrade() -> None:
    """Add the columns; date every undated reading with its write time."""
    table = "aircraft_counter_readings"
    op.add_column(
        table,
        sa.Column(
            "read_at_estimated",
            sa.Boolean(),
            nullable=False,
            server_default=sa.false(),
        ),
    )
    op.add_column(table, sa.Column("voided_at", sa.DateTime(timezone=True)))
    op.add_column(table, sa.Column("void_reason", sa.Text()))
    op.add_column(table, sa.Column("voided_by", sa.String(length=128)))
    op.execute(
        f"UPDATE {table} SET read_at = created_at, read_at_estimated = "
        f"{'1' if op.get_bind().dialect.name == 'sqlite' else 'true'} "
        "WHERE read_at IS NULL"
    )
    op.create_index(
        "ix_counter_readings_aircraft_read_at", table, ["registration", "read_at"]
    )


def downgrade() -> None:
    """Drop the columns (the dates stay)."""
    table = "aircraft_counter_readings"
    op.drop_index("ix_counter_readings_aircraft_read_at", table_name=table)
    for name in reversed(_COLUMNS):
        if op.get_bind().dialect.name == "sqlite":
            op.execute(f"ALTER TABLE {table} DROP COLUMN {name}")
        else:
            op.drop_column(table, name)
