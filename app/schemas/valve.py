"""Valves."""

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.common import FlightCycles, Identifier, ShortText, Timestamp

ClearanceUm = Annotated[
    float, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1000.0)
]


class ValveCreate(BaseModel):
    """A valve to register."""

    model_config = ConfigDict(extra="forbid")

    valve_id: Identifier = Field(description="The operator's id for this valve.")
    valve_type: Identifier = Field(default="nfpsv-paper", description="Valve type id.")
    part_number: ShortText | None = None
    serial_number: ShortText | None = None
    aircraft_registration: Identifier | None = Field(
        default=None, description="Aircraft it is fitted to (filter of GET /valves)."
    )
    position: ShortText | None = Field(
        default=None, description="e.g. 'left main gear'."
    )
    installed_at: Timestamp | None = Field(
        default=None, description="Installation time, ISO 8601 with time zone."
    )
    flight_cycles_at_install: FlightCycles = Field(
        default=0,
        description="Aircraft flight-cycle counter at installation. [flight cycles]",
    )
    initial_clearance_um: ClearanceUm | None = Field(
        default=None,
        description=(
            "Nozzle-flapper clearance at installation (default: the type's). [µm]"
        ),
    )
    flight_cycles: FlightCycles | None = Field(
        default=None,
        description=(
            "Current counter (default: flight_cycles_at_install). [flight cycles]"
        ),
    )


def _no_default(schema: dict[str, Any]) -> None:
    schema.pop("default", None)


class ValveUpdate(BaseModel):
    """Changes to a valve; every field is optional."""

    model_config = ConfigDict(extra="forbid")

    # Not nullable: absent means unchanged, and a counter cannot be cleared.
    flight_cycles: FlightCycles = Field(
        default=None,
        description="Current counter; never decreases. [flight cycles]",
        json_schema_extra=_no_default,
    )
    part_number: ShortText | None = None
    serial_number: ShortText | None = None
    aircraft_registration: Identifier | None = None
    position: ShortText | None = None


class ValvePublic(BaseModel):
    """A valve."""

    valve_id: str
    valve_type: str
    part_number: str | None
    serial_number: str | None
    aircraft_registration: str | None
    position: str | None
    installed_at: datetime | None
    flight_cycles_at_install: int = Field(description="[flight cycles]")
    initial_clearance_um: float = Field(description="[µm]")
    flight_cycles: int = Field(description="Current counter. [flight cycles]")
    revision: int = Field(
        description="Grows with every change to the valve or its samples."
    )
    created_at: datetime
    updated_at: datetime


class ValvesPublic(BaseModel):
    """A page of valves."""

    data: list[ValvePublic]
    count: int = Field(description="Valves matching the filter, all pages.")
    limit: int
    offset: int
