"""oil_samples.lab_metadata: the extra columns of a lab file, kept with the sample.

Revision ID: 0003_oil_sample_lab_metadata
Revises: 0002_fleet_records
Create Date: 2026-12-15 04:40:00

Existing samples keep their data; their lab_metadata is NULL (they came without
extra columns). The downgrade drops the column (batch mode on SQLite).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003_oil_sample_lab_metadata"
down_revision: str | None = "0002_fleet_records"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("oil_samples") as batch:
        batch.add_column(sa.Column("lab_metadata", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("oil_samples") as batch:
        batch.drop_column("lab_metadata")
