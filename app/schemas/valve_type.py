"""Valve types and their failure threshold."""

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.common import Identifier, LongText

OverrideValue = Annotated[float, Field(strict=True, allow_inf_nan=False)] | None


class ValveTypeCreate(BaseModel):
    """A new valve type: a base type plus parameter overrides."""

    model_config = ConfigDict(extra="forbid")

    type_id: Identifier = Field(description="Id of the new type.")
    base_type: Identifier = Field(
        default="nfpsv-paper",
        description="Type to start from (a preset or custom type).",
    )
    description: LongText | None = Field(
        default=None, description="One line for people."
    )
    parameter_overrides_si: dict[
        Annotated[str, Field(max_length=64)], OverrideValue
    ] = Field(
        default_factory=dict,
        max_length=64,
        description=(
            "Engine parameter names (see GET /valve-types/{type_id} parameters_si, "
            "e.g. 'spool.overlap', 'wear.eroded_density') to new values in SI units "
            "(m, Pa, kg, s, A, N). 'wear.failure_threshold' [m] fixes the threshold "
            "instead of computing it by eq 24."
        ),
    )


class ValveTypePublic(BaseModel):
    """A valve type."""

    type_id: str
    base_type: str | None = Field(
        description="Type it was derived from (null: a preset)."
    )
    description: str
    is_preset: bool
    parameter_overrides_si: dict[str, float | None] = Field(
        description="Overrides over the base type, SI units."
    )
    parameters_si: dict[str, float | str | None] = Field(
        description="Every engine parameter of the type, dotted names, SI units."
    )
    initial_clearance_um: float = Field(
        description="Zero-position nozzle-flapper clearance of a new valve. [µm]"
    )
    threshold_clearance_um: float | None = Field(
        description="Failure threshold (eq 24) if already computed, else null. [µm]"
    )
    status: Literal["computing", "ready", "failed"] = Field(
        description=(
            "A new type's tables (threshold distribution, erosion rate) are computed "
            "in the background after POST /valve-types (202): 'computing', then "
            "'ready' (its valves are answered) or 'failed' (see status_reason). "
            "Presets are always 'ready'."
        )
    )
    status_reason: str | None = Field(
        default=None, description="Why the type failed (null unless 'failed')."
    )
    created_at: datetime


class ValveTypesPublic(BaseModel):
    """All valve types."""

    data: list[ValveTypePublic]
    count: int


class CriterionPublic(BaseModel):
    """One criterion of eq 24."""

    limit: float | None = Field(
        description=(
            "The criterion's limit: regulation time [s] (alpha_s times the new "
            "valve's), overshoot and steady-state error as fractions [1]; null for a "
            "fixed threshold. Kept for existing clients: limit_s or "
            "limit_fraction gives it with its unit in the name."
        )
    )
    limit_s: float | None = Field(
        default=None,
        description="The limit when it is a time (regulation time), else null. [s]",
    )
    limit_fraction: float | None = Field(
        default=None,
        description=(
            "The limit when it is a fraction (overshoot, steady-state error), "
            "else null. [1]"
        ),
    )
    threshold_clearance_um: float | None = Field(
        description=(
            "Clearance at which this criterion fails (null: not in range). [µm]"
        )
    )


class CriteriaPublic(BaseModel):
    """The three criteria of eq 24."""

    regulation_time: CriterionPublic
    overshoot: CriterionPublic
    steady_state_error: CriterionPublic


class ThresholdPublic(BaseModel):
    """Failure threshold of a valve type (eq 24)."""

    type_id: str
    threshold_clearance_um: float = Field(
        description="Smallest clearance at which a criterion fails. [µm]"
    )
    governing_criterion: Literal[
        "regulation_time", "overshoot", "steady_state_error", "fixed"
    ] = Field(
        description="The criterion that sets the threshold ('fixed': set by type)."
    )
    threshold_clearance_by_nozzle_um: list[float] | None = Field(
        default=None,
        description=(
            "Per-nozzle erosion: the gaps of nozzle 1 and nozzle 2 where the type's "
            "wear path crosses the eq 24 boundary in the two-gap plane (their mean "
            "is threshold_clearance_um); null for symmetric erosion. [µm]"
        ),
    )
    criteria: CriteriaPublic
