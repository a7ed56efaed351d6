"""Valve-type status (computing/ready/failed); count samples' levels as measured.

- ``valve_types.status`` (``computing``, ``ready`` or ``failed``; existing rows
  are ``ready``: they were created synchronously), ``status_reason`` (why a type
  failed) and ``lease_until`` (until when a replica computing the type's tables
  holds it; an expired lease is taken over, so a restart never leaves a type
  computing forever).
- ``oil_samples.level`` of a sample with particle counts becomes the continuous
  level the counts measure (``engine.contamination.measured_level``: the class
  plus log2 of the governing bin's count over its class limit); the downgrade
  puts back the class's level. Samples given as a class only keep theirs.

Revision ID: 0004_type_status_measured_levels
Revises: 0003_oil_sample_lab_metadata
Create Date: 2026-12-15 04:50:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from engine import contamination

revision: str = "0004_type_status_measured_levels"
down_revision: str | None = "0003_oil_sample_lab_metadata"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_SAMPLES = sa.table(
    "oil_samples",
    sa.column("sample_id", sa.String()),
    sa.column("contamination_standard", sa.String()),
    sa.column("contamination_class", sa.String()),
    sa.column("particle_counts_per_100ml", sa.JSON()),
    sa.column("level", sa.Float()),
)


def _relevel(measured: bool) -> None:
    """Set the level of every sample with counts: as measured, or the class's."""
    conn = op.get_bind()
    rows = conn.execute(
        sa.select(
            _SAMPLES.c.sample_id,
            _SAMPLES.c.contamination_standard,
            _SAMPLES.c.contamination_class,
            _SAMPLES.c.particle_counts_per_100ml,
        ).where(_SAMPLES.c.particle_counts_per_100ml.is_not(None))
    ).all()
    updates = []
    for sample_id, standard, cls, counts in rows:
        if not counts:  # a JSON null
            continue
        if measured:
            level = contamination.measured_level(
                standard, {k: float(v) for k, v in counts.items()}
            )
        else:
            level = contamination.parse_class(standard, cls).level
        updates.append({"sid": sample_id, "lv": float(level)})
    if updates:
        conn.execute(
            _SAMPLES.update()
            .where(_SAMPLES.c.sample_id == sa.bindparam("sid"))
            .values(level=sa.bindparam("lv")),
            updates,
        )


def upgrade() -> None:
    """Add the type status columns; count samples get their measured level."""
    with op.batch_alter_table("valve_types") as batch:
        batch.add_column(
            sa.Column(
                "status", sa.String(length=16), nullable=False, server_default="ready"
            )
        )
        batch.add_column(sa.Column("status_reason", sa.Text(), nullable=True))
        batch.add_column(
            sa.Column("lease_until", sa.DateTime(timezone=True), nullable=True)
        )
    _relevel(measured=True)


def downgrade() -> None:
    """Drop the status columns (every type row stays: before this revision a
    type's results are computed on first use, so one still computing is simply
    computed then); count samples get their class's level back."""
    with op.batch_alter_table("valve_types") as batch:
        batch.drop_column("lease_until")
        batch.drop_column("status_reason")
        batch.drop_column("status")
    _relevel(measured=False)
