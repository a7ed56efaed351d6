"""Fleet learning: each measured valve's factor evidence and each type's population.

``factor_evidence`` holds, per valve, what its measurements say about its log
erosion-rate factor (:class:`engine.assimilation.FactorEvidence`: the
log-likelihood on :data:`engine.assimilation.LOG_FACTOR_GRID`, float64 bytes),
computed with the wide reference prior when a measurement arrives or is voided.
``type_populations`` holds, per valve type, the population fitted from that
evidence (:func:`engine.population.fit_population`), the per-type switch and a
``revision`` that grows with every refit or switch: memoised answers key on it
as well as on the valve's revision, so every replica sees a new fit at once.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    Boolean,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.models.base import Base, UTCDateTime, utcnow


class FactorEvidenceRow(Base):
    """One valve's evidence about its log erosion factor (consistent measurements).

    ``log_likelihood``: float64 little-endian bytes, one per grid node, maximum
    0. ``removed_for_cause``: the valve was removed for cause (its factor is
    biased high; left out of the fit unless the removal was a confirmed failure,
    ``confirmed_failure``, which is failure-time data).
    """

    __tablename__ = "factor_evidence"

    valve_id: Mapped[str] = mapped_column(
        String(128), ForeignKey("valves.valve_id", ondelete="CASCADE"), primary_key=True
    )
    valve_type: Mapped[str] = mapped_column(String(128), index=True)
    log_likelihood: Mapped[bytes] = mapped_column(LargeBinary)
    mean: Mapped[float] = mapped_column(Float)
    sd: Mapped[float] = mapped_column(Float)
    measurements: Mapped[int] = mapped_column(Integer)
    removed_for_cause: Mapped[bool] = mapped_column(Boolean, default=False)
    confirmed_failure: Mapped[bool] = mapped_column(Boolean, default=False)
    computed_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class TypePopulation(Base):
    """A valve type's fitted erosion-factor population and its switch.

    ``enabled``: None follows the default (on from
    :data:`engine.population.MIN_VALVES` informing valves); True or False is an
    admin's choice. ``revision`` grows with every refit and every switch change.
    """

    __tablename__ = "type_populations"

    type_id: Mapped[str] = mapped_column(
        String(128),
        ForeignKey("valve_types.type_id", ondelete="CASCADE"),
        primary_key=True,
    )
    revision: Mapped[int] = mapped_column(Integer, default=0)
    median: Mapped[float] = mapped_column(Float)
    log_sigma: Mapped[float] = mapped_column(Float)
    median_p05: Mapped[float] = mapped_column(Float)
    median_p95: Mapped[float] = mapped_column(Float)
    log_sigma_p05: Mapped[float] = mapped_column(Float)
    log_sigma_p95: Mapped[float] = mapped_column(Float)
    valves: Mapped[int] = mapped_column(Integer, default=0)
    measurements: Mapped[int] = mapped_column(Integer, default=0)
    excluded: Mapped[int] = mapped_column(Integer, default=0)
    enabled: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
