"""Create valve_types, valves and oil_samples; seed the preset valve types.

Revision ID: 0001_create_valve_tables
Revises:
Create Date: 2026-12-13 00:20:00
"""

from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision: str = "0001_create_valve_tables"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# The engine's presets at the time of this revision (engine/parameters.py). The
# service adds any preset the engine gains later at start-up.
PRESETS = [
    (
        "nfpsv-paper",
        "The paper's valve (Table 1, unit-corrected and calibrated); wear settings "
        "reproduce Table 4 (eroded density 1070 kg/m3, 120 s of erosion per flight).",
    ),
    (
        "nfpsv-steel",
        "The paper's valve with physically consistent wear settings: steel flapper "
        "(7850 kg/m3) and 20 min of erosion per flight (the mission profile, Fig 18).",
    ),
]


def upgrade() -> None:
    """Create the tables and seed the presets."""
    valve_types = op.create_table(
        "valve_types",
        sa.Column("type_id", sa.String(length=128), nullable=False),
        sa.Column("base_type", sa.String(length=128), nullable=True),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("is_preset", sa.Boolean(), nullable=False),
        sa.Column("parameter_overrides_si", sa.JSON(), nullable=False),
        sa.Column("derived_key", sa.String(length=64), nullable=True),
        sa.Column("derived", sa.JSON(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["base_type"],
            ["valve_types.type_id"],
            name=op.f("fk_valve_types_base_type_valve_types"),
        ),
        sa.PrimaryKeyConstraint("type_id", name=op.f("pk_valve_types")),
    )
    op.create_table(
        "valves",
        sa.Column("valve_id", sa.String(length=128), nullable=False),
        sa.Column("valve_type", sa.String(length=128), nullable=False),
        sa.Column("part_number", sa.String(length=128), nullable=True),
        sa.Column("serial_number", sa.String(length=128), nullable=True),
        sa.Column("aircraft_registration", sa.String(length=128), nullable=True),
        sa.Column("position", sa.String(length=128), nullable=True),
        sa.Column("installed_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("flight_cycles_at_install", sa.Integer(), nullable=False),
        sa.Column("initial_clearance_um", sa.Float(), nullable=False),
        sa.Column("flight_cycles", sa.Integer(), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "flight_cycles >= flight_cycles_at_install", name=op.f("ck_valves_counter")
        ),
        sa.CheckConstraint(
            "initial_clearance_um > 0", name=op.f("ck_valves_clearance_positive")
        ),
        sa.ForeignKeyConstraint(
            ["valve_type"],
            ["valve_types.type_id"],
            name=op.f("fk_valves_valve_type_valve_types"),
        ),
        sa.PrimaryKeyConstraint("valve_id", name=op.f("pk_valves")),
    )
    op.create_index(
        op.f("ix_valves_aircraft_registration"),
        "valves",
        ["aircraft_registration"],
        unique=False,
    )
    op.create_index(
        op.f("ix_valves_valve_type"), "valves", ["valve_type"], unique=False
    )
    op.create_table(
        "oil_samples",
        sa.Column("sample_id", sa.String(length=128), nullable=False),
        sa.Column("valve_id", sa.String(length=128), nullable=False),
        sa.Column("sampled_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("flight_cycles", sa.Integer(), nullable=False),
        sa.Column("contamination_standard", sa.String(length=16), nullable=False),
        sa.Column("contamination_class", sa.String(length=32), nullable=False),
        sa.Column("particle_counts_per_100ml", sa.JSON(), nullable=True),
        sa.Column("level", sa.Float(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["valve_id"],
            ["valves.valve_id"],
            name=op.f("fk_oil_samples_valve_id_valves"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("sample_id", name=op.f("pk_oil_samples")),
    )
    op.create_index(
        "ix_oil_samples_valve_cycles",
        "oil_samples",
        ["valve_id", "flight_cycles"],
        unique=False,
    )
    now = datetime.now(UTC)
    op.bulk_insert(
        valve_types,
        [
            {
                "type_id": type_id,
                "base_type": None,
                "description": description,
                "is_preset": True,
                "parameter_overrides_si": {},
                "derived_key": None,
                "derived": None,
                "created_at": now,
            }
            for type_id, description in PRESETS
        ],
    )


def downgrade() -> None:
    """Drop the tables."""
    op.drop_index("ix_oil_samples_valve_cycles", table_name="oil_samples")
    op.drop_table("oil_samples")
    op.drop_index(op.f("ix_valves_valve_type"), table_name="valves")
    op.drop_index(op.f("ix_valves_aircraft_registration"), table_name="valves")
    op.drop_table("valves")
    op.drop_table("valve_types")
