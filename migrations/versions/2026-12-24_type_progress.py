"""Progress of a valve type's background computation.

- ``valve_types.progress`` (JSON, nullable): the computing replica's last report
  (stage, items done and total, when), shown by ``GET /valve-types/{type_id}``
  while the type is ``computing``. Existing rows keep everything and get null:
  a type still computing shows ``starting`` until its replica reports.

The downgrade drops the column (only reports are lost).

Revision ID: 0010_type_computation_progress
Revises: 0009_dated_counter_readings
Create Date: 2026-12-24 02:10:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010_type_computation_progress"
down_revision: str | None = "0009_dated_counter_readings"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Add the progress column (null on every existing row)."""
    with op.batch_alter_table("valve_types") as batch:
        batch.add_column(sa.Column("progress", sa.JSON(), nullable=True))


def downgrade() -> None:
    """Drop the progress column."""
    with op.batch_alter_table("valve_types") as batch:
        batch.drop_column("progress")
