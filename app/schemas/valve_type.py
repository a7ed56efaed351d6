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


class TypeProgressPublic(BaseModel):
    """How far a computing type's tables are (the computing replica's last report)."""

    stage: Literal[
        "starting", "acceptance_screening", "threshold_draws", "measurement_tables"
    ] = Field(
        description=(
            "The step running now, in this order: 'starting' (nothing reported yet: "
            "just created, or taken over after the replica computing it stopped, "
            "which starts the computation again), 'acceptance_screening' (candidate "
            "units through the type's acceptance test; only a type that has one), "
            "'threshold_draws' (the eq 24 threshold of each draw of the threshold "
            "distribution: the longest step), 'measurement_tables' (the models of "
            "the measurements)."
        )
    )
    done: int | None = Field(
        description=(
            "Items of the stage done: units screened or threshold draws computed "
            "(null where the stage is not counted). [1]"
        )
    )
    total: int | None = Field(
        description=(
            "Items of the stage (null where not counted; while screening, the units "
            "to screen known so far: a round is added for calibration draws still "
            "short of accepted units). [1]"
        )
    )
    fraction: float | None = Field(
        description="done / total: the share of the stage done (null: not counted). [1]"
    )
    updated_at: datetime | None = Field(
        description=(
            "When the computing replica last reported (at most one report a second "
            "is stored; null for 'starting')."
        )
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
    progress: TypeProgressPublic | None = Field(
        default=None,
        description=(
            "How far the tables are while the type is 'computing' (null otherwise)."
        ),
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


class AcceptancePublic(BaseModel):
    """The type's acceptance test of a new unit, at its install clearance."""

    tested: bool = Field(description="Whether any limit is set.")
    at_clearance_um: float = Field(description="Clearance of the test (new). [µm]")
    brake_pressure_min_mpa: float | None = Field(
        description="Least settled brake pressure at at_current_ma. [MPa]"
    )
    at_current_ma: float = Field(description="The rated current. [mA]")
    rise_time_min_ms: float | None = Field(
        description="Shortest 10-90 % rise time of the rated step. [ms]"
    )
    rise_time_max_ms: float | None = Field(
        description="Longest 10-90 % rise time of the rated step. [ms]"
    )
    regulation_time_max_ms: float | None = Field(
        description="Longest regulation time (±5 %) of the rated step. [ms]"
    )
    dead_zone_max_ma: float | None = Field(
        description="Largest dead zone of the pressure-current curve. [mA]"
    )
    quiescent_flow_min_lpm: float | None = Field(
        description="Least pilot flow at null current. [L/min]"
    )
    quiescent_flow_max_lpm: float | None = Field(
        description="Largest pilot flow at null current. [L/min]"
    )
    acceptance_yield: float | None = Field(
        description=(
            "Share of the units built within tolerance that pass (null: nothing "
            "tested). [1]"
        )
    )
    units_screened: int = Field(description="Units whose share is the yield. [1]")
    calibration_draws_dropped: int = Field(
        description=(
            "Calibration draws left out because fewer than a sixth of their units "
            "pass. [1]"
        )
    )


class ThresholdDistributionPublic(BaseModel):
    """The eq 24 threshold over calibration and the units that pass acceptance."""

    draws: int = Field(description="Threshold draws (calibration x unit). [1]")
    quantiles_um: dict[str, float] = Field(
        description="Quantiles p01, p05, p10, p25, p50, p75, p90, p95, p99. [µm]"
    )
    mean_um: float = Field(description="Mean of the draws. [µm]")
    sd_um: float = Field(description="Standard deviation of the draws. [µm]")
    governing_shares: dict[str, float] = Field(
        description="Share of the draws each eq 24 criterion governs. [1]"
    )
    acceptance: AcceptancePublic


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
    distribution: ThresholdDistributionPublic | None = Field(
        default=None,
        description=(
            "The threshold distribution the Monte Carlo draws from (null until the "
            "type's tables are computed); its picture is "
            "GET /valve-types/{type_id}/plots/threshold."
        ),
    )
