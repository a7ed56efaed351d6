"""ORM models; importing this package registers every table on ``Base.metadata``."""

from app.models.base import Base
from app.models.fleet import FactorEvidenceRow, TypePopulation
from app.models.measurement import Measurement
from app.models.oil_sample import OilSample
from app.models.records import (
    Aircraft,
    AircraftDutyTable,
    AircraftOilSample,
    AuditEvent,
    CounterReading,
    FluidEvent,
    Installation,
    ShopVisit,
)
from app.models.valve import Valve
from app.models.valve_type import ValveType

__all__ = [
    "Aircraft",
    "AircraftDutyTable",
    "AircraftOilSample",
    "AuditEvent",
    "Base",
    "CounterReading",
    "FactorEvidenceRow",
    "FluidEvent",
    "Installation",
    "Measurement",
    "OilSample",
    "ShopVisit",
    "TypePopulation",
    "Valve",
    "ValveType",
]
