"""Fleet learning: per-valve factor evidence, per-type population, removal causes.

- ``factor_evidence``: one row per measured valve, what its consistent
  measurements say about its log erosion-rate factor (the log-likelihood on the
  engine's grid as float64 bytes, its mean and sd, the measurements behind it,
  whether the valve was removed for cause or for a confirmed failure).
- ``type_populations``: one row per valve type with evidence, the fitted
  population (median, log-sigma and their 90 % intervals, valves, measurements,
  valves excluded), the per-type switch ``enabled`` (null: the default, on from 5
  informing valves) and ``revision`` (grows with every refit and switch change).
- ``installations.removed_for_cause`` and ``installations.confirmed_failure``:
  why a valve came off (false for every existing removal: their reasons are free
  text).

The evidence is derived data: the upgrade leaves both tables empty and the first
measurement written after it (or ``valve-life`` recomputing a type) fills them;
a database without measurements answers as before. The downgrade drops them (and
the two removal columns; the free-text reason stays).

Revision ID: 0007_fleet_population
Revises: 0006_installation_voids
Create Date: 2026-12-15 08:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007_fleet_population"
down_revision: str | None = "0006_installation_voids"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Create the evidence and population tables; add the removal causes."""
    op.create_table(
        "factor_evidence",
        sa.Column("valve_id", sa.String(length=128), nullable=False),
        sa.Column("valve_type", sa.String(length=128), nullable=False),
        sa.Column("log_likelihood", sa.LargeBinary(), nullable=False),
        sa.Column("mean", sa.Float(), nullable=False),
        sa.Column("sd", sa.Float(), nullable=False),
        sa.Column("measurements", sa.Integer(), nullable=False),
        sa.Column("removed_for_cause", sa.Boolean(), nullable=False),
        sa.Column("confirmed_failure", sa.Boolean(), nullable=False),
        sa.Column("computed_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["valve_id"],
            ["valves.valve_id"],
            name=op.f("fk_factor_evidence_valve_id_valves"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("valve_id", name=op.f("pk_factor_evidence")),
    )
    op.create_index(
        op.f("ix_factor_evidence_valve_type"), "factor_evidence", ["valve_type"]
    )
    op.create_table(
        "type_populations",
        sa.Column("type_id", sa.String(length=128), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("median", sa.Float(), nullable=False),
        sa.Column("log_sigma", sa.Float(), nullable=False),
        sa.Column("median_p05", sa.Float(), nullable=False),
        sa.Column("median_p95", sa.Float(), nullable=False),
        sa.Column("log_sigma_p05", sa.Float(), nullable=False),
        sa.Column("log_sigma_p95", sa.Float(), nullable=False),
        sa.Column("valves", sa.Integer(), nullable=False),
        sa.Column("measurements", sa.Integer(), nullable=False),
        sa.Column("excluded", sa.Integer(), nullable=False),
        sa.Column("enabled", sa.Boolean(), nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["type_id"],
            ["valve_types.type_id"],
            name=op.f("fk_type_populations_type_id_valve_types"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("type_id", name=op.f("pk_type_populations")),
    )
    with op.batch_alter_table("installations") as batch:
        batch.add_column(
            sa.Column(
                "removed_for_cause",
                sa.Boolean(),
                nullable=False,
                server_default=sa.false(),
            )
        )
        batch.add_column(
            sa.Column(
                "confirmed_failure",
                sa.Boolean(),
                nullable=False,
                server_default=sa.false(),
            )
        )


def downgrade() -> None:
    """Drop the evidence and population tables and the removal causes."""
    with op.batch_alter_table("installations") as batch:
        batch.drop_column("confirmed_failure")
        batch.drop_column("removed_for_cause")
    op.drop_table("type_populations")
    op.drop_index(op.f("ix_factor_evidence_valve_type"), table_name="factor_evidence")
    op.drop_table("factor_evidence")
