"""Fleet records: aircraft and their counters, installations, aircraft oil
samples, shop visits, fluid events and the audit trail (docs/service.md, the
records model).

Counters: every ``flight_cycles`` column is the valve's own counter; every
``aircraft_flight_cycles`` column is an aircraft's count (an aircraft's own
``flight_cycles`` is its counter). An installation maps one to the other while
it is open: ``valve count = aircraft count + (flight_cycles_at_install -
aircraft_flight_cycles_at_install)``.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    false,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.models.base import Base, UTCDateTime, utcnow


class Aircraft(Base):
    """An aircraft: its hydraulic systems and its flight-cycle counter."""

    __tablename__ = "aircraft"

    registration: Mapped[str] = mapped_column(String(128), primary_key=True)
    aircraft_type: Mapped[str | None] = mapped_column(String(128), nullable=True)
    systems: Mapped[list[str]] = mapped_column(JSON)
    flight_cycles: Mapped[int] = mapped_column(Integer)
    revision: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    # the aircraft's own duty, {"segments": [{"name", "current_ma",
    # "time_s"}]}; null: each valve's type's duty
    duty: Mapped[dict[str, Any] | None] = mapped_column(
        JSON(none_as_null=True), nullable=True
    )


class AircraftDutyTable(Base):
    """Derived: a valve type's wear tables under an aircraft's duty.

    ``key`` is the parameter key of the type with the duty (model version
    included); ``data`` holds the depth-per-cycle table and, for a per-nozzle
    type, the eq 24 threshold on that duty's wear path.
    """

    __tablename__ = "aircraft_duty_tables"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    type_id: Mapped[str] = mapped_column(String(128))
    data: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class CounterReading(Base):
    """One reading of an aircraft's counter (a flight-log entry).

    Every reading is dated: a reading sent without a date carries the time it
    was written. ``read_at_estimated`` marks a date that is a guess (a
    registration's count, a reading carried over from before readings were
    dated): such a reading enters no contradiction check. A voided reading
    (``voided_at`` set) is kept and counts for nothing.
    """

    __tablename__ = "aircraft_counter_readings"
    __table_args__ = (
        Index("ix_counter_readings_aircraft_cycles", "registration", "flight_cycles"),
        Index("ix_counter_readings_aircraft_read_at", "registration", "read_at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    registration: Mapped[str] = mapped_column(
        String(128), ForeignKey("aircraft.registration", ondelete="CASCADE")
    )
    flight_cycles: Mapped[int] = mapped_column(Integer)
    read_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    read_at_estimated: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    voided_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    void_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    voided_by: Mapped[str | None] = mapped_column(String(128), nullable=True)


class Installation(Base):
    """A valve on an aircraft's system from one count to another.

    A placeholder installation (``aircraft_registration`` null) carries a valve
    registered without an aircraft: its counter is the valve's own. A voided
    installation (``voided_at`` set) is kept and counts for nothing.
    """

    __tablename__ = "installations"
    __table_args__ = (
        Index("ix_installations_valve_cycles", "valve_id", "flight_cycles_at_install"),
        Index("ix_installations_aircraft", "aircraft_registration", "system"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    valve_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("valves.valve_id", ondelete="CASCADE")
    )
    aircraft_registration: Mapped[str | None] = mapped_column(
        String(128), ForeignKey("aircraft.registration"), nullable=True
    )
    position: Mapped[str | None] = mapped_column(String(128), nullable=True)
    system: Mapped[str | None] = mapped_column(String(64), nullable=True)
    installed_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    aircraft_flight_cycles_at_install: Mapped[int | None] = mapped_column(
        Integer, nullable=True
    )
    flight_cycles_at_install: Mapped[int] = mapped_column(Integer)
    removed_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    aircraft_flight_cycles_at_removal: Mapped[int | None] = mapped_column(
        Integer, nullable=True
    )
    flight_cycles_at_removal: Mapped[int | None] = mapped_column(Integer, nullable=True)
    removal_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    # why it came off (fleet learning): for cause, or a confirmed failure (the
    # bench found the threshold exceeded: failure-time data)
    removed_for_cause: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    confirmed_failure: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    voided_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    void_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    voided_by: Mapped[str | None] = mapped_column(String(128), nullable=True)


class AircraftOilSample(Base):
    """An oil sample drawn from an aircraft's hydraulic system.

    It applies to every valve installed on that system at that count.
    """

    __tablename__ = "aircraft_oil_samples"
    __table_args__ = (
        Index(
            "ix_aircraft_oil_samples_system_cycles",
            "registration",
            "system",
            "aircraft_flight_cycles",
        ),
    )

    sample_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    registration: Mapped[str] = mapped_column(
        String(128), ForeignKey("aircraft.registration", ondelete="CASCADE")
    )
    system: Mapped[str] = mapped_column(String(64))
    sampled_at: Mapped[datetime] = mapped_column(UTCDateTime())
    aircraft_flight_cycles: Mapped[int] = mapped_column(Integer)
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
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class ShopVisit(Base):
    """A shop visit of a removed valve (overhaul, new pilot stage, inspection)."""

    __tablename__ = "shop_visits"
    __table_args__ = (Index("ix_shop_visits_valve", "valve_id", "flight_cycles"),)

    visit_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    valve_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("valves.valve_id", ondelete="CASCADE")
    )
    performed_at: Mapped[datetime] = mapped_column(UTCDateTime())
    work: Mapped[str] = mapped_column(String(32))
    flight_cycles: Mapped[int] = mapped_column(Integer)
    clearance_found_um: Mapped[float | None] = mapped_column(Float, nullable=True)
    clearance_after_um: Mapped[float | None] = mapped_column(Float, nullable=True)
    findings: Mapped[str | None] = mapped_column(Text, nullable=True)
    voided_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    void_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    voided_by: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class FluidEvent(Base):
    """A flush, fluid change or filter change on an aircraft's system."""

    __tablename__ = "fluid_events"
    __table_args__ = (
        Index(
            "ix_fluid_events_system_cycles",
            "registration",
            "system",
            "aircraft_flight_cycles",
        ),
    )

    event_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    registration: Mapped[str] = mapped_column(
        String(128), ForeignKey("aircraft.registration", ondelete="CASCADE")
    )
    system: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(32))
    aircraft_flight_cycles: Mapped[int] = mapped_column(Integer)
    performed_at: Mapped[datetime] = mapped_column(UTCDateTime())
    contamination_standard: Mapped[str | None] = mapped_column(
        String(16), nullable=True
    )
    contamination_class_after: Mapped[str | None] = mapped_column(
        String(32), nullable=True
    )
    level_after: Mapped[float | None] = mapped_column(Float, nullable=True)
    voided_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    void_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    voided_by: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class AuditEvent(Base):
    """One write: who (the key's name), when, the request id and what changed.

    Append-only: database triggers refuse UPDATE and DELETE on both backends.
    """

    __tablename__ = "audit_events"
    __table_args__ = (
        Index("ix_audit_events_resource", "resource_type", "resource_id"),
        Index("ix_audit_events_valve", "valve_id"),
        Index("ix_audit_events_at", "at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    key_name: Mapped[str] = mapped_column(String(128))
    request_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    action: Mapped[str] = mapped_column(String(64))
    resource_type: Mapped[str] = mapped_column(String(64))
    resource_id: Mapped[str] = mapped_column(String(128))
    valve_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    changes: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
