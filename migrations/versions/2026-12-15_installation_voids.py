"""Installations can be voided: ``installations.voided_at``, ``void_reason`` and
``voided_by`` (as the other records have them).

Existing installations are not voided (the columns are null). The downgrade
drops the columns and the voided installations with them: revision 0005 has no
voids, and a voided installation kept there would count again. Nothing else
changes on the way down: a void already put the valve back as it was without
the installation (its counter, its placeholder), so the rows left are
consistent for 0005.

Revision ID: 0006_installation_voids
Revises: 0005_measurements
Create Date: 2026-12-15 08:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006_installation_voids"
down_revision: str | None = "0005_measurements"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Add the void columns (null: nothing is voided)."""
    with op.batch_alter_table("installations") as batch:
        batch.add_column(sa.Column("voided_at", sa.DateTime(timezone=True)))
        batch.add_column(sa.Column("void_reason", sa.Text(), nullable=True))
        batch.add_column(sa.Column("voided_by", sa.String(length=128)))


def downgrade() -> None:
    """Drop the voided installations, then the void columns."""
    op.execute("DELETE FROM installations WHERE voided_at IS NOT NULL")
    with op.batch_alter_table("installations") as batch:
        batch.drop_column("voided_by")
        batch.drop_column("void_reason")
        batch.drop_column("voided_at")
