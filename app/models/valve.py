"""Valves: one installed servo valve with its flight-cycle counter."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import CheckConstraint, Float, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.models.base import Base, UTCDateTime, utcnow


class Valve(Base):
    """A valve.

    ``flight_cycles`` is the current counter (never decreasing).
    ``revision`` grows with every change to the valve or its samples; answers
    derived from the history are memoised per ``(valve_id, revision)``.
    """

    __tablename__ = "valves"
    __table_args__ = (
        CheckConstraint("flight_cycles >= flight_cycles_at_install", name="counter"),
        CheckConstraint("initial_clearance_um > 0", name="clearance_positive"),
    )

    valve_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    valve_type: Mapped[str] = mapped_column(
        String(128), ForeignKey("valve_types.type_id"), index=True
    )
    part_number: Mapped[str | None] = mapped_column(String(128), nullable=True)
    serial_number: Mapped[str | None] = mapped_column(String(128), nullable=True)
    aircraft_registration: Mapped[str | None] = mapped_column(
        String(128), nullable=True, index=True
    )
    position: Mapped[str | None] = mapped_column(String(128), nullable=True)
    installed_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    flight_cycles_at_install: Mapped[int] = mapped_column(Integer, default=0)
    initial_clearance_um: Mapped[float] = mapped_column(Float)
    flight_cycles: Mapped[int] = mapped_column(Integer)
    revision: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
