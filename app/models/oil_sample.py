"""Oil samples: one lab result for one valve at one flight-cycle count."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Float, ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from app.models.base import Base, UTCDateTime, utcnow


class OilSample(Base):
    """An oil sample.

    ``sample_id`` is the lab's id, unique across the fleet. ``contamination_class``
    is the given or derived class in ``contamination_standard``; ``level`` is the
    numeric erosion level the engine uses (GJB420B level). A voided sample
    (``voided_at`` set, with its reason) is kept and excluded from every answer;
    ``supersedes`` names the sample a correction replaced. ``lab_metadata``: the
    extra columns of the lab file it came in (never used by the model). The history
    index
    ``(valve_id, flight_cycles)`` makes a valve's history one indexed range read.
    """

    __tablename__ = "oil_samples"
    __table_args__ = (
        Index("ix_oil_samples_valve_cycles", "valve_id", "flight_cycles"),
    )

    sample_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    valve_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("valves.valve_id", ondelete="CASCADE")
    )
    sampled_at: Mapped[datetime] = mapped_column(UTCDateTime())
    flight_cycles: Mapped[int] = mapped_column(Integer)
    contamination_standard: Mapped[str] = mapped_column(String(16))
    contamination_class: Mapped[str] = mapped_column(String(32))
    particle_counts_per_100ml: Mapped[dict[str, Any] | None] = mapped_column(
        JSON, nullable=True
    )
    level: Mapped[float] = mapped_column(Float)
    supersedes: Mapped[str | None] = mapped_column(String(128), nullable=True)
    voided_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    void_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    voided_by: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_by: Mapped[str | None] = mapped_column(String(128), nullable=True)
    lab_metadata: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
