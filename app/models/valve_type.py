"""Valve types: the seeded presets and custom types (a base plus overrides)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Boolean, ForeignKey, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from app.models.base import Base, UTCDateTime, utcnow


class ValveType(Base):
    """A valve type.

    ``parameter_overrides_si`` are dotted engine parameter names to SI values over
    ``base_type`` (empty for a preset). ``derived`` holds what depends only on the
    parameter set (failure threshold, dynamic erosion rate), computed once and kept
    here so every replica reuses it; ``derived_key`` identifies the parameter set
    and model version it was computed for.

    ``status`` is ``computing`` while a new custom type's tables are computed in
    the background, then ``ready`` or ``failed`` (``status_reason`` says why);
    ``lease_until`` is when the replica computing it must have renewed its claim,
    after which another replica (or a restart) takes the computation over.
    ``progress`` is the computing replica's last report
    (:mod:`app.records.type_progress`), null when none.
    """

    __tablename__ = "valve_types"

    type_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    base_type: Mapped[str | None] = mapped_column(
        String(128), ForeignKey("valve_types.type_id"), nullable=True
    )
    description: Mapped[str] = mapped_column(Text, default="")
    is_preset: Mapped[bool] = mapped_column(Boolean, default=False)
    parameter_overrides_si: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    derived_key: Mapped[str | None] = mapped_column(String(64), nullable=True)
    derived: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    status: Mapped[str] = mapped_column(
        String(16), default="ready", server_default="ready"
    )
    status_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    lease_until: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    progress: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
