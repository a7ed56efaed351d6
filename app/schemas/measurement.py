"""Measurements of a valve: bench, BITE and teardown readings."""

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.common import FlightCycles, Identifier, Timestamp

MeasurementKind = Literal[
    "clearance_um",
    "dead_zone_ma",
    "brake_pressure_mpa",
    "quiescent_flow_lpm",
    "rise_time_ms",
    "fall_time_ms",
]
"""What was measured; the unit of ``value`` and ``sigma`` is in the name."""

MeasurementSource = Literal["acceptance", "bench", "bite", "inspection"]

Reading = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-1e9, le=1e9)]
Sigma = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1e6)]


class Conditions(BaseModel):
    """The stated conditions of a reading."""

    model_config = ConfigDict(extra="forbid")

    current_ma: (
        Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1000.0)]
        | None
    ) = Field(
        default=None,
        description=(
            "Held current (brake_pressure_mpa: required, one of the type's "
            "tabulated currents; rise/fall times: the rated current if given). [mA]"
        ),
    )
    supply_pressure_mpa: (
        Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1000.0)]
        | None
    ) = Field(
        default=None,
        description=(
            "Supply pressure (quiescent_flow_lpm: one of the type's tabulated "
            "pressures; default the type's supply). [MPa]"
        ),
    )


class MeasurementBase(BaseModel):
    """A reading of a valve at a count of its counter."""

    model_config = ConfigDict(extra="forbid")

    measurement_id: Identifier
    kind: MeasurementKind
    value: Reading = Field(description="The reading, in the kind's unit.")
    sigma: Sigma | None = Field(
        default=None,
        description=(
            "Standard deviation of the reading, in the kind's unit; default per "
            "kind: clearance_um 0.5, dead_zone_ma 0.05, brake_pressure_mpa 0.1, "
            "quiescent_flow_lpm 0.005, rise_time_ms 1.0, fall_time_ms 1.0."
        ),
    )
    flight_cycles: FlightCycles = Field(
        description="The valve's counter when measured (as in its samples). "
        "[flight cycles]"
    )
    measured_at: Timestamp
    source: MeasurementSource = Field(
        description="bench (overhaul bench test), bite (the brake control unit's "
        "built-in test), inspection (teardown) or acceptance (the factory's test "
        "of the new unit, at the valve's install count)."
    )
    conditions: Conditions | None = None


class MeasurementCreate(MeasurementBase):
    """``POST /valves/{valve_id}/measurements``."""


class MeasurementBatchItem(MeasurementBase):
    """One reading of a batch, naming its valve."""

    valve_id: Identifier


class MeasurementBatch(BaseModel):
    """``POST /measurements/batch`` (JSON)."""

    model_config = ConfigDict(extra="forbid")

    measurements: list[MeasurementBatchItem] = Field(min_length=1)


class MeasurementPublic(BaseModel):
    """A stored measurement."""

    measurement_id: str
    valve_id: str
    kind: str
    value: float = Field(description="In the kind's unit.")
    sigma: float = Field(description="As used (the kind's default if not given).")
    flight_cycles: int = Field(description="[flight cycles]")
    measured_at: datetime
    source: str
    conditions: Conditions
    in_model_range: bool = Field(
        description=(
            "False: the value lies outside what the type's measurement model can "
            "give (stored and flagged, not used by the posterior)."
        )
    )
    record: str = Field(
        description="measurement, or shop_visit for a visit's as-found clearance."
    )
    voided: bool
    void_reason: str | None
    created_at: datetime | None


class MeasurementsPublic(BaseModel):
    """A valve's measurements, by flight cycles."""

    valve_id: str
    data: list[MeasurementPublic]
    count: int


class MeasurementBatchResult(BaseModel):
    """What a batch stored."""

    created: int
    unchanged: int
    out_of_model_range: list[str] = Field(
        description="Ids of the stored readings outside the model's range (flagged)."
    )
