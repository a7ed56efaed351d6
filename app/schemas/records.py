"""Fleet records: aircraft, counters, installations, removals, shop visits,
fluid events, voids, the valve's history and the audit trail."""

from datetime import datetime
from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, StrictBool, model_validator

from app.schemas.common import FlightCycles, Identifier, LongText, ShortText, Timestamp
from app.schemas.oil_sample import OilSampleBase, Standard

SystemName = Annotated[
    str, Field(min_length=1, max_length=64, pattern=r"^[^\x00-\x1f\x7f]+$")
]
ClearanceUm = Annotated[
    float, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1000.0)
]


class DutySegmentIn(BaseModel):
    """One segment of an aircraft's duty: a current held while pressurised."""

    model_config = ConfigDict(extra="forbid")

    name: Annotated[
        str, Field(min_length=1, max_length=64, pattern=r"^[^\x00-\x1f\x7f]+$")
    ] = Field(description="What the segment is, e.g. 'landing braking'.")
    current_ma: float = Field(
        strict=True,
        allow_inf_nan=False,
        description="Coil current held, within the valve types' rated range. [mA]",
    )
    time_s: float = Field(
        ge=0.0,
        allow_inf_nan=False,
        description="Pressurised time at that current per flight cycle. [s]",
    )


class AircraftDuty(BaseModel):
    """An aircraft's duty per flight cycle (overrides its valves' type duty)."""

    model_config = ConfigDict(extra="forbid")

    segments: list[DutySegmentIn] = Field(
        min_length=1,
        max_length=16,
        description=(
            "Segments of pressurised time at a held current (names unique, at "
            "least one with time > 0, at most 86400 s in all)."
        ),
    )


class AircraftCreate(BaseModel):
    """An aircraft to register."""

    model_config = ConfigDict(extra="forbid")

    registration: Identifier = Field(description="Registration, e.g. 'B-1234'.")
    aircraft_type: ShortText | None = Field(default=None, description="e.g. 'A320'.")
    systems: list[SystemName] = Field(
        default_factory=lambda: ["brake"],
        min_length=1,
        max_length=16,
        description="Hydraulic systems (default ['brake']).",
    )
    flight_cycles: FlightCycles = Field(
        default=0, description="The aircraft's counter now. [flight cycles]"
    )
    duty: AircraftDuty | None = Field(
        default=None,
        description=(
            "The aircraft's own duty per flight cycle (default: each valve's "
            "type's duty); PUT /aircraft/{registration}/duty changes it."
        ),
    )


class AircraftCounter(BaseModel):
    """A reading of an aircraft's counter (``PATCH /aircraft/{registration}``)."""

    model_config = ConfigDict(extra="forbid")

    flight_cycles: FlightCycles = Field(
        description="The aircraft's counter. [flight cycles]"
    )
    read_at: Timestamp | None = Field(
        default=None,
        description=(
            "When it was read; a reading below the counter is stored in its place "
            "when its date is consistent with the other readings."
        ),
    )


class CounterImportItem(AircraftCounter):
    """One row of a counter import."""

    registration: Identifier


MAX_IMPORT_READINGS = 100_000
"""Most readings in one counter import."""


class CounterImport(BaseModel):
    """A batch of counter readings (a flight-log export), all or nothing."""

    model_config = ConfigDict(extra="forbid")

    readings: list[CounterImportItem] = Field(
        min_length=1, max_length=MAX_IMPORT_READINGS
    )


class CounterImportResult(BaseModel):
    """What a counter import did."""

    aircraft: int = Field(description="Aircraft whose counter moved.")
    readings: int = Field(description="Readings stored.")
    unchanged: int = Field(description="Readings already stored.")


class CounterReadingPublic(BaseModel):
    """One counter reading."""

    id: int
    registration: str
    flight_cycles: int = Field(description="The aircraft's counter. [flight cycles]")
    read_at: datetime | None
    read_at_estimated: bool = Field(
        description=(
            "The date is a guess (the registration's, or carried over from before "
            "readings were dated): the reading enters no contradiction check."
        )
    )
    created_at: datetime
    voided: bool
    void_reason: str | None
    voided_by: str | None
    voided_at: datetime | None


class CounterReadingsPublic(BaseModel):
    """An aircraft's counter readings in ``read_at`` order."""

    registration: str
    data: list[CounterReadingPublic]
    count: int


class AircraftPublic(BaseModel):
    """An aircraft."""

    registration: str
    aircraft_type: str | None
    systems: list[str]
    flight_cycles: int = Field(description="The aircraft's counter. [flight cycles]")
    readings: list[dict[str, Any]] = Field(
        description=(
            "Counter readings by count, voided ones left out: {id, flight_cycles, "
            "read_at, read_at_estimated}."
        )
    )
    read_at_source: Literal["given", "server clock"] | None = Field(
        default=None,
        description=(
            "On a counter reading (PATCH): whether its read_at was given or is the "
            "service's clock at the write."
        ),
    )
    installed_valves: list[dict[str, Any]] = Field(
        description="Valves installed now: {valve_id, position, system}."
    )
    duty: dict[str, Any] | None = Field(
        default=None,
        description=(
            "The aircraft's own duty, {segments: [{name, current_ma, time_s}], "
            "total_time_s}; null: each valve erodes at its type's duty."
        ),
    )
    created_at: datetime
    updated_at: datetime


class InstallationCreate(BaseModel):
    """A valve installed on an aircraft's system."""

    model_config = ConfigDict(extra="forbid")

    aircraft_registration: Identifier
    position: ShortText | None = None
    system: SystemName | None = Field(
        default=None, description="Hydraulic system (default 'brake' or the first)."
    )
    aircraft_flight_cycles: FlightCycles = Field(
        description="The aircraft's count at installation. [flight cycles]"
    )
    installed_at: Timestamp


class RemovalCreate(BaseModel):
    """A valve removed from its aircraft."""

    model_config = ConfigDict(extra="forbid")

    aircraft_flight_cycles: FlightCycles = Field(
        description="The aircraft's count at removal. [flight cycles]"
    )
    removed_at: Timestamp
    reason: LongText | None = None
    for_cause: StrictBool = Field(
        default=False,
        description="Removed for cause (a fault, not a schedule): its measurements "
        "are left out of the type's erosion-factor fit (their factor is biased high).",
    )
    confirmed_failure: StrictBool = Field(
        default=False,
        description="The shop confirmed the failure (threshold exceeded on the "
        "bench): counted in the fit as failure-time data at the removal count. "
        "Implies for_cause.",
    )


class InstallationPublic(BaseModel):
    """An installation (open while ``removed_at`` and its counts are null)."""

    id: int
    valve_id: str
    placeholder: bool = Field(
        description="Carries a valve registered without an aircraft."
    )
    aircraft_registration: str | None
    position: str | None
    system: str | None
    installed_at: datetime | None
    aircraft_flight_cycles_at_install: int | None = Field(
        description="[flight cycles, aircraft]"
    )
    flight_cycles_at_install: int = Field(description="[flight cycles, valve]")
    removed_at: datetime | None
    aircraft_flight_cycles_at_removal: int | None = Field(
        description="[flight cycles, aircraft]"
    )
    flight_cycles_at_removal: int | None = Field(description="[flight cycles, valve]")
    removal_reason: str | None
    voided: bool = Field(
        description="Voided (POST /installations/{id}/void): kept, counts for nothing."
    )
    void_reason: str | None
    removed_for_cause: bool = False
    confirmed_failure: bool = False


class InstallationsPublic(BaseModel):
    """A valve's installations, in order."""

    data: list[InstallationPublic]
    count: int


class AircraftOilSampleCreate(OilSampleBase):
    """An oil sample drawn from an aircraft's system: it applies to every valve
    installed on that system at that count."""

    flight_cycles: None = Field(  # type: ignore[assignment]
        default=None,
        description="Not used here: give aircraft_flight_cycles.",
        json_schema_extra=lambda s: s.pop("default", None),
    )
    aircraft_flight_cycles: FlightCycles = Field(
        description="The aircraft's count when drawn. [flight cycles]"
    )
    system: SystemName | None = Field(default=None, description="Default 'brake'.")


class AircraftOilSamplePublic(BaseModel):
    """A stored aircraft oil sample."""

    sample_id: str
    aircraft_registration: str
    system: str
    sampled_at: datetime
    aircraft_flight_cycles: int
    contamination_standard: str
    contamination_class: str
    particle_counts_per_100ml: dict[str, float] | None
    level: float
    supersedes: str | None
    voided: bool
    void_reason: str | None
    created_at: datetime


class VoidRequest(BaseModel):
    """Why a record is voided (it is kept, listed with the reason, and excluded
    from every answer)."""

    model_config = ConfigDict(extra="forbid")

    reason: LongText = Field(min_length=1)


class VoidResult(BaseModel):
    """A voided record."""

    resource_type: str
    resource_id: str
    voided: bool
    void_reason: str
    voided_by: str
    voided_at: datetime


Work = Literal["overhaul", "pilot_stage_replaced", "inspection"]


class ShopVisitCreate(BaseModel):
    """A shop visit of a removed valve."""

    model_config = ConfigDict(extra="forbid")

    visit_id: Identifier
    performed_at: Timestamp
    work: Work
    clearance_found_um: ClearanceUm | None = Field(
        default=None, description="As-found clearance (teardown). [µm]"
    )
    clearance_after_um: ClearanceUm | None = Field(
        default=None, description="Clearance after the work. [µm]"
    )
    findings: LongText | None = None

    @model_validator(mode="after")
    def _overhaul_needs_clearance(self) -> Self:
        if self.work == "overhaul" and self.clearance_after_um is None:
            raise ValueError("an overhaul needs clearance_after_um (measured after)")
        return self


class ShopVisitPublic(BaseModel):
    """A stored shop visit."""

    visit_id: str
    valve_id: str
    performed_at: datetime
    work: str
    flight_cycles: int = Field(description="The valve's counter. [flight cycles]")
    clearance_found_um: float | None
    clearance_after_um: float | None
    findings: str | None
    voided: bool
    void_reason: str | None


FluidKind = Literal["flush", "fluid_change", "filter_change"]


class FluidEventCreate(BaseModel):
    """A flush, fluid change or filter change on an aircraft's system."""

    model_config = ConfigDict(extra="forbid")

    event_id: Identifier
    system: SystemName | None = None
    kind: FluidKind
    aircraft_flight_cycles: FlightCycles
    performed_at: Timestamp
    contamination_standard: Standard | None = None
    contamination_class_after: (
        Annotated[str, Field(min_length=1, max_length=32)] | None
    ) = None

    @model_validator(mode="after")
    def _class_needs_standard(self) -> Self:
        if (self.contamination_class_after is None) != (
            self.contamination_standard is None
        ):
            raise ValueError(
                "give contamination_standard and contamination_class_after together"
            )
        return self


class FluidEventPublic(BaseModel):
    """A stored fluid event."""

    event_id: str
    aircraft_registration: str
    system: str
    kind: str
    aircraft_flight_cycles: int
    performed_at: datetime
    contamination_standard: str | None
    contamination_class_after: str | None
    level_after: float | None
    voided: bool
    void_reason: str | None


class HistoryEntry(BaseModel):
    """One event of a valve's timeline."""

    kind: str = Field(
        description=(
            "installed, removed, shop_visit, oil_sample, system_oil_sample, "
            "fluid_event, measurement or void"
        )
    )
    flight_cycles: int | None = Field(
        description="The valve's counter. [flight cycles]"
    )
    at: datetime | None
    record_id: str
    detail: dict[str, Any]


class ValveHistoryPublic(BaseModel):
    """A valve's timeline, by its counter then date."""

    valve_id: str
    data: list[HistoryEntry]
    count: int


class AuditEventPublic(BaseModel):
    """One write of the audit trail."""

    id: int
    at: datetime
    key_name: str
    request_id: str | None
    action: str
    resource_type: str
    resource_id: str
    valve_id: str | None
    changes: dict[str, Any] | None


class AuditPublic(BaseModel):
    """A page of the audit trail, oldest first."""

    data: list[AuditEventPublic]
    count: int
    limit: int
    offset: int
