"""Oil samples (lab results)."""

from datetime import datetime
from typing import Annotated, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.schemas.common import FlightCycles, Identifier, Timestamp

Standard = Literal["GJB420B", "NAS1638", "AS4059", "ISO4406"]
Count = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1e12)]
ClassText = Annotated[str, Field(strict=True, min_length=1, max_length=32)]
Counts = dict[Annotated[str, Field(min_length=1, max_length=16)], Count]

COUNTS_DESCRIPTION = (
    "Particle counts per 100 mL by size bin [count per 100 mL]: differential bins "
    "'5-15', '15-25', '25-50', '50-100', '>100' µm (NAS1638, AS4059, GJB420B), "
    "cumulative sizes '>1' ... '>100' or 'A'-'F' (AS4059, GJB420B), or '>4', '>6', "
    "'>14' µm(c) (ISO4406). The class is derived from them; a given class that "
    "disagrees is a 422."
)


# The schema states the rule of _class_or_counts, so clients and generated
# clients know a sample needs a class or counts (or both). Each branch says
# "present and not null" without a type of its own: a branch type narrower
# than the property's (string against string-or-null) is a conflict to
# renderers that merge the branches into the object (ReDoc).
CLASS_OR_COUNTS = {
    "anyOf": [
        {
            "title": "with a class",
            "required": ["contamination_class"],
            "properties": {"contamination_class": {"not": {"type": "null"}}},
        },
        {
            "title": "with particle counts",
            "required": ["particle_counts_per_100ml"],
            "properties": {"particle_counts_per_100ml": {"not": {"type": "null"}}},
        },
    ]
}


class OilSampleBase(BaseModel):
    """The fields of one lab result."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=CLASS_OR_COUNTS)

    sample_id: Identifier = Field(
        description="The lab's sample id, unique in the fleet."
    )
    sampled_at: Timestamp = Field(
        description="When the oil was drawn (ISO 8601, zoned)."
    )
    flight_cycles: FlightCycles = Field(
        description="The valve's flight-cycle counter when drawn. [flight cycles]"
    )
    contamination_standard: Standard = Field(description="Standard of the class.")
    contamination_class: ClassText | None = Field(
        default=None,
        description="Class in that standard: '6', '00', '7B', ISO 4406 '18/16/13'.",
    )
    particle_counts_per_100ml: Counts | None = Field(
        default=None, max_length=16, description=COUNTS_DESCRIPTION
    )
    supersedes: Identifier | None = Field(
        default=None,
        description=(
            "The id of a stored sample this one corrects: that sample is voided "
            "(kept, listed with the reason, excluded from every answer)."
        ),
    )

    @model_validator(mode="after")
    def _class_or_counts(self) -> Self:
        if self.contamination_class is None and self.particle_counts_per_100ml is None:
            raise ValueError(
                "give contamination_class or particle_counts_per_100ml (or both)"
            )
        return self


class OilSampleCreate(OilSampleBase):
    """One oil sample for the valve in the path."""


class OilSampleBatchItem(OilSampleBase):
    """One oil sample of a batch: of a valve (``valve_id``, ``flight_cycles``) or
    of an aircraft's system (``aircraft_registration``, ``aircraft_flight_cycles``,
    ``system``?), which applies to every valve installed on that system."""

    valve_id: Identifier | None = Field(
        default=None, description="The valve it was drawn from."
    )
    flight_cycles: FlightCycles | None = Field(  # type: ignore[assignment]
        default=None,
        description=(
            "The valve's flight-cycle counter when drawn (valve samples). "
            "[flight cycles]"
        ),
    )
    aircraft_registration: Identifier | None = Field(
        default=None, description="The aircraft it was drawn from (instead of a valve)."
    )
    aircraft_flight_cycles: FlightCycles | None = Field(
        default=None,
        description=(
            "The aircraft's count when drawn (aircraft samples). [flight cycles]"
        ),
    )
    system: Annotated[str, Field(min_length=1, max_length=64)] | None = Field(
        default=None, description="The aircraft's hydraulic system (default 'brake')."
    )

    @model_validator(mode="after")
    def _valve_or_aircraft(self) -> Self:
        if (self.valve_id is None) == (self.aircraft_registration is None):
            raise ValueError("give valve_id or aircraft_registration (one of them)")
        if self.valve_id is not None:
            if self.flight_cycles is None:
                raise ValueError("a valve's sample needs flight_cycles")
            if self.aircraft_flight_cycles is not None or self.system is not None:
                raise ValueError(
                    "aircraft_flight_cycles and system are for aircraft samples"
                )
        else:
            if self.aircraft_flight_cycles is None:
                raise ValueError("an aircraft's sample needs aircraft_flight_cycles")
            if self.flight_cycles is not None:
                raise ValueError(
                    "an aircraft's sample gives aircraft_flight_cycles, not "
                    "flight_cycles"
                )
        return self


class OilSampleBatch(BaseModel):
    """A lab batch: stored all or nothing."""

    model_config = ConfigDict(extra="forbid")

    samples: list[OilSampleBatchItem] = Field(
        min_length=1, description="The samples (at most the configured batch limit)."
    )


class BatchResult(BaseModel):
    """What a batch did."""

    created: int = Field(description="Samples stored by this request.")
    unchanged: int = Field(description="Samples already stored with identical content.")
    metadata_columns: list[str] | None = Field(
        default=None,
        description=(
            "CSV only: the file's columns kept as lab metadata (not API fields); a "
            "mistyped counts column shows up here."
        ),
    )
    lab_timezone: str | None = Field(
        default=None,
        description="CSV only: the zone of dates written without one.",
    )
    date_order: str | None = Field(
        default=None,
        description="CSV only: how 05.02.2026 is read (iso: refused; day-first).",
    )
    delimiter: str | None = Field(
        default=None, description="CSV only: the delimiter found (',', ';', 'tab')."
    )


class OilSamplePublic(BaseModel):
    """A stored oil sample."""

    sample_id: str
    valve_id: str
    sampled_at: datetime
    flight_cycles: int = Field(description="[flight cycles]")
    contamination_standard: str
    contamination_class: str = Field(description="Given or derived class.")
    particle_counts_per_100ml: dict[str, float] | None = Field(
        description="[count per 100 mL]"
    )
    level: float = Field(description="Numeric erosion level (GJB420B level). [1]")
    supersedes: str | None = Field(default=None, description="Sample it corrects.")
    voided: bool = Field(default=False, description="Excluded from every answer.")
    void_reason: str | None = None
    lab_metadata: dict[str, str] | None = Field(
        default=None,
        description=(
            "Extra columns of the lab's CSV file (lab, water_ppm, comment ...), as "
            "written; never used by the model."
        ),
    )
    created_at: datetime


class OilSamplesPublic(BaseModel):
    """A valve's samples, by flight cycles."""

    data: list[OilSamplePublic]
    count: int
