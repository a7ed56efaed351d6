"""Measurements of a valve: bench, BITE and teardown readings."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import Boolean, Float, ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from app.models.base import Base, UTCDateTime, utcnow


class Measurement(Base):
    """One reading of a valve at one flight-cycle count of its counter.

    ``kind`` names the quantity and its unit (``clearance_um``, ``dead_zone_ma``,
    ``brake_pressure_mpa``, ``quiescent_flow_lpm``, ``rise_time_ms``,
    ``fall_time_ms``); ``value`` and ``sigma`` are in that unit (``sigma`` as
    used: the kind's default when the client gave none). ``source`` is
    ``bench``, ``bite`` or ``inspection``; ``current_ma`` and
    ``supply_pressure_mpa`` are the stated conditions. ``in_model_range`` is
    False when the value lies outside what the type's measurement model can
    give: such a reading is stored and flagged, never refused, and does not
    weigh the posterior. A voided measurement (``voided_at`` with its reason) is
    kept and excluded from every answer. ``measurement_id`` is the client's id,
    unique across the fleet.
    """

    __tablename__ = "measurements"
    __table_args__ = (
        Index("ix_measurements_valve_cycles", "valve_id", "flight_cycles"),
    )

    measurement_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    valve_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("valves.valve_id", ondelete="CASCADE")
    )
    kind: Mapped[str] = mapped_column(String(32))
    value: Mapped[float] = mapped_column(Float)
    sigma: Mapped[float] = mapped_column(Float)
    flight_cycles: Mapped[int] = mapped_column(Integer)
    measured_at: Mapped[datetime] = mapped_column(UTCDateTime())
    source: Mapped[str] = mapped_column(String(16))
    current_ma: Mapped[float | None] = mapped_column(Float, nullable=True)
    supply_pressure_mpa: Mapped[float | None] = mapped_column(Float, nullable=True)
    in_model_range: Mapped[bool] = mapped_column(Boolean, default=True)
    voided_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    void_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    voided_by: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_by: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
